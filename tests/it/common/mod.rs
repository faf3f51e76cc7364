//! Shared by the GPU test binaries: one validated device per binary (opening lavapipe and the
//! layer costs about a second), and the check that the layer said nothing.
#![allow(dead_code)]

pub mod rng;
pub mod scenes;

use lampa::gpu::{Context, ContextOptions};
use std::sync::{Arc, OnceLock};

/// The device every test of this binary shares, with the Khronos validation layer and
/// synchronisation validation on.
pub fn context() -> Arc<Context> {
    static CONTEXT: OnceLock<Arc<Context>> = OnceLock::new();
    CONTEXT
        .get_or_init(|| {
            Arc::new(
                Context::new(&ContextOptions::for_tests())
                    .expect("a Vulkan 1.3 device with validation layers"),
            )
        })
        .clone()
}

/// Whether the calling test, `module::name` in this binary, should do its work here: in the test
/// run it starts the same test again alone in a process of its own, waits for it (failing if it
/// fails) and returns false; in that process it returns true. For the tests that create and
/// destroy a Vulkan instance and device of their own: the Khronos validation layer (1.3.239,
/// Debian's) looks its per-instance and per-device data up in a map that it changes, unlocked,
/// when a device or instance is created or destroyed (`GetLayerDataPtr`, "TODO: We probably
/// should lock here"; KhronosGroup/Vulkan-ValidationLayers#4391), so a device created or
/// destroyed beside the shared device's tests on other threads crashed the whole binary inside
/// the layer (once in eight runs of it in one session).
pub fn in_a_process_of_its_own(test: &str) -> bool {
    const CHILD: &str = "LAMPA_TEST_OWN_PROCESS";
    if std::env::var_os(CHILD).is_some() {
        return true;
    }
    let output = std::process::Command::new(std::env::current_exe().unwrap())
        .args([test, "--exact", "--test-threads=1", "--nocapture"])
        .env(CHILD, "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success() && stdout.contains("1 passed"),
        "{test} in a process of its own: {}\n{stdout}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    false
}

/// Fails the test if the validation layer has reported anything so far in this binary.
#[track_caller]
pub fn assert_no_validation_messages(ctx: &Context) {
    ctx.assert_no_validation_messages();
}

/// The f64 reference image of `scene` at time `t`, in the scene's own shading.
pub fn reference_image(scene: &lampa::Scene, t: f64) -> lampa::reference::ReferenceImage {
    let world = lampa::scene::tessellate::build_world(scene);
    let lights: Vec<_> = scene
        .lights
        .iter()
        .map(|l| lampa::scene::animation::pose(l, t))
        .collect();
    lampa::reference::render(scene, &world, &lights, scene.render.shading)
}

/// Renders `scene` at `t` on the GPU, and its reference image; fails on any non-finite pixel.
pub fn render_with_reference(
    ctx: &Arc<Context>,
    scene: lampa::Scene,
    t: f64,
) -> (lampa::Frame, lampa::reference::ReferenceImage) {
    let expected = reference_image(&scene, t);
    let frame = lampa::Renderer::new(ctx.clone(), scene)
        .unwrap()
        .render(t)
        .unwrap();
    for (i, p) in frame.pixels.iter().enumerate() {
        assert!(p.is_finite(), "pixel {i} is {p:?}");
    }
    (frame, expected)
}

/// The pixels away from silhouettes and depth edges (as the reference sees them), each as
/// (x, y, GPU radiance, reference radiance).
pub fn interior_pixels<'a>(
    frame: &'a lampa::Frame,
    expected: &'a lampa::reference::ReferenceImage,
) -> impl Iterator<Item = (u32, u32, glam::DVec3, glam::DVec3)> + 'a {
    (0..frame.height)
        .flat_map(move |y| (0..frame.width).map(move |x| (x, y)))
        .filter(|&(x, y)| !expected.info_at(x, y).is_some_and(|i| i.near_edge))
        .filter_map(|(x, y)| {
            Some((
                x,
                y,
                frame.get(x, y).as_dvec3(),
                expected.radiance_at(x, y)?,
            ))
        })
}

/// lampa's compiled build script (build.rs) from this very build, to run over other shader
/// folders.
pub fn build_script() -> std::path::PathBuf {
    let profile_dir = std::env::current_exe()
        .unwrap()
        .parent()
        .and_then(std::path::Path::parent)
        .unwrap()
        .to_path_buf();
    std::fs::read_dir(profile_dir.join("build"))
        .unwrap()
        .flatten()
        .map(|e| e.path().join("build-script-build"))
        .filter(|p| {
            p.exists()
                && p.parent()
                    .unwrap()
                    .file_name()
                    .unwrap()
                    .to_string_lossy()
                    .starts_with("lampa-")
        })
        .max_by_key(|p| p.metadata().and_then(|m| m.modified()).ok())
        .expect("lampa's compiled build script")
}

/// The value of specialisation constant `name` in the first pass of `scene`'s plan for any
/// device (the trace pass, in raytrace mode).
pub fn planned_constant(scene: &lampa::Scene, name: &str) -> u32 {
    let world = lampa::scene::tessellate::build_world(scene);
    let caps = lampa::plan::DeviceCaps::unlimited();
    let plan = lampa::plan::plan(scene, &caps, &world).unwrap();
    plan.passes[0]
        .specialisation
        .iter()
        .find(|c| c.name == name)
        .unwrap_or_else(|| panic!("no {name} in {:?}", plan.passes[0].name))
        .value
}
