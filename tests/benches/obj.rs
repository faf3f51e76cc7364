//! OBJ loading speed: lampa's whole load (checking scan, MTL, normals) against `tobj` parsing the
//! same text alone, in MB/s of OBJ text. Run with `cargo bench --bench obj`.
//!
//! The mesh is a bumpy sphere of 100,352 triangles without normals or `s` lines (3.5 MB, as a
//! scanned model), generated here so that the numbers do not depend on a download; the
//! Stanford bunny in assets/models is timed too.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use lampa::scene::obj::{self, NormalMode, NormalOptions};
use std::fmt::Write as _;
use std::path::Path;

/// A UV sphere of `n` stacks and `n` slices, its radius rippled so that no two faces are
/// coplanar, written as `v` and `f` lines with six decimals (as exporters do).
fn bumpy_sphere(n: usize) -> String {
    let mut text = String::new();
    for i in 0..=n {
        let theta = std::f64::consts::PI * i as f64 / n as f64;
        for j in 0..n {
            let phi = std::f64::consts::TAU * j as f64 / n as f64;
            let r = 1.0 + 0.05 * (5.0 * theta).sin() * (7.0 * phi).cos();
            let (x, y, z) = (
                r * theta.sin() * phi.cos(),
                r * theta.cos(),
                r * theta.sin() * phi.sin(),
            );
            writeln!(text, "v {x:.6} {y:.6} {z:.6}").unwrap();
        }
    }
    for i in 0..n {
        for j in 0..n {
            let a = i * n + j + 1;
            let b = i * n + (j + 1) % n + 1;
            let c = (i + 1) * n + (j + 1) % n + 1;
            let d = (i + 1) * n + j + 1;
            writeln!(text, "f {a} {c} {b}\nf {a} {d} {c}").unwrap();
        }
    }
    text
}

fn tobj_alone(text: &str) -> usize {
    let options = tobj::LoadOptions {
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj_buf(&mut text.as_bytes(), &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .expect("tobj parses the mesh");
    models.iter().map(|m| m.mesh.indices.len()).sum()
}

fn lampa_load(text: &str, options: &NormalOptions) -> usize {
    obj::load_from_str_with_options(text, Path::new("bench.obj"), &|_| None, options)
        .expect("lampa loads the mesh")
        .mesh
        .triangles
        .len()
}

fn bench(c: &mut Criterion) {
    let sphere = bumpy_sphere(224);
    let bunny = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/models/bunny.obj"
    ))
    .ok();
    let mut inputs = vec![("sphere-100k", sphere)];
    inputs.extend(bunny.map(|b| ("bunny", b)));
    for (name, text) in &inputs {
        let mut group = c.benchmark_group(format!("obj/{name}"));
        group.throughput(Throughput::Bytes(text.len() as u64));
        group.sample_size(20);
        group.bench_function("tobj alone", |b| b.iter(|| tobj_alone(text)));
        for (label, options) in [
            ("lampa auto", NormalOptions::default()),
            (
                "lampa crease 30",
                NormalOptions {
                    mode: NormalMode::Auto,
                    crease_angle: 30.0,
                },
            ),
            (
                "lampa flat",
                NormalOptions {
                    mode: NormalMode::Flat,
                    crease_angle: 180.0,
                },
            ),
        ] {
            group.bench_function(label, |b| b.iter(|| lampa_load(text, &options)));
        }
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
