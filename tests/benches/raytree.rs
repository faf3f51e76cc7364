//! Writes the ray tree the f64 reference tracer casts for a scene (every primary, reflected,
//! refracted and shadow ray, camera-relative, with what it hit) and the scene's triangles and
//! round spheres, for a peer tracer to trace the same rays (tests/benches/embree.c; run by
//! tests/benches/peers.sh):
//!
//!     cargo bench --bench raytree -- assets/scenes/bunny.toml /tmp/bunny.rays
//!
//! The format (little-endian): `LRT1`, u32 vertices, u32 triangles, u32 spheres, u64 rays; f32
//! xyz per vertex; u32 three indices per triangle; f32 centre xyz and radius per sphere; per ray
//! f32 origin xyz, direction xyz, t_max (infinity where unbounded), hit t (-1 for none), u32 kind
//! (0 primary, 1 secondary, 2 shadow), u32 depth.

use lampa::reference::{RayKind, RayTracer};
use std::io::Write;

fn main() {
    // cargo bench passes `--bench` to a harness-less bench; the rest are ours.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let [scene_path, out_path] = args.as_slice() else {
        eprintln!("usage: cargo bench --bench raytree -- SCENE.toml OUT.rays");
        std::process::exit(2);
    };
    let scene = match lampa::scene::load_scene(scene_path.as_ref()) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    let tracer = RayTracer::new(&scene, 0.0);
    let rays = tracer.ray_tree(&Default::default());
    let (mesh, spheres) = tracer.geometry();
    let mut out = Vec::new();
    out.extend_from_slice(b"LRT1");
    for n in [mesh.positions.len(), mesh.triangles.len(), spheres.len()] {
        out.extend_from_slice(&(n as u32).to_le_bytes());
    }
    out.extend_from_slice(&(rays.len() as u64).to_le_bytes());
    let f = |out: &mut Vec<u8>, x: f64| out.extend_from_slice(&(x as f32).to_le_bytes());
    for p in &mesh.positions {
        for x in p.to_array() {
            f(&mut out, x);
        }
    }
    for t in &mesh.triangles {
        for i in t {
            out.extend_from_slice(&i.to_le_bytes());
        }
    }
    for (c, r) in &spheres {
        for x in c.to_array() {
            f(&mut out, x);
        }
        f(&mut out, *r);
    }
    let mut levels = std::collections::BTreeMap::<(u32, u32), u64>::new();
    for r in &rays {
        // A clipped primary ray starts at its near plane (the format has no t_min): the same
        // segment, with t measured from there.
        let skip = if r.kind == RayKind::Primary {
            r.t_min
        } else {
            0.0
        };
        let origin = r.origin + skip * r.dir;
        for x in origin.to_array().into_iter().chain(r.dir.to_array()) {
            f(&mut out, x);
        }
        f(&mut out, r.t_max - skip);
        f(&mut out, r.hit_t.map_or(-1.0, |t| t - skip));
        let kind = match r.kind {
            RayKind::Primary => 0u32,
            RayKind::Secondary => 1,
            RayKind::Shadow => 2,
        };
        out.extend_from_slice(&kind.to_le_bytes());
        out.extend_from_slice(&r.depth.to_le_bytes());
        *levels.entry((r.depth, u32::from(kind == 2))).or_default() += 1;
    }
    let written = std::fs::File::create(out_path).and_then(|mut file| file.write_all(&out));
    if let Err(e) = written {
        eprintln!("{out_path}: {e}");
        std::process::exit(1);
    }
    let level_list: Vec<String> = levels
        .iter()
        .map(|((d, k), n)| format!("{}{d}:{n}", if *k == 0 { "trace" } else { "shadow" }))
        .collect();
    println!(
        "{out_path}: {} triangles, {} spheres, {} rays ({})",
        mesh.triangles.len(),
        spheres.len(),
        rays.len(),
        level_list.join(" ")
    );
}
