//! The BVH build, from traced primitives to the GPU layout, for a 1M-triangle mesh (a finely
//! tessellated sphere, 998,000 triangles): `cargo bench --bench bvh`. The goal is at least 5
//! million triangles per second on the 2-core reference machine. Before the timed runs it prints,
//! per obvhs preset, the best of three builds' time (and its CPU time) and the tree's SAH cost (lampa::bvh::sah_cost).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::DVec3;
use lampa::bvh::{build, Preset, Primitive, DEFAULT_PRESET};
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
        println!(
            "preset {:>9}: {:7.1} ms ({:6.1} CPU-ms), {:5.2} Mtri/s, SAH cost {:7.2}, {} nodes, depth {}",
            preset.name(),
            s * 1e3,
            cpu * 1e3,
            n / s / 1e6,
            bvh.sah_cost,
            bvh.nodes.len(),
            bvh.depth
        );
    }
    let mut group = c.benchmark_group("bvh");
    group.sample_size(10);
    group.throughput(Throughput::Elements(prims.len() as u64));
    for preset in [Preset::Fastest, DEFAULT_PRESET] {
        group.bench_function(format!("build_1M_{}", preset.name()), |b| {
            b.iter(|| build(&prims, eye, &[0], preset).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
