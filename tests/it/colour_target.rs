//! Issue 10: the plan's 8-bit colour target for 8-bit outputs. An 8-bit store rounds in the
//! driver, not in lampa's f64 encoder, so every test here renders the same scene twice, through
//! the float target (the library's default) and through the 8-bit one the plan picks for a PNG,
//! and holds the 8-bit bytes to what the f64 encoder makes of the float frame.

use lampa::glam::DVec3;
use lampa::plan::{Format, FrameOutput, PlanOptions};
use lampa::scene::{Encoding, Shading};
use lampa::{capture, Frame, Light, Material, Object, Renderer, Scene};

use crate::common;

/// With MSAA, the share of channels (per mille) allowed more than one step from the float
/// path's: silhouette and highlight pixels, where samples leave [0, 1] (see the test). Measured
/// on lavapipe (Mesa 22.3.6): at most 22 of this 96x64 scene's 18 432 channels (1.2 per mille),
/// in pixel shading; 5 allows four times that before a change in the resolve goes unnoticed.
const MSAA_CLAMPED_PER_MILLE: usize = 5;

fn png_options() -> PlanOptions {
    PlanOptions {
        output: FrameOutput::Png,
        ..Default::default()
    }
}

/// Renders `scene` at t = 0 through the float target and through the 8-bit target the plan
/// picks for a PNG, checking that the plan picked `format` for the latter.
fn both(scene: &Scene, format: Format) -> (Frame, Frame) {
    let ctx = common::context();
    let mut float = Renderer::new(ctx.clone(), scene.clone()).unwrap();
    assert_eq!(float.plan().target.format, Format::Rgba32Float);
    let mut eight = Renderer::with_options(ctx.clone(), scene.clone(), png_options()).unwrap();
    assert_eq!(eight.plan().target.format, format);
    assert_eq!(eight.plan().target.readback, "rgb8");
    let (a, b) = (float.render(0.0).unwrap(), eight.render(0.0).unwrap());
    assert!(!a.is_rgb8() && b.is_rgb8());
    (a, b)
}

/// Channels of `eight` against the f64 encoding of `float`: how many differ by one step, and
/// the largest difference.
fn steps(float: &Frame, eight: &Frame, encoding: Encoding) -> (usize, u8) {
    let ours = capture::encode_rgb8(float, encoding);
    let (e, theirs) = eight.rgb8().unwrap();
    assert_eq!(e, encoding);
    assert_eq!(ours.len(), theirs.len());
    let diff = ours.iter().zip(theirs).map(|(a, b)| a.abs_diff(*b));
    let one = diff.clone().filter(|&d| d == 1).count();
    (one, diff.max().unwrap_or(0))
}

/// A plane facing the camera, lit per pixel by a point light close to it with quadratic
/// attenuation: every pixel a different float, falling smoothly from above 1 (clamped) at the
/// centre to below 0.01 at the corners, the green and blue channels 10 and 100 times darker, so
/// the three together sweep [0, 1] densely, the dark end (where sRGB's steps are finest) too.
fn ramp(encoding: Encoding) -> Scene {
    let mut scene = Scene::default();
    scene.output.width = 384;
    scene.output.height = 384;
    scene.output.encoding = encoding;
    scene.render.shading = Shading::Pixel;
    scene.lighting.ambient = DVec3::ZERO;
    scene.camera.eye = DVec3::new(0.0, 0.0, 5.0);
    scene.camera.target = DVec3::ZERO;
    scene.camera.fov_y = 60.0;
    let white = scene.add_material(Material::diffuse("white", [1.0; 3]));
    scene
        .objects
        .push(Object::plane([0.0; 3], [0.0, 0.0, 1.0], [8.0, 8.0]).with_material(white));
    scene.lights.push(
        Light::point([0.0, 0.0, 0.6])
            .with_colour([1.0, 0.1, 0.01])
            .with_attenuation([0.0, 0.0, 1.0]),
    );
    scene
}

/// The measurement the plan's choice of `_SRGB` rests on (plan::colour_target): lavapipe's sRGB
/// store against the f64 curve over 442 368 float inputs, and its UNORM store against x * 255
/// rounded. The counts are printed for the plan's comment; the test holds the bound of one step.
#[test]
fn the_8bit_stores_round_within_one_step_of_the_f64_encoder() {
    for (encoding, format) in [
        (Encoding::Linear, Format::Rgba8Unorm),
        (Encoding::Srgb, Format::Rgba8Srgb),
    ] {
        let (float, eight) = both(&ramp(encoding), format);
        let distinct: std::collections::BTreeSet<u32> = float
            .pixels
            .iter()
            .flat_map(|p| p.to_array())
            .filter(|v| (0.0..1.0).contains(v))
            .map(f32::to_bits)
            .collect();
        let codes: std::collections::BTreeSet<u8> =
            eight.rgb8().unwrap().1.iter().copied().collect();
        let (one, max) = steps(&float, &eight, encoding);
        let channels = float.pixels.len() * 3;
        eprintln!(
            "{format:?}: {channels} channels, {} distinct floats in [0, 1), {} codes hit; \
             {one} one step off the f64 encoder ({:.3}%), at most {max}",
            distinct.len(),
            codes.len(),
            100.0 * one as f64 / channels as f64
        );
        // The ramp must reach across the codes, or it measures nothing.
        assert!(codes.len() > 200, "{} codes", codes.len());
        assert!(max <= 1, "{format:?} is {max} steps off the f64 encoder");
    }
    common::assert_no_validation_messages(&common::context());
}

/// A lit scene with every kind of light and a highlight, for the same-bytes test.
fn lit(shading: Shading, samples: u32, encoding: Encoding) -> Scene {
    let mut scene = Scene::default();
    scene.output.width = 96;
    scene.output.height = 64;
    scene.output.samples = samples;
    scene.output.encoding = encoding;
    scene.render.shading = shading;
    let red = scene.add_material(Material::phong("red", [0.8, 0.1, 0.1], [1.0; 3], 32.0));
    let grey = scene.add_material(Material::diffuse("grey", [0.6; 3]));
    scene
        .objects
        .push(Object::sphere([0.0, 1.0, 0.0], 1.0).with_material(red));
    scene
        .objects
        .push(Object::plane([0.0; 3], [0.0, 1.0, 0.0], [8.0, 8.0]).with_material(grey));
    scene.lights.push(Light::point([2.0, 4.0, 3.0]));
    scene
        .lights
        .push(Light::directional([-1.0, -1.0, 0.0]).with_colour([0.2, 0.2, 0.4]));
    scene
        .lights
        .push(Light::spot([-2.0, 3.0, 1.0], [0.5, -1.0, 0.0], 25.0).with_exponent(4.0));
    scene
}

/// The PNG a frame from the 8-bit target makes is the float path's, within one step per
/// channel: the store rounds in single precision (or through the driver's sRGB curve), and with
/// MSAA the resolve averages rounded samples, each within half a step, so the average is too and
/// rounding it moves at most one step. Both PNGs are decoded and compared channel by channel.
#[test]
fn the_8bit_path_writes_the_float_paths_png_within_one_step() {
    for encoding in [Encoding::Linear, Encoding::Srgb] {
        let format = match encoding {
            Encoding::Linear => Format::Rgba8Unorm,
            Encoding::Srgb => Format::Rgba8Srgb,
        };
        for shading in [Shading::Vertex, Shading::Pixel] {
            for samples in [1, 4] {
                let (float, eight) = both(&lit(shading, samples, encoding), format);
                let decode =
                    |png: Vec<u8>| image::load_from_memory(&png).unwrap().to_rgb8().into_raw();
                let a = decode(capture::encode_png(&float, encoding).unwrap());
                let b = decode(capture::encode_png(&eight, encoding).unwrap());
                assert_eq!(
                    b,
                    eight.rgb8().unwrap().1,
                    "the PNG holds the frame's bytes"
                );
                let apart = |n: u8| {
                    a.iter()
                        .zip(&b)
                        .filter(|(x, y)| x.abs_diff(**y) > n)
                        .count()
                };
                let (one, far) = (apart(0) - apart(1), apart(1));
                let max = a
                    .iter()
                    .zip(&b)
                    .map(|(x, y)| x.abs_diff(*y))
                    .max()
                    .unwrap_or(0);
                eprintln!(
                    "{encoding:?}, {shading:?}, {samples} sample(s): of {} channels, {one} one \
                     step apart, {far} more (at most {max})",
                    a.len()
                );
                if samples == 1 {
                    assert!(max <= 1, "{encoding:?}, {shading:?}: {max} steps apart");
                } else {
                    // A sample outside its triangle takes the colour extrapolated to the pixel
                    // centre, and a pixel-shaded highlight exceeds 1: the 8-bit target clamps
                    // each sample before the resolve averages them (as OpenGL's RGBA8
                    // framebuffer does; opengl_fixed_function holds that frame to GL's), the
                    // float path clamps the average. Elsewhere the bound above holds.
                    assert!(
                        far * 1000 <= a.len() * MSAA_CLAMPED_PER_MILLE,
                        "{encoding:?}, {shading:?}, {samples} samples: {far} channels apart"
                    );
                }
            }
        }
    }
    common::assert_no_validation_messages(&common::context());
}

/// The raytrace kernel's 8-bit target (plan::colour_target): it stores each pixel once, its
/// samples averaged in float, so an 8-bit PNG gets an RGBA8 UNORM storage image, sRGB encoded by
/// the kernel in f32 (trace_kernel.glsl's trace_target_texel). Held, as the raster pass's stores
/// above, to one step of the f64 encoder over the same dense ramp, and over Whitted's mirrors and
/// glass with four samples a pixel. The counts are printed for the plan's reason.
#[test]
fn the_trace_kernels_8bit_target_encodes_within_one_step_of_the_f64_encoder() {
    let mut whitted = common::scenes::shipped("whitted");
    whitted.output.width = 160;
    whitted.output.height = 120;
    whitted.output.samples = 4;
    for (name, mut scene, encoding) in [
        ("ramp", ramp(Encoding::Linear), Encoding::Linear),
        ("ramp", ramp(Encoding::Srgb), Encoding::Srgb),
        ("whitted", whitted.clone(), Encoding::Srgb),
        ("whitted", whitted, Encoding::Linear),
    ] {
        scene.render.mode = lampa::scene::Mode::Raytrace;
        scene.output.encoding = encoding;
        let (float, eight) = both(&scene, Format::Rgba8Unorm);
        let codes: std::collections::BTreeSet<u8> =
            eight.rgb8().unwrap().1.iter().copied().collect();
        let (one, max) = steps(&float, &eight, encoding);
        let channels = float.pixels.len() * 3;
        eprintln!(
            "{name}, {encoding:?}: {channels} channels, {} codes hit; {one} one step off the f64 \
             encoder ({:.3}%), at most {max}",
            codes.len(),
            100.0 * one as f64 / channels as f64
        );
        assert!(codes.len() > 150, "{name}: {} codes", codes.len());
        assert!(
            max <= 1,
            "{name}, {encoding:?}: {max} steps off the f64 encoder"
        );
    }
    common::assert_no_validation_messages(&common::context());
}

/// What averages on the host, traces, or keeps floats gets the float target, with its reason.
#[test]
fn averaged_traced_and_float_outputs_keep_the_float_target() {
    let ctx = common::context();
    let mut jittered = lit(Shading::Vertex, 2, Encoding::Srgb);
    jittered.output.width = 16;
    jittered.output.height = 16;
    let r = Renderer::with_options(ctx.clone(), jittered.clone(), png_options()).unwrap();
    assert_eq!(r.plan().target.format, Format::Rgba32Float);
    assert!(
        r.plan().target.reason.contains("jittered"),
        "{}",
        r.plan().target.reason
    );
    let exr = PlanOptions {
        output: FrameOutput::Exr,
        ..Default::default()
    };
    let mut one = jittered;
    one.output.samples = 1;
    let r = Renderer::with_options(ctx.clone(), one.clone(), exr).unwrap();
    assert_eq!(r.plan().target.format, Format::Rgba32Float);
    assert!(r.plan().target.reason.contains("EXR"));
    // Hybrid's trace pass reads the raster pass's colour back and composites in float.
    let mut hybrid = one;
    hybrid.render.mode = lampa::scene::Mode::Hybrid;
    let r = Renderer::with_options(ctx.clone(), hybrid, png_options()).unwrap();
    assert_eq!(r.plan().target.format, Format::Rgba32Float);
    assert!(r.plan().target.reason.contains("hybrid"));
    common::assert_no_validation_messages(&ctx);
}

/// Issue 10: the frame loop allocates no frame-sized buffer per frame. The frame render_each
/// lends is the same buffer for every frame, within a call and across calls, and the PNG
/// buffers are reused as well.
#[test]
fn render_each_lends_the_same_frame_buffer_every_frame() {
    let ctx = common::context();
    let mut scene = lit(Shading::Vertex, 1, Encoding::Srgb);
    scene.output.width = 32;
    scene.output.height = 24;
    for options in [png_options(), PlanOptions::default()] {
        let mut renderer = Renderer::with_options(ctx.clone(), scene.clone(), options).unwrap();
        let mut png = capture::PngBuffers::default();
        let mut seen = Vec::new();
        for times in [[0.0, 0.1, 0.2], [0.3, 0.4, 0.5]] {
            renderer
                .render_each(&times, |_, frame| {
                    let data = match frame.rgb8() {
                        Some((_, bytes)) => bytes.as_ptr() as usize,
                        None => frame.pixels.as_ptr() as usize,
                    };
                    let encoded = png.encode(frame, Encoding::Srgb)?.as_ptr() as usize;
                    seen.push((data, encoded));
                    Ok(())
                })
                .unwrap();
        }
        assert_eq!(seen.len(), 6);
        // The same still scene each time, so the same PNG size: its buffer is never regrown.
        assert!(seen.iter().all(|s| *s == seen[0]), "{seen:?}");
    }
    common::assert_no_validation_messages(&ctx);
}
