//! The library as a capture test or an engine experiment uses it: scenes built in code are
//! validated by the renderer, lights posed by the caller, per-frame timings, and the example
//! programs under tests/examples run as users would run them.

use crate::common;
use lampa::glam::DVec3;
use lampa::{Light, Material, Motion, Object, Renderer, Scene};

fn sphere_on_plane(width: u32, height: u32) -> Scene {
    let mut scene = Scene::default();
    scene.output.width = width;
    scene.output.height = height;
    let red = scene.add_material(Material::phong("red", [0.8, 0.1, 0.1], [1.0; 3], 32.0));
    scene
        .objects
        .push(Object::sphere([0.0, 1.0, 0.0], 1.0).with_material(red));
    scene
        .objects
        .push(Object::plane([0.0; 3], [0.0, 1.0, 0.0], [8.0, 8.0]));
    scene
        .lights
        .push(Light::point([2.0, 4.0, 3.0]).with_motion(Motion::Orbit {
            center: DVec3::new(0.0, 4.0, 0.0),
            axis: DVec3::Y,
            radius: 3.0,
            period: 4.0,
            phase: 0.0,
        }));
    scene
}

#[test]
fn a_bad_scene_built_in_code_is_an_input_error_before_any_gpu_work() {
    let ctx = common::context();
    let mut scene = sphere_on_plane(32, 24);
    scene.output.width = 0;
    let Err(e) = Renderer::new(ctx.clone(), scene) else {
        panic!("width 0 was accepted");
    };
    assert!(matches!(e, lampa::Error::Scene(_)), "{e}");
    assert_eq!(e.exit_code(), 2);
    assert_eq!(
        e.to_string(),
        "scene built in code: output.width = 0 is out of range: allowed 1 to 65536 (pixels)"
    );
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn a_scene_prepared_before_the_device_opened_renders_as_one_given_to_the_renderer() {
    // Prepared on a thread of its own, before any device: the world, and the BVH of a traced
    // scene (a mirror makes it hybrid).
    let mut scene = sphere_on_plane(48, 32);
    let mirror = scene.add_material(Material::mirror("mirror", [0.8; 3]));
    scene.objects[1].material = Some(mirror);
    let given = scene.clone();
    let prepared = std::thread::spawn(move || {
        lampa::plan::Prepared::new(scene, lampa::plan::PlanOptions::default())
    })
    .join()
    .unwrap()
    .unwrap();
    let ctx = common::context();
    let mut from_prepared = Renderer::from_prepared(ctx.clone(), prepared).unwrap();
    assert_eq!(from_prepared.plan().mode, "hybrid");
    assert!(from_prepared.plan().bvh.is_some());
    let mut from_scene = Renderer::new(ctx.clone(), given).unwrap();
    assert_eq!(from_prepared.plan().passes, from_scene.plan().passes);
    let (a, b) = (
        from_prepared.render(0.5).unwrap(),
        from_scene.render(0.5).unwrap(),
    );
    assert_eq!(a.pixels, b.pixels, "the same plan over the same BVH");
    common::assert_no_validation_messages(&ctx);

    // A bad scene is refused before any device is involved.
    let mut bad = sphere_on_plane(48, 32);
    bad.output.height = 0;
    let e = lampa::plan::Prepared::new(bad, Default::default()).unwrap_err();
    assert!(matches!(e, lampa::Error::Scene(_)), "{e}");
}

/// Posing the scene's own lights at `t` and handing them in renders what `render(t)` renders;
/// lights posed elsewhere render something else.
#[test]
fn lights_posed_by_the_caller_light_the_frame() {
    let ctx = common::context();
    let scene = sphere_on_plane(32, 24);
    let mut renderer = Renderer::new(ctx.clone(), scene.clone()).unwrap();
    let by_time = renderer.render(1.0).unwrap();
    // A different time, so only the lights handed in can make the frames agree.
    let posed = renderer
        .render_with_lights(3.0, &scene.lights_at(1.0))
        .unwrap();
    let other = renderer
        .render_with_lights(1.0, &scene.lights_at(3.0))
        .unwrap();
    let largest = |a: &lampa::Frame, b: &lampa::Frame| {
        a.pixels
            .iter()
            .zip(&b.pixels)
            .map(|(p, q)| (*p - *q).abs().max_element())
            .fold(0.0f32, f32::max)
    };
    // 1e-5: the same device and inputs; only float reassociation in the driver could differ.
    assert!(largest(&by_time, &posed) < 1e-5);
    assert!(
        largest(&by_time, &other) > 0.05,
        "the light moved a quarter turn"
    );
    let e = renderer.render_with_lights(0.0, &[]).unwrap_err();
    assert!(
        e.to_string()
            .contains("0 lights given, but the scene has 1"),
        "{e}"
    );
    let mut bad = scene.lights_at(0.0);
    bad[0].cutoff = f64::NAN;
    let e = renderer.render_with_lights(0.0, &bad).unwrap_err();
    assert!(e.to_string().contains("light[0].cutoff"), "{e}");
    common::assert_no_validation_messages(&ctx);
}

/// One timing per frame, however many jittered passes the plan averages (8 samples on lavapipe,
/// whose MSAA stops at 4, take two).
#[test]
fn timings_are_per_frame() {
    let ctx = common::context();
    let mut scene = sphere_on_plane(16, 12);
    scene.output.samples = 8;
    let mut renderer = Renderer::new(ctx.clone(), scene).unwrap();
    let jitter = renderer.plan().sampling.jitter_passes;
    renderer
        .render_sequence(&[0.0, 0.5, 1.0], |_, _| Ok(()))
        .unwrap();
    renderer.render(2.0).unwrap();
    let timings = renderer.take_timings();
    let frames: Vec<u64> = timings.iter().map(|t| t.frame).collect();
    assert_eq!(frames, [0, 1, 2, 3]);
    let times: Vec<f64> = timings.iter().map(|t| t.time).collect();
    assert_eq!(times, [0.0, 0.5, 1.0, 2.0]);
    for t in &timings {
        assert_eq!(t.jitter_passes, jitter);
        let sum: f64 = t.passes.iter().map(|p| p.gpu_ms).sum();
        assert!((t.gpu_ms - sum).abs() <= 1e-9 * sum.max(1.0), "{t:?}");
        assert!(t.gpu_ms > 0.0 && t.readback_ms >= 0.0, "{t:?}");
    }
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn the_library_bench_reports_every_frame() {
    let ctx = common::context();
    let options = lampa::bench::BenchOptions {
        frames: 3,
        warm_up: 1,
        encode: false,
        ..Default::default()
    };
    let report = lampa::bench::bench(&ctx, sphere_on_plane(16, 12), "sphere", &options).unwrap();
    assert_eq!(report.per_frame.len(), 3);
    assert_eq!(report.encode_ms, None, "--no-encode");
    assert!(report.per_frame.iter().all(|f| f.encode_ms.is_none()));
    assert!(
        report.driver.starts_with(&ctx.info().driver),
        "{}",
        report.driver
    );
    let json = serde_json::to_value(&report).unwrap();
    for key in [
        "device",
        "driver",
        "width",
        "height",
        "frames",
        "wall_ms",
        "passes",
        "bvh_build_ms",
        "triangles",
    ] {
        assert!(json.get(key).is_some(), "{key} in {json}");
    }
    common::assert_no_validation_messages(&ctx);
}

/// The example programs, as `cargo test` builds them (beside this test binary's folder).
fn example(name: &str) -> std::process::Output {
    let exe = std::env::current_exe().unwrap();
    let folder = exe.parent().and_then(|deps| deps.parent()).unwrap();
    let path = folder.join("examples").join(name);
    assert!(
        path.exists(),
        "{} is missing: `cargo test` builds the examples before the tests",
        path.display()
    );
    std::process::Command::new(&path)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("CARGO_MANIFEST_DIR", env!("CARGO_MANIFEST_DIR"))
        .env_remove("LAMPA_BLESS")
        .output()
        .unwrap()
}

#[test]
fn the_golden_example_passes() {
    let out = example("golden_sphere");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.starts_with("matched: "), "{text}");
}

#[test]
fn the_moving_light_example_times_ten_frames() {
    let out = example("moving_light");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(rows.len(), 10, "{text}");
    assert!(rows[9].trim_start().starts_with('9'), "{text}");
}
