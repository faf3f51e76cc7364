//! The four exercise scenes, in both shadings, on the GPU against the double-precision reference
//! image (one ray per pixel centre through the same triangles), and the default scene against its
//! golden image. Small images keep lavapipe and the CPU reference fast.

use crate::common;

use lampa::compare::{self, Metric};
use lampa::scene::{self, Scene, Shading};
use lampa::Renderer;
use std::path::PathBuf;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The scene at 160 pixels wide (its own aspect ratio), one sample per pixel: the reference
/// casts one ray through each pixel centre, and so does a single-sample raster.
fn small(name: &str, shading: Shading) -> Scene {
    let mut s = scene::load_scene(&repo().join("assets/scenes").join(name)).unwrap();
    let aspect = f64::from(s.output.height) / f64::from(s.output.width);
    s.output.width = 160;
    s.output.height = (160.0 * aspect).round() as u32;
    s.output.samples = 1;
    s.render.shading = shading;
    s
}

fn check_scene(name: &str, t: f64) {
    let ctx = common::context();
    for shading in [Shading::Pixel, Shading::Vertex] {
        let (frame, expected) = common::render_with_reference(&ctx, small(name, shading), t);
        // Away from silhouettes the two compute the same equation on the same interpolated
        // inputs; f32 against f64 and the GPU's perspective-correct interpolation stay within
        // 1e-3 of linear radiance (a quarter of an 8-bit step; measured: at most 1.2e-4).
        let (mut worst, mut compared) = (0.0f64, 0);
        for (_, _, got, want) in common::interior_pixels(&frame, &expected) {
            worst = worst.max((got - want).abs().max_element());
            compared += 1;
        }
        assert!(
            worst < 1e-3,
            "{name} {shading:?}: worst interior error {worst:.3e}"
        );
        assert!(compared > (frame.width * frame.height / 2) as usize);

        // The whole image, silhouettes included: ꟻLIP. Both sample pixel centres, so they differ
        // only where a centre lies within rounding of an edge (measured: mean at most 3.3e-5).
        // 0.001 is about a dozen of this image's pixels flipped between two surfaces.
        let whole = compare::compare_frames(
            &frame,
            &expected.to_frame(),
            Metric::Flip { max_mean: 0.001 },
        )
        .unwrap();
        assert!(whole.passed, "{name} {shading:?}: {}", whole.summary());
        eprintln!(
            "{name} {shading:?}: {compared} interior pixels, worst {worst:.2e}; {}",
            whole.summary()
        );
    }
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn materials_matches_the_reference() {
    check_scene("materials.toml", 0.0);
}

#[test]
fn moving_light_matches_the_reference() {
    check_scene("moving-light.toml", 1.3);
}

#[test]
fn spheres_matches_the_reference() {
    check_scene("spheres.toml", 2.1);
}

#[test]
fn room_matches_the_reference() {
    check_scene("room.toml", 0.7);
}

/// A regression guard for the whole pipeline, through the golden-image helper users get:
/// the built-in room at 4x MSAA, as blessed from lavapipe. ꟻLIP mean 0.005: lavapipe may round a
/// last bit differently across Mesa versions, which moves a few pixels by one 8-bit step.
#[test]
fn default_scene_matches_its_golden_image() {
    let ctx = common::context();
    let mut scene = scene::builtin::default_scene().unwrap();
    scene.output.width = 160;
    scene.output.height = 120;
    let mut renderer = Renderer::new(ctx.clone(), scene).unwrap();
    let frame = renderer.render(0.5).unwrap();
    lampa::Golden::new("room-160x120-t0.5")
        .folder(repo().join("tests/golden"))
        .metric(Metric::Flip { max_mean: 0.005 })
        .assert(&frame);
    common::assert_no_validation_messages(&ctx);
}
