//! Loop subdivision (Charles Loop, 1987) of an OBJ mesh, for a denser mesh of the same surface:
//! tests/benches/peers.sh makes the 58,784-triangle bunny of issue 8's numbers from the
//! 3,674-triangle assets/models/bunny.obj (two levels), so no large model is shipped:
//!
//!     cargo bench --bench subdivide -- assets/models/bunny.obj 2 /tmp/bunny-59k.obj
//!
//! Reads `v` and `f` lines only (faces as triangles, `v/vt/vn` forms taking the position index);
//! writes positions and faces, no normals (lampa smooths them). Each level splits every triangle
//! into four: an edge's new point is 3/8 of each end plus 1/8 of each opposite corner (the
//! midpoint on a boundary edge), and an old vertex of n neighbours moves to (1 - n b) of itself
//! plus b of each, b = 3 / (8 n) (3/16 for n = 3; Warren's weights); on the boundary, 3/4 of
//! itself and 1/8 of each boundary neighbour. The bunny's open base keeps its boundary.

use std::collections::{BTreeSet, HashMap};
use std::io::Write;

type V = [f64; 3];

fn add(a: V, b: V, s: f64) -> V {
    [a[0] + b[0] * s, a[1] + b[1] * s, a[2] + b[2] * s]
}

fn scale(a: V, s: f64) -> V {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn edge(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

fn subdivide(positions: &[V], faces: &[[u32; 3]]) -> (Vec<V>, Vec<[u32; 3]>) {
    // Each edge's opposite corners (one on a boundary edge, two inside).
    let mut opposite: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    for f in faces {
        for k in 0..3 {
            opposite
                .entry(edge(f[k], f[(k + 1) % 3]))
                .or_default()
                .push(f[(k + 2) % 3]);
        }
    }
    let mut neighbours = vec![BTreeSet::new(); positions.len()];
    let mut boundary_neighbours = vec![Vec::new(); positions.len()];
    for (&(a, b), opp) in &opposite {
        neighbours[a as usize].insert(b);
        neighbours[b as usize].insert(a);
        if opp.len() == 1 {
            boundary_neighbours[a as usize].push(b);
            boundary_neighbours[b as usize].push(a);
        }
    }
    let mut out: Vec<V> = positions
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let bn = &boundary_neighbours[i];
            if bn.len() == 2 {
                let q = add(scale(p, 0.75), positions[bn[0] as usize], 0.125);
                return add(q, positions[bn[1] as usize], 0.125);
            }
            if !bn.is_empty() {
                // A non-manifold corner: left in place.
                return p;
            }
            let n = neighbours[i].len();
            if n < 3 {
                return p;
            }
            let b = if n == 3 {
                3.0 / 16.0
            } else {
                3.0 / (8.0 * n as f64)
            };
            neighbours[i]
                .iter()
                .fold(scale(p, 1.0 - n as f64 * b), |q, &j| {
                    add(q, positions[j as usize], b)
                })
        })
        .collect();
    let mut odd: HashMap<(u32, u32), u32> = HashMap::new();
    let mut edges: Vec<_> = opposite.keys().copied().collect();
    edges.sort_unstable();
    for e in edges {
        let (a, b) = (positions[e.0 as usize], positions[e.1 as usize]);
        let opp = &opposite[&e];
        let p = if opp.len() == 2 {
            let q = add(scale(a, 0.375), b, 0.375);
            add(
                add(q, positions[opp[0] as usize], 0.125),
                positions[opp[1] as usize],
                0.125,
            )
        } else {
            scale(add(a, b, 1.0), 0.5)
        };
        odd.insert(e, out.len() as u32);
        out.push(p);
    }
    let mut tris = Vec::with_capacity(faces.len() * 4);
    for f in faces {
        let m = [0, 1, 2].map(|k| odd[&edge(f[k], f[(k + 1) % 3])]);
        tris.push([f[0], m[0], m[2]]);
        tris.push([f[1], m[1], m[0]]);
        tris.push([f[2], m[2], m[1]]);
        tris.push(m);
    }
    (out, tris)
}

fn main() {
    // cargo bench passes `--bench` to a harness-less bench; the rest are ours.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let [input, levels, output] = args.as_slice() else {
        eprintln!("usage: cargo bench --bench subdivide -- IN.obj LEVELS OUT.obj");
        std::process::exit(2);
    };
    let Ok(levels) = levels.parse::<u32>() else {
        eprintln!("LEVELS: `{levels}` is not a whole number");
        std::process::exit(2);
    };
    let text = match std::fs::read_to_string(input) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("{input}: {e}");
            std::process::exit(1);
        }
    };
    let mut positions = Vec::new();
    let mut faces = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => {
                let v: Vec<f64> = words.filter_map(|w| w.parse().ok()).collect();
                if v.len() < 3 {
                    eprintln!("{input}:{}: a vertex needs x y z", n + 1);
                    std::process::exit(2);
                }
                positions.push([v[0], v[1], v[2]]);
            }
            Some("f") => {
                let idx: Vec<u32> = words
                    .filter_map(|w| w.split('/').next()?.parse::<u32>().ok())
                    .collect();
                if idx.len() != 3 || idx.iter().any(|&i| i == 0 || i as usize > positions.len()) {
                    eprintln!("{input}:{}: only triangles of earlier vertices", n + 1);
                    std::process::exit(2);
                }
                faces.push([idx[0] - 1, idx[1] - 1, idx[2] - 1]);
            }
            _ => {}
        }
    }
    for _ in 0..levels {
        (positions, faces) = subdivide(&positions, &faces);
    }
    let mut out = String::new();
    out.push_str(&format!(
        "# {input}, {levels} levels of Loop subdivision (tests/benches/subdivide.rs)\n"
    ));
    for p in &positions {
        out.push_str(&format!("v {:.6} {:.6} {:.6}\n", p[0], p[1], p[2]));
    }
    for f in &faces {
        out.push_str(&format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1));
    }
    let written = std::fs::File::create(output).and_then(|mut f| f.write_all(out.as_bytes()));
    if let Err(e) = written {
        eprintln!("{output}: {e}");
        std::process::exit(1);
    }
    println!(
        "{output}: {} vertices, {} triangles",
        positions.len(),
        faces.len()
    );
}
