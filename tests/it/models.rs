//! Issue 11: a model file is a scene. The Stanford bunny (no normals, no `s` lines) rendered from
//! its OBJ alone, on the GPU against the reference, and through the binary with render options;
//! its errors located in the OBJ; lights placed by their motion.

use crate::common;

use lampa::compare::{self, Metric};
use lampa::scene::{self, Shading};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bunny() -> PathBuf {
    repo().join("assets/models/bunny.obj")
}

fn lampa(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args(args)
        .current_dir(dir)
        .env("LAMPA_VALIDATION", "1")
        .output()
        .expect("the lampa binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn the_bunny_from_its_obj_alone_matches_the_reference_and_is_framed() {
    let ctx = common::context();
    for shading in [Shading::Pixel, Shading::Vertex] {
        let mut s = scene::load_scene(&bunny()).unwrap();
        s.output.width = 160;
        s.output.height = 120;
        s.render.shading = shading;
        let background = s.output.background;
        let (frame, expected) = common::render_with_reference(&ctx, s, 0.0);
        // As for the exercise scenes (tests/it/exercise_scenes.rs): away from silhouettes the GPU
        // and the reference compute the same equation on the same interpolated inputs, within
        // 1e-3 of linear radiance (a quarter of an 8-bit step).
        let (mut worst, mut compared) = (0.0f64, 0);
        for (_, _, got, want) in common::interior_pixels(&frame, &expected) {
            worst = worst.max((got - want).abs().max_element());
            compared += 1;
        }
        assert!(
            worst < 1e-3,
            "{shading:?}: worst interior error {worst:.3e}"
        );
        assert!(compared > (frame.width * frame.height / 2) as usize);
        // The whole image, silhouettes included; 0.002: the bunny's 3,674 small triangles put
        // more pixel centres within rounding of an edge than the exercise scenes' 0.001 allows
        // for.
        let whole = compare::compare_frames(
            &frame,
            &expected.to_frame(),
            Metric::Flip { max_mean: 0.002 },
        )
        .unwrap();
        assert!(whole.passed, "{shading:?}: {}", whole.summary());

        // Framed: the lit pixels sit inside the image, away from its borders, and fill most of
        // its height.
        let lit: Vec<(u32, u32)> = (0..frame.height)
            .flat_map(|y| (0..frame.width).map(move |x| (x, y)))
            .filter(|&(x, y)| (frame.get(x, y).as_dvec3() - background).max_element() > 0.02)
            .collect();
        let (x0, x1) = (
            lit.iter().map(|p| p.0).min().unwrap(),
            lit.iter().map(|p| p.0).max().unwrap(),
        );
        let (y0, y1) = (
            lit.iter().map(|p| p.1).min().unwrap(),
            lit.iter().map(|p| p.1).max().unwrap(),
        );
        assert!(
            x0 > 0 && y0 > 0 && x1 < frame.width - 1 && y1 < frame.height - 1,
            "{x0}..{x1} {y0}..{y1}"
        );
        assert!(y1 - y0 > frame.height / 2, "{y0}..{y1}");
        eprintln!(
            "bunny {shading:?}: {compared} interior pixels, worst {worst:.2e}; {}; lit box x {x0}..{x1}, y {y0}..{y1}",
            whole.summary()
        );
    }
    common::assert_no_validation_messages(&ctx);
}

/// Smooth normals are what make the scanned bunny look like one: under `auto` (no `s` lines) the
/// per-pixel image bends gently from pixel to pixel, where `flat` steps at every facet.
#[test]
fn the_bunny_is_smooth_under_auto_and_faceted_under_flat() {
    let ctx = common::context();
    let roughness = |normals: &str| {
        let text = format!(
            "[output]\nwidth = 160\nheight = 120\n\
             [camera]\neye = [0, 6, 22]\ntarget = [0, 4.8, 0]\nfov_y = 40\n\
             [[light]]\ntype = \"directional\"\ndirection = [0.5, -0.6, -0.6]\n\
             [[object]]\nmesh = \"{}\"\nnormals = \"{normals}\"\n",
            bunny().display()
        );
        let s = scene::parse_scene(&text, "bunny.toml".as_ref(), &scene::obj::load_with_options)
            .unwrap();
        let (frame, expected) = common::render_with_reference(&ctx, s, 0.0);
        // Mean second difference along rows, on the bunny and away from its silhouette: smooth
        // shading bends gently, a facet edge is a step.
        let on = |x: u32, y: u32| {
            let c = frame.get(x, y).as_dvec3();
            (c.max_element() > 0.02).then_some(c)
        };
        let (mut sum, mut n) = (0.0, 0);
        for (x, y, got, _) in common::interior_pixels(&frame, &expected) {
            if x == 0 || x + 1 >= frame.width || got.max_element() <= 0.02 {
                continue;
            }
            if let (Some(left), Some(right)) = (on(x - 1, y), on(x + 1, y)) {
                sum += (left + right - 2.0 * got).abs().max_element();
                n += 1;
            }
        }
        assert!(n > 1000, "{n} pixels on the bunny");
        sum / n as f64
    };
    let (smooth, flat) = (roughness("auto"), roughness("flat"));
    eprintln!("mean second difference: auto {smooth:.4}, flat {flat:.4}");
    // Measured on lavapipe: auto 0.016, flat 0.079, a fifth. Half leaves a wide margin on either
    // side: a faceted render cannot pass, and a smooth one does not fail on rounding.
    assert!(smooth < 0.5 * flat, "auto {smooth}, flat {flat}");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn render_check_and_bench_take_a_model_file_with_every_option() {
    let dir = tempfile::tempdir().unwrap();
    let model = bunny();
    let model = model.to_str().unwrap();
    let out = lampa(
        &[
            "render",
            model,
            "--width",
            "64",
            "--height",
            "80",
            "--samples",
            "4",
            "--shading",
            "vertex",
            "--mode",
            "raster",
            "-o",
            "bunny.exr",
            "--quiet",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let image = image::open(dir.path().join("bunny.exr")).unwrap();
    assert_eq!((image.width(), image.height()), (64, 80));

    let out = lampa(&["check", model, "--json"], dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(plan["passes"][0]["name"], "raster");
    assert_eq!(plan["lights"].as_array().unwrap().len(), 2, "{plan}");

    let out = lampa(
        &[
            "bench", model, "--frames", "2", "--width", "32", "--height", "24", "--json",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["triangles"], 3674);
}

#[test]
fn a_broken_model_file_exits_2_naming_its_line_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("broken.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 3\n").unwrap();
    let out = lampa(&["render", "broken.obj", "-o", "out.png"], dir.path());
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("broken.obj:3: `3`: vertex index 3 is out of range"),
        "{}",
        stderr(&out)
    );
    assert!(!dir.path().join("out.png").exists());
    // An MTL fault names the MTL file and its line.
    std::fs::write(dir.path().join("m.mtl"), "newmtl m\nKd 1 1\n").unwrap();
    std::fs::write(
        dir.path().join("tri.obj"),
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl m\nf 1 2 3\n",
    )
    .unwrap();
    let out = lampa(&["check", "tri.obj"], dir.path());
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("m.mtl:2: `Kd` takes r g b"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_light_with_both_a_position_and_a_motion_exits_2_naming_both_keys() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("both.toml"),
        "[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n\
         [[light]]\ntype = \"point\"\nposition = [1, 2, 3]\n\
         motion = { type = \"orbit\", center = [0, 0, 0], radius = 2, period = 4 }\n",
    )
    .unwrap();
    let out = lampa(&["check", "both.toml"], dir.path());
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out)
            .contains("both.toml:6:12: light[0].position and light[0].motion are both given"),
        "{}",
        stderr(&out)
    );
}
