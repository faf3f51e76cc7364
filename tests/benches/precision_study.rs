//! The precision study's cases and measure, shared by `cargo bench --bench precision` (the table in
//! README) and `tests/it/precision.rs` (its extreme ends under validation).
//!
//! One scene (a floor, a mirror wall, a glass ball, a red ball, a point light with distance
//! attenuation, a spot aimed at the red ball, a directional light, shadows at depth 6) is moved by
//! `10^k` along a direction that is no axis, or scaled uniformly about the origin with the camera
//! (eye, target, near, far) and the lights (positions, `aim_at`; attenuation `k1 / s`, `k2 / s^2`),
//! so that its image is the same in every case. Each case is rendered on the GPU in `f32` and by
//! the `f64` reference in the same mode, and the difference is measured in linear radiance.

#![allow(dead_code)]

use glam::DVec3;
use lampa::reference::{RayTracer, TraceOptions};
use lampa::scene::{Mode, Scene, Shading};
use lampa::{capture, Context, Frame, Renderer};
use std::sync::Arc;
// The traced tests' shared stage (tests/it/common/scenes.rs), from whoever includes this file: the
// bench includes it by path, the it binary's precision.rs passes its common::scenes on, so that
// the it binary holds one copy.
use super::scenes;

/// The unit direction of the offsets: not an axis, so all three coordinates grow and round.
pub fn offset_direction() -> DVec3 {
    DVec3::new(1.0, -0.8, 1.3).normalize()
}

/// One placement of the scene: scaled by `scale` about the origin, then moved by `offset`.
#[derive(Clone, Copy, Debug)]
pub struct Case {
    /// Uniform scale of everything with a length.
    pub scale: f64,
    /// Translation of everything with a position.
    pub offset: DVec3,
    /// The row's name: `offset 1e6` or `scale 1e-4`.
    pub label: &'static str,
}

impl Case {
    /// The scene moved by `10^k` along [`offset_direction`].
    pub fn offset(k: i32, label: &'static str) -> Case {
        Case {
            scale: 1.0,
            offset: offset_direction() * 10f64.powi(k),
            label,
        }
    }

    /// The scene scaled by `10^k`.
    pub fn scale(k: i32, label: &'static str) -> Case {
        Case {
            scale: 10f64.powi(k),
            offset: DVec3::ZERO,
            label,
        }
    }
}

/// The study's rows: offsets 10^0 to 10^6, scales 10^-4 to 10^6 (scale 1 is the unmoved scene).
pub fn cases() -> Vec<Case> {
    let offsets = [
        "offset 1e0",
        "offset 1e1",
        "offset 1e2",
        "offset 1e3",
        "offset 1e4",
        "offset 1e5",
        "offset 1e6",
    ];
    let scales = [
        "scale 1e-4",
        "scale 1e-3",
        "scale 1e-2",
        "scale 1e-1",
        "scale 1e0",
        "scale 1e1",
        "scale 1e2",
        "scale 1e3",
        "scale 1e4",
        "scale 1e5",
        "scale 1e6",
    ];
    let mut v: Vec<Case> = (0..)
        .zip(offsets)
        .map(|(k, label)| Case::offset(k, label))
        .collect();
    v.extend((-4..).zip(scales).map(|(k, label)| Case::scale(k, label)));
    v
}

/// Past the product's range, to find where f32 (or the scene's f64) gives out.
pub fn wide_cases() -> Vec<Case> {
    let offsets = [
        (8, "offset 1e8"),
        (10, "offset 1e10"),
        (12, "offset 1e12"),
        (14, "offset 1e14"),
    ];
    let scales = [
        (-12, "scale 1e-12"),
        (-10, "scale 1e-10"),
        (-9, "scale 1e-9"),
        (-8, "scale 1e-8"),
        (9, "scale 1e9"),
        (10, "scale 1e10"),
        (11, "scale 1e11"),
        (12, "scale 1e12"),
        (13, "scale 1e13"),
        (14, "scale 1e14"),
        (15, "scale 1e15"),
        (18, "scale 1e18"),
        (19, "scale 1e19"),
    ];
    let mut v: Vec<Case> = offsets
        .into_iter()
        .map(|(k, label)| Case::offset(k, label))
        .collect();
    v.extend(scales.into_iter().map(|(k, label)| Case::scale(k, label)));
    v
}

/// The modes the study measures: raster with vertex and with pixel shading, hybrid, raytrace.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StudyMode {
    /// `mode = "raster"`, `shading = "vertex"`.
    RasterVertex,
    /// `mode = "raster"`, `shading = "pixel"`.
    RasterPixel,
    /// `mode = "hybrid"`, pixel shading.
    Hybrid,
    /// `mode = "raytrace"`.
    Raytrace,
}

impl StudyMode {
    /// All four, in the table's order.
    pub const ALL: [StudyMode; 4] = [
        StudyMode::RasterVertex,
        StudyMode::RasterPixel,
        StudyMode::Hybrid,
        StudyMode::Raytrace,
    ];

    /// The table's name for it.
    pub fn name(self) -> &'static str {
        match self {
            StudyMode::RasterVertex => "raster, vertex",
            StudyMode::RasterPixel => "raster, pixel",
            StudyMode::Hybrid => "hybrid",
            StudyMode::Raytrace => "raytrace",
        }
    }

    fn apply(self, scene: &mut Scene) {
        let (mode, shading) = match self {
            StudyMode::RasterVertex => (Mode::Raster, Shading::Vertex),
            StudyMode::RasterPixel => (Mode::Raster, Shading::Pixel),
            StudyMode::Hybrid => (Mode::Hybrid, Shading::Pixel),
            StudyMode::Raytrace => (Mode::Raytrace, Shading::Pixel),
        };
        scene.render.mode = mode;
        scene.render.shading = shading;
    }
}

/// The study's scene for `case` at `width` x `height`: the shared stage (tests/it/common/scenes.rs)
/// with 48-segment balls under the three lights, through the scene file parser (so the placements
/// are held to the same validation as a user's file).
pub fn scene(case: &Case, mode: StudyMode, width: u32, height: u32) -> Result<Scene, String> {
    let s = case.scale;
    let red = scenes::Ball::RED.segments(48);
    let stage = scenes::Stage {
        // The study's own eye (0.3 right of the stage's) and wall (its lower edge 0.05 off the
        // floor, where the stage's stands on it): the README's table was measured on this scene.
        eye: [0.3, 2.0, 5.0],
        wall_y: 1.55,
        balls: vec![scenes::Ball::GLASS.segments(48), red],
        scale: s,
        offset: case.offset,
        ..scenes::Stage::new(width, height)
    };
    let lights = format!(
        "{key}attenuation = [0.5, {k1:?}, {k2:?}]\n\
         [[light]]\ntype = \"spot\"\nposition = {spot}\naim_at = {red}\n\
         diffuse = [0.6, 0.6, 0.4]\ncutoff = 20\nexponent = 8\n{fill}",
        key = stage.key_light(Some(2.0)),
        k1 = 0.2 / s,
        k2 = 0.05 / (s * s),
        spot = stage.at([-2.0, 3.5, 2.0]),
        red = stage.at(red.center),
        fill = scenes::FILL_LIGHT,
    );
    let text = stage.toml(&lights);
    let path = std::path::Path::new("precision-study.toml");
    let mut scene = lampa::scene::parse_scene(&text, path, &lampa::scene::obj::load_with_options)
        .map_err(|e| e.to_string())?;
    mode.apply(&mut scene);
    Ok(scene)
}

/// The f64 reference image of `scene` in its own mode, linear radiance, row-major.
pub fn reference(scene: &Scene, mode: StudyMode) -> Vec<DVec3> {
    match mode {
        StudyMode::RasterVertex | StudyMode::RasterPixel => {
            let world = lampa::scene::tessellate::build_world(scene);
            let lights: Vec<_> = scene
                .lights
                .iter()
                .map(|l| lampa::scene::animation::pose(l, 0.0))
                .collect();
            lampa::reference::render(scene, &world, &lights, scene.render.shading).radiance
        }
        StudyMode::Hybrid => {
            RayTracer::new_hybrid(scene, 0.0)
                .image(&TraceOptions::default())
                .radiance
        }
        StudyMode::Raytrace => {
            RayTracer::new(scene, 0.0)
                .image(&TraceOptions::default())
                .radiance
        }
    }
}

/// The GPU's error against the reference over one image.
#[derive(Clone, Copy, Debug, Default)]
pub struct Errors {
    /// Root mean square over every channel of every pixel, linear radiance.
    pub rmse: f64,
    /// The 99th percentile of each pixel's largest channel difference.
    pub p99: f64,
    /// The largest channel difference in the image.
    pub max: f64,
    /// The fraction of pixels with a channel whose 8-bit encoded value (the scene's encoding)
    /// differs by more than one step: what a PNG shows, beyond lavapipe's own 1-LSB rounding.
    pub over_one_step: f64,
    /// Pixels the GPU gave as NaN or infinity (left out of the other figures).
    pub non_finite: usize,
}

/// The errors of `gpu` against `reference` (same size), `encoding` for the 8-bit comparison.
pub fn errors(gpu: &Frame, reference: &[DVec3], encoding: lampa::Encoding) -> Errors {
    assert_eq!(gpu.pixels.len(), reference.len(), "image sizes differ");
    let mut per_pixel = Vec::with_capacity(reference.len());
    let mut sum_sq = 0.0;
    let mut non_finite = 0;
    for (g, w) in gpu.pixels.iter().zip(reference) {
        if !g.is_finite() {
            non_finite += 1;
            continue;
        }
        let d = (g.as_dvec3() - *w).abs();
        sum_sq += d.length_squared();
        per_pixel.push(d.max_element());
    }
    per_pixel.sort_by(f64::total_cmp);
    let n = per_pixel.len().max(1);
    let p99 = per_pixel
        .get((per_pixel.len() * 99).div_ceil(100).saturating_sub(1))
        .copied()
        .unwrap_or(0.0);
    let reference_frame = Frame::from_pixels(
        gpu.width,
        gpu.height,
        reference.iter().map(|c| c.as_vec3()).collect(),
    );
    let a = capture::encode_rgb8(gpu, encoding);
    let b = capture::encode_rgb8(&reference_frame, encoding);
    let over = a
        .chunks_exact(3)
        .zip(b.chunks_exact(3))
        .filter(|(a, b)| a.iter().zip(*b).any(|(x, y)| x.abs_diff(*y) > 1))
        .count();
    Errors {
        rmse: (sum_sq / (3 * n) as f64).sqrt(),
        p99,
        max: per_pixel.last().copied().unwrap_or(0.0),
        over_one_step: over as f64 / reference.len().max(1) as f64,
        non_finite,
    }
}

/// Renders `case` in `mode` on `ctx` and by the reference, and measures the difference. A scene
/// the parser refuses is an `Err` with its message.
pub fn measure(
    ctx: &Arc<Context>,
    case: &Case,
    mode: StudyMode,
    width: u32,
    height: u32,
) -> Result<Errors, String> {
    let scene = scene(case, mode, width, height)?;
    let want = reference(&scene, mode);
    let encoding = scene.output.encoding;
    let frame = Renderer::new(ctx.clone(), scene)
        .and_then(|mut r| r.render(0.0))
        .map_err(|e| e.to_string())?;
    Ok(errors(&frame, &want, encoding))
}
