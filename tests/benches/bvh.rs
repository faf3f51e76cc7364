//! The BVH build, from traced primitives to the GPU layout, for a 1M-triangle mesh (a finely
//! tessellated sphere, 998,000 triangles): `cargo bench --bench bvh`. The goal is at least 5
//! million triangles per second on the 2-core reference machine. Before the timed runs it prints,
//! per preset, the best of three builds' time (and its CPU time), the tree's SAH cost
//! (lampa::bvh::sah_cost), and what a ray costs in it: the nodes and primitives that 20,000 rays
//! from around the mesh test on average in the CPU twin of the GPU walk (lampa::bvh::traverse),
//! a count that the machine's load does not move. Then the same for a real scanned mesh: the
//! nodes and primitives per ray of the f64 reference's whole ray tree (primary, reflected and
//! shadow rays) of assets/scenes/bunny.toml at 160x120, walked in each preset's tree.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::DVec3;
use lampa::bvh::traverse::{closest, Work};
use lampa::bvh::{build, Bvh, Preset, Primitive, DEFAULT_PRESET};
use std::time::Instant;

fn mesh() -> Vec<Primitive> {
    let m = lampa::scene::tessellate::sphere(DVec3::new(0.5, 1.0, -2.0), 3.0, 1000);
    m.triangles
        .iter()
        .map(|t| Primitive::Triangle {
            positions: t.map(|i| m.positions[i as usize]),
            normals: t.map(|i| m.normals[i as usize]),
            material: 0,
        })
        .collect()
}

/// Mean nodes and primitives tested per ray, for rays from a sphere of radius 12 around the
/// mesh's centre towards points within its radius (a fixed sequence: every preset gets the same
/// rays); coordinates are camera-relative, as the tree's.
fn work_per_ray(bvh: &Bvh, eye: DVec3) -> (f64, f64) {
    let mut state = 0x2545f4914f6cdd1du64;
    let mut unit = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut point = |r: f64| DVec3::new(unit() - 0.5, unit() - 0.5, unit() - 0.5).normalize() * r;
    let centre = DVec3::new(0.5, 1.0, -2.0);
    let rays = 20_000;
    let mut work = Work::default();
    for _ in 0..rays {
        let origin = centre + point(12.0);
        let target = centre + point(3.0) * 0.9;
        let dir = (target - origin).normalize();
        closest(
            bvh,
            (origin - eye).as_vec3(),
            dir.as_vec3(),
            f64::INFINITY,
            &mut work,
        );
    }
    (
        work.nodes as f64 / rays as f64,
        work.primitives as f64 / rays as f64,
    )
}

/// Per preset, the work per ray of the bunny scene's ray tree in its tree.
fn bunny_work() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/scenes/bunny.toml");
    let mut scene = lampa::scene::load_scene(path.as_ref()).expect("the bunny scene loads");
    (scene.output.width, scene.output.height) = (160, 120);
    let tracer = lampa::reference::RayTracer::new(&scene, 0.0);
    let rays = tracer.ray_tree(&Default::default());
    let world = lampa::scene::tessellate::build_world(&scene);
    let prims = lampa::bvh::primitives(&scene, &world);
    let eye = scene.camera.eye;
    for preset in Preset::ALL {
        let bvh = build(&prims, eye, &[0, 1, 2, 3], preset).unwrap();
        let mut work = Work::default();
        for r in &rays {
            let skip = if r.kind == lampa::reference::RayKind::Primary {
                r.t_min
            } else {
                0.0
            };
            let (o, d) = ((r.origin + skip * r.dir).as_vec3(), r.dir.as_vec3());
            let t_max = r.t_max - skip;
            if r.kind == lampa::reference::RayKind::Shadow {
                lampa::bvh::traverse::any(&bvh, o, d, t_max, &mut work);
            } else {
                closest(&bvh, o, d, t_max, &mut work);
            }
        }
        let n = rays.len() as f64;
        println!(
            "bunny ({} triangles, {} rays), preset {:>9}: SAH cost {:6.2}, per ray {:5.2} nodes \
             {:5.2} primitives",
            prims.len(),
            rays.len(),
            preset.name(),
            bvh.sah_cost,
            work.nodes as f64 / n,
            work.primitives as f64 / n
        );
    }
}

/// User and system CPU seconds of this process so far (Linux's /proc/self/stat, in clock ticks
/// of 1/100 s; 0 where it cannot be read).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command name (which may hold spaces) in parentheses: utime and stime are
    // the 12th and 13th.
    let rest = stat.rsplit(')').next().unwrap_or("");
    let field = |i: usize| {
        rest.split_whitespace()
            .nth(i)
            .and_then(|w| w.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (field(11) + field(12)) / 100.0
}

fn bench(c: &mut Criterion) {
    let prims = mesh();
    let eye = DVec3::new(0.0, 1.0, 8.0);
    let n = prims.len() as f64;
    // Best of three per preset, with the process's CPU time of that build: on a shared machine
    // the wall time swings with the load, the CPU time (both cores' work) far less.
    for preset in Preset::ALL {
        let mut best = (f64::INFINITY, 0.0);
        let mut bvh = None;
        for _ in 0..3 {
            let (cpu0, start) = (cpu_seconds(), Instant::now());
            let built = build(&prims, eye, &[0], preset).unwrap();
            let wall = start.elapsed().as_secs_f64();
            if wall < best.0 {
                best = (wall, cpu_seconds() - cpu0);
            }
            bvh = Some(built);
        }
        let (s, cpu) = best;
        let bvh = bvh.unwrap();
        let (nodes, prims) = work_per_ray(&bvh, eye);
        println!(
            "preset {:>9}: {:7.1} ms ({:6.1} CPU-ms), {:5.2} Mtri/s, SAH cost {:6.2}, per ray \
             {nodes:5.2} nodes {prims:5.2} primitives, {} nodes, depth {}",
            preset.name(),
            s * 1e3,
            cpu * 1e3,
            n / s / 1e6,
            bvh.sah_cost,
            bvh.nodes.len(),
            bvh.depth
        );
    }
    bunny_work();
    let mut group = c.benchmark_group("bvh");
    group.sample_size(10);
    group.throughput(Throughput::Elements(prims.len() as u64));
    for preset in [Preset::Morton, Preset::Fastest, DEFAULT_PRESET] {
        group.bench_function(format!("build_1M_{}", preset.name()), |b| {
            b.iter(|| build(&prims, eye, &[0], preset).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
