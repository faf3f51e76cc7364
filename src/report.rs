//! `lampa report`: error against run time for a ladder of quality settings (SPEC section 5).
//!
//! Every setting on the ladder changes one knob of the scene, renders it on the GPU (median GPU
//! time of several frames, from timestamp queries) and measures its error against one truth: the
//! double-precision CPU reference with exact spheres, shaded per pixel, supersampled
//! ([`crate::reference::render_exact`]). Errors are the RMSE and the largest absolute error in
//! linear radiance, the PSNR of the encoded 8-bit image and the mean ꟻLIP of it.
//!
//! The knobs every scene has: `shading`, sphere `segments` and `samples`. A traced scene (a
//! material that reflects or refracts, `shadows`, or mode hybrid or raytrace) also has the traced
//! knobs: `max_depth` 0 to 8 and `fresnel` schlick or exact (both in the scene's traced mode, hybrid
//! where the file says raster or auto, since raster ignores them), and `mode` raster, hybrid and
//! raytrace. Its truth is then the f64 reference tracer at the highest quality of the ladder:
//! raytrace semantics over exact spheres, `max_depth` 8 (or the scene's, if deeper), exact Fresnel,
//! no weight cut-off, and the same k x k supersampling per pixel as the raster truth.

use crate::capture::{self, encode_rgb8};
use crate::compare;
use crate::frame::Frame;
use crate::gpu::Context;
use crate::reference::{self, trace, ExactOptions};
use crate::scene::{animation, Fresnel, Geometry, Mode, Scene, Shading};
use crate::{Error, Renderer};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

/// One rung of the ladder: the scene with one knob changed.
#[derive(Clone, Debug)]
pub struct Setting {
    /// The knob this rung changes (`shading`, `samples`, `max_depth`, `mode`, ...).
    pub knob: &'static str,
    /// Its value on this rung, as written in the report.
    pub value: String,
    /// The scene with that one knob set; everything else as the file has it.
    pub scene: Scene,
}

/// One measured setting.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    /// The knob of the rung measured.
    pub knob: String,
    /// Its value on that rung.
    pub value: String,
    /// Median GPU milliseconds per frame (all jittered passes of a frame together).
    pub gpu_ms: f64,
    /// In linear radiance, over every channel of every pixel.
    pub rmse: f64,
    /// The largest absolute error in linear radiance over every channel of every pixel.
    pub max_abs: f64,
    /// Of the 8-bit image as written (the scene's encoding); infinite for an exact match.
    pub psnr_db: f64,
    /// Mean ꟻLIP of the 8-bit image as written against the truth encoded the same way.
    pub flip_mean: f64,
    /// No other setting is both at least as fast and more accurate (by RMSE).
    pub pareto: bool,
}

/// How much work a report does: frames timed per rung, the time rendered, the truth's sampling.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// Frames timed per setting, after two warm-up frames.
    pub frames: u32,
    /// The animation time rendered.
    pub time: f64,
    /// The truth's rays per pixel along each axis.
    pub truth_samples_per_axis: u32,
}

impl Default for ReportOptions {
    fn default() -> Self {
        ReportOptions {
            frames: 10,
            time: 0.0,
            truth_samples_per_axis: 4,
        }
    }
}

/// A measured ladder: what `report.csv`, `report.md` and `report.png` are written from.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    /// The scene's path (or the built-in room's name).
    pub scene: String,
    /// The Vulkan device the rungs were timed on.
    pub device: String,
    /// The image size every rung and the truth were rendered at.
    pub width: u32,
    /// See `width`.
    pub height: u32,
    /// The animation time rendered, seconds.
    pub time: f64,
    /// How the truth was made (which reference, how many rays per pixel).
    pub truth: String,
    /// One row per rung, in ladder order.
    pub rows: Vec<Row>,
    /// Knobs of SPEC's ladder this report could not measure, and why.
    pub not_measured: Vec<(String, String)>,
}

/// The ladder for `scene`: its own settings, with one knob changed per rung.
pub fn ladder(scene: &Scene) -> Vec<Setting> {
    let rung = |knob: &'static str, value: String, change: &dyn Fn(&mut Scene)| {
        let mut s = scene.clone();
        change(&mut s);
        Setting {
            knob,
            value,
            scene: s,
        }
    };
    let mut rungs = Vec::new();
    for (value, shading) in [("vertex", Shading::Vertex), ("pixel", Shading::Pixel)] {
        rungs.push(rung("shading", value.into(), &|s| {
            s.render.shading = shading
        }));
    }
    let has_spheres = scene
        .objects
        .iter()
        .any(|o| matches!(o.geometry, Geometry::Sphere { .. }));
    if has_spheres {
        for n in [8u32, 16, 32, 64, 128, 256] {
            rungs.push(rung("sphere segments", n.to_string(), &|s| {
                for o in &mut s.objects {
                    if let Geometry::Sphere { segments, .. } = &mut o.geometry {
                        *segments = n;
                    }
                }
            }));
        }
    }
    for n in [1u32, 2, 4, 8] {
        rungs.push(rung("samples", n.to_string(), &|s| s.output.samples = n));
    }
    if traces(scene) {
        // Raster ignores depth and Fresnel: measure them where they act, in auto's traced mode.
        let traced_mode = match scene.render.mode {
            Mode::Raytrace => Mode::Raytrace,
            _ => Mode::Hybrid,
        };
        for d in 0..=MAX_DEPTH {
            rungs.push(rung("max_depth", d.to_string(), &|s| {
                s.render.mode = traced_mode;
                s.render.max_depth = d;
            }));
        }
        for (value, fresnel) in [("schlick", Fresnel::Schlick), ("exact", Fresnel::Exact)] {
            rungs.push(rung("fresnel", value.into(), &|s| {
                s.render.mode = traced_mode;
                for m in &mut s.materials {
                    m.fresnel = fresnel;
                }
            }));
        }
        for (value, mode) in [
            ("raster", Mode::Raster),
            ("hybrid", Mode::Hybrid),
            ("raytrace", Mode::Raytrace),
        ] {
            rungs.push(rung("mode", value.into(), &|s| s.render.mode = mode));
        }
    }
    rungs
}

/// The deepest `max_depth` rung, and the least depth of a traced truth.
const MAX_DEPTH: u32 = 8;

/// Whether the scene has traced knobs: what the plan traces for (a reflecting or refracting
/// material, shadow rays), or a traced mode asked for outright.
pub fn traces(scene: &Scene) -> bool {
    scene.materials.iter().any(|m| m.is_traced())
        || scene.render.shadows
        || matches!(scene.render.mode, Mode::Hybrid | Mode::Raytrace)
}

/// The truth every setting is measured against: for a traced scene [`traced_truth`], else the
/// rasteriser's semantics with exact spheres, per pixel, supersampled.
pub fn truth(scene: &Scene, options: &ReportOptions) -> Result<Frame, Error> {
    if traces(scene) {
        return traced_truth(scene, options);
    }
    let lights: Vec<_> = scene
        .lights
        .iter()
        .map(|l| animation::pose(l, options.time))
        .collect();
    Ok(reference::render_exact(
        scene,
        &lights,
        &ExactOptions {
            samples_per_axis: options.truth_samples_per_axis,
        },
    )
    .to_frame())
}

/// The reference tracer at the ladder's highest quality (see the module notes). The tracer's
/// sample table stops at Vulkan's 8 standard positions, so the k x k grid comes from tracing a k
/// times larger image, one ray per pixel centre, and averaging each k x k block: a block's
/// centres are exactly the stratified grid of the small pixel (the projection depends only on the
/// aspect ratio, which is kept).
///
/// Without pruning, a ray tree through transparent materials doubles with each level, so past a
/// depth of about 19 it would not finish: where a pixel's tree passes
/// [`trace::RAYS_PER_PIXEL_BUDGET`] rays the truth is refused, an [`Error::Usage`] (exit status
/// 2) that asks for a smaller `max_depth`.
pub fn traced_truth(scene: &Scene, options: &ReportOptions) -> Result<Frame, Error> {
    let k = options.truth_samples_per_axis.max(1);
    let mut best = scene.clone();
    best.render.mode = Mode::Raytrace;
    best.render.shading = Shading::Pixel;
    best.render.max_depth = scene.render.max_depth.max(MAX_DEPTH);
    best.render.min_weight = 0.0;
    for m in &mut best.materials {
        m.fresnel = Fresnel::Exact;
    }
    let (w, h) = (scene.output.width, scene.output.height);
    best.output.width = w * k;
    best.output.height = h * k;
    best.output.samples = 1;
    let big = trace::RayTracer::new(&best, options.time)
        .image_within_budget(&trace::TraceOptions { samples: Some(1) })
        .ok_or_else(|| {
            let file = scene.source.as_deref().unwrap_or("scene".as_ref());
            Error::Usage(format!(
                "{}: the report's truth traces every reflected and refracted ray to max_depth \
                 {} without min_weight's pruning, and one pixel's ray tree passes {} rays; lower \
                 render.max_depth (--max-depth) for the report",
                file.display(),
                best.render.max_depth,
                trace::RAYS_PER_PIXEL_BUDGET
            ))
        })?
        .to_frame();
    let mut pixels = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let mut sum = glam::DVec3::ZERO;
            for j in 0..k {
                for i in 0..k {
                    let p = big.pixels[((y * k + j) * w * k + x * k + i) as usize];
                    sum += p.as_dvec3();
                }
            }
            pixels.push((sum / f64::from(k * k)).as_vec3());
        }
    }
    Ok(Frame::from_pixels(w, h, pixels))
}

/// Errors of `frame` against `truth`, both linear radiance of the same size.
pub fn errors(frame: &Frame, truth: &Frame, scene: &Scene) -> (f64, f64, f64, f64) {
    let mut sum_sq = 0.0f64;
    let mut max_abs = 0.0f64;
    for (a, b) in frame.pixels.iter().zip(&truth.pixels) {
        let d = (a.as_dvec3() - b.as_dvec3()).abs();
        sum_sq += d.length_squared();
        max_abs = max_abs.max(d.max_element());
    }
    let channels = (3 * frame.pixels.len()).max(1) as f64;
    let rmse = (sum_sq / channels).sqrt();
    let encoding = scene.output.encoding;
    let (a8, b8) = (encode_rgb8(frame, encoding), encode_rgb8(truth, encoding));
    let mse8 = a8
        .iter()
        .zip(&b8)
        .map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2))
        .sum::<f64>()
        / a8.len().max(1) as f64;
    let psnr = if mse8 == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0f64 * 255.0 / mse8).log10()
    };
    // ꟻLIP wants the image a viewer sees: the bytes as written, taken as sRGB.
    let flip = f64::from(compare::flip_mean(&a8, &b8, frame.width, frame.height));
    (rmse, max_abs, psnr, flip)
}

/// Runs the ladder. `progress` is told (done, total) once the truth is computed and after each
/// setting; an error it returns (such as [`Error::Interrupted`]) stops the ladder there.
pub fn run(
    ctx: &Arc<Context>,
    scene: &Scene,
    options: &ReportOptions,
    mut progress: impl FnMut(usize, usize) -> Result<(), Error>,
) -> Result<Report, Error> {
    let truth_frame = truth(scene, options)?;
    let rungs = ladder(scene);
    let mut rows = Vec::with_capacity(rungs.len());
    progress(0, rungs.len())?;
    for (i, rung) in rungs.iter().enumerate() {
        let mut renderer = Renderer::new(ctx.clone(), rung.scene.clone())?;
        // Lavapipe compiles shaders at the first draw: two untimed frames first.
        renderer.render_sequence(&[options.time; 2], |_, _| Ok(()))?;
        renderer.take_timings();
        let times = vec![options.time; options.frames.max(1) as usize];
        let mut last = None;
        renderer.render_sequence(&times, |_, f| {
            last = Some(f);
            Ok(())
        })?;
        let mut gpu: Vec<f64> = renderer.take_timings().iter().map(|t| t.gpu_ms).collect();
        gpu.sort_by(f64::total_cmp);
        let frame = last.expect("at least one frame");
        let (rmse, max_abs, psnr_db, flip_mean) = errors(&frame, &truth_frame, &rung.scene);
        rows.push(Row {
            knob: rung.knob.to_string(),
            value: rung.value.clone(),
            gpu_ms: gpu.get(gpu.len() / 2).copied().unwrap_or(f64::NAN),
            rmse,
            max_abs,
            psnr_db,
            flip_mean,
            pareto: false,
        });
        progress(i + 1, rungs.len())?;
    }
    mark_pareto(&mut rows);
    Ok(Report {
        scene: scene
            .source
            .as_ref()
            .map_or_else(|| "(built-in room)".into(), |p| p.display().to_string()),
        device: ctx.info().name.clone(),
        width: scene.output.width,
        height: scene.output.height,
        time: options.time,
        truth: if traces(scene) {
            format!(
                "CPU reference tracer in f64: raytrace mode, exact spheres, max_depth {}, exact \
                 Fresnel, no weight cut-off, {1}x{1} rays per pixel",
                scene.render.max_depth.max(MAX_DEPTH),
                options.truth_samples_per_axis
            )
        } else {
            format!(
                "CPU reference in f64: exact spheres, pixel shading, {0}x{0} rays per pixel",
                options.truth_samples_per_axis
            )
        },
        rows,
        not_measured: if traces(scene) {
            Vec::new()
        } else {
            ["max_depth", "fresnel", "mode"]
                .iter()
                .map(|k| {
                    (
                        k.to_string(),
                        "the scene traces nothing (no mirror, refractor or shadows, raster or \
                         auto mode); `--mode hybrid` or `raytrace` adds the traced knobs"
                            .to_string(),
                    )
                })
                .collect()
        },
    })
}

/// A row is on the Pareto front when no other row is at least as fast and strictly more accurate,
/// or as accurate and strictly faster.
fn mark_pareto(rows: &mut [Row]) {
    let snapshot: Vec<(f64, f64)> = rows.iter().map(|r| (r.gpu_ms, r.rmse)).collect();
    for (i, row) in rows.iter_mut().enumerate() {
        let (t, e) = snapshot[i];
        row.pareto = !snapshot
            .iter()
            .enumerate()
            .any(|(j, &(tj, ej))| j != i && tj <= t && ej <= e && (tj < t || ej < e));
    }
}

impl Report {
    /// The rows as CSV (`report.csv`): one line per rung, full precision.
    pub fn csv(&self) -> String {
        let mut s = String::from("knob,value,gpu_ms,rmse,max_abs,psnr_db,flip_mean,pareto\n");
        for r in &self.rows {
            let _ = writeln!(
                s,
                "{},{},{:.4},{:.6e},{:.6e},{:.3},{:.6},{}",
                r.knob, r.value, r.gpu_ms, r.rmse, r.max_abs, r.psnr_db, r.flip_mean, r.pareto
            );
        }
        s
    }

    /// The report as Markdown (`report.md`): the table, the Pareto front and what was not measured.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# Error against run time: {}\n", self.scene);
        let _ = writeln!(
            s,
            "{}x{} at t = {} s on {}. Truth: {}. GPU time: median of timed frames \
             (timestamp queries). Errors: RMSE and max |error| in linear radiance, PSNR of the \
             encoded 8-bit image, mean ꟻLIP. **Bold**: on the Pareto front (nothing else is both \
             faster and more accurate).\n",
            self.width, self.height, self.time, self.device, self.truth
        );
        s.push_str("| knob | value | GPU ms | RMSE | max abs | PSNR dB | mean ꟻLIP |\n");
        s.push_str("|---|---|---:|---:|---:|---:|---:|\n");
        for r in &self.rows {
            let b = if r.pareto { "**" } else { "" };
            let _ = writeln!(
                s,
                "| {} | {b}{}{b} | {:.3} | {:.3e} | {:.3e} | {:.2} | {:.4} |",
                r.knob, r.value, r.gpu_ms, r.rmse, r.max_abs, r.psnr_db, r.flip_mean
            );
        }
        if !self.not_measured.is_empty() {
            s.push_str("\nNot measured:\n\n");
            for (k, why) in &self.not_measured {
                let _ = writeln!(s, "- `{k}`: {why}");
            }
        }
        s
    }

    /// The error (RMSE) against GPU time, log-log, one colour per knob, the Pareto front joined.
    pub fn plot_png(&self) -> Result<Vec<u8>, String> {
        use plotters::prelude::*;
        static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
        static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        if !*REGISTERED.get_or_init(|| {
            plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
        }) {
            return Err("the embedded font did not load".into());
        }
        let (w, h) = (960u32, 640u32);
        let mut rgb = vec![255u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
            let e = |e: DrawingAreaErrorKind<_>| e.to_string();
            root.fill(&WHITE).map_err(e)?;
            let finite: Vec<&Row> = self
                .rows
                .iter()
                .filter(|r| r.gpu_ms.is_finite() && r.gpu_ms > 0.0)
                .collect();
            let floor = 1e-9;
            let (mut t0, mut t1) = (f64::MAX, f64::MIN);
            let (mut e0, mut e1) = (f64::MAX, f64::MIN);
            for r in &finite {
                t0 = t0.min(r.gpu_ms);
                t1 = t1.max(r.gpu_ms);
                e0 = e0.min(r.rmse.max(floor));
                e1 = e1.max(r.rmse.max(floor));
            }
            if finite.is_empty() {
                (t0, t1, e0, e1) = (0.1, 10.0, 1e-4, 1e-1);
            }
            let x = (t0 / 1.5)..(t1 * 1.5);
            let y = (e0 / 2.0)..(e1 * 2.0);
            let (x_ticks, y_ticks) = (log_ticks(&x), log_ticks(&y));
            let mut chart = ChartBuilder::on(&root)
                .caption(
                    format!("error against GPU time: {}", self.scene),
                    ("sans-serif", 22),
                )
                .margin(16)
                .x_label_area_size(48)
                .y_label_area_size(80)
                .build_cartesian_2d(
                    x.log_scale().with_key_points(x_ticks),
                    y.log_scale().with_key_points(y_ticks),
                )
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("GPU ms per frame (median)")
                .y_desc("RMSE against the f64 reference (linear)")
                .label_style(("sans-serif", 14))
                // A log axis otherwise labels every 1..9 x 10^k step and the labels run into
                // each other: ticks at 1, 2, 5 x 10^k only (see `log_ticks`), short labels.
                .x_label_formatter(&|v| tick_label(*v))
                .y_label_formatter(&|v| tick_label(*v))
                .draw()
                .map_err(e)?;
            let mut front: Vec<(f64, f64)> = finite
                .iter()
                .filter(|r| r.pareto)
                .map(|r| (r.gpu_ms, r.rmse.max(floor)))
                .collect();
            front.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(front, BLACK.stroke_width(2)))
                .map_err(e)?
                .label("Pareto front")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
            let knobs: Vec<&str> = {
                let mut k: Vec<&str> = finite.iter().map(|r| r.knob.as_str()).collect();
                k.dedup();
                k
            };
            for (i, knob) in knobs.iter().enumerate() {
                let colour = Palette99::pick(i).to_rgba();
                let points: Vec<&&Row> = finite.iter().filter(|r| r.knob == *knob).collect();
                chart
                    .draw_series(
                        points.iter().map(|r| {
                            Circle::new((r.gpu_ms, r.rmse.max(floor)), 5, colour.filled())
                        }),
                    )
                    .map_err(e)?
                    .label(*knob)
                    .legend(move |(x, y)| Circle::new((x + 10, y), 5, colour.filled()));
                chart
                    .draw_series(points.iter().map(|r| {
                        Text::new(
                            r.value.clone(),
                            (r.gpu_ms, r.rmse.max(floor)),
                            ("sans-serif", 13),
                        )
                    }))
                    .map_err(e)?;
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()
                .map_err(e)?;
            root.present().map_err(e)?;
        }
        let mut png = Vec::new();
        image::codecs::png::PngEncoder::new(&mut png)
            .write_image(&rgb, w, h, image::ExtendedColorType::Rgb8)
            .map_err(|e| e.to_string())?;
        Ok(png)
    }

    /// Writes `report.csv`, `report.md` and `report.png` into `dir`, each whole or not at all.
    pub fn write(&self, dir: &Path) -> Result<(), Error> {
        let png = self.plot_png().map_err(|reason| {
            Error::Capture(capture::CaptureError::Encode {
                path: dir.join("report.png"),
                format: "PNG",
                reason,
            })
        })?;
        capture::write_bytes(&dir.join("report.csv"), self.csv().as_bytes())?;
        capture::write_bytes(&dir.join("report.md"), self.markdown().as_bytes())?;
        capture::write_bytes(&dir.join("report.png"), &png)?;
        Ok(())
    }
}

use image::ImageEncoder as _;

/// Ticks for a log axis over `range`: 1, 2 and 5 x 10^k inside it, or the decades alone where
/// those would be more than 8.
fn log_ticks(range: &std::ops::Range<f64>) -> Vec<f64> {
    let (lo, hi) = (
        range.start.max(f64::MIN_POSITIVE),
        range.end.max(f64::MIN_POSITIVE),
    );
    let (k0, k1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let pick = |steps: &[f64]| -> Vec<f64> {
        (k0..=k1)
            .flat_map(|k| steps.iter().map(move |m| m * 10f64.powi(k)))
            .filter(|v| (lo..=hi).contains(v))
            .collect()
    };
    let fine = pick(&[1.0, 2.0, 5.0]);
    if fine.len() > 8 {
        pick(&[1.0])
    } else {
        fine
    }
}

/// A short label for a log-axis tick: two significant digits, no trailing zeros.
fn tick_label(v: f64) -> String {
    if !v.is_finite() || v <= 0.0 {
        return format!("{v}");
    }
    let digits = (1 - v.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(knob: &str, t: f64, e: f64) -> Row {
        Row {
            knob: knob.into(),
            value: format!("{t}"),
            gpu_ms: t,
            rmse: e,
            max_abs: e,
            psnr_db: 40.0,
            flip_mean: 0.01,
            pareto: false,
        }
    }

    #[test]
    fn the_pareto_front_keeps_only_undominated_settings() {
        let mut rows = vec![
            row("a", 1.0, 0.1),
            row("a", 2.0, 0.05),
            row("b", 2.5, 0.2), // slower and worse than the second: dominated
            row("b", 4.0, 0.01),
            row("c", 1.0, 0.1), // a tie with the first: neither dominates
        ];
        mark_pareto(&mut rows);
        let front: Vec<bool> = rows.iter().map(|r| r.pareto).collect();
        assert_eq!(front, vec![true, true, false, true, true]);
    }

    /// A diffuse sphere off the axis, lit from the side, in front of a mirror wall that fills the
    /// view (on the axis the sphere itself would hide its reflection from the camera).
    fn mirror_scene() -> Scene {
        use crate::scene::{fixtures, Light, Material, Object};
        let mut s = fixtures::scene(
            24,
            16,
            vec![fixtures::lambert(0.8), Material::mirror("mirror", [0.9; 3])],
        );
        s.objects = vec![
            Object::sphere([1.0, 0.0, 0.0], 0.6).with_material(0),
            Object::plane([0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [20.0, 20.0]).with_material(1),
        ];
        s.lights = vec![Light::point([3.0, 1.0, 1.0])];
        s
    }

    #[test]
    fn a_traced_scene_has_the_traced_rungs_and_a_raster_scene_none() {
        let traced = mirror_scene();
        let rungs = ladder(&traced);
        let values = |knob: &str| -> Vec<String> {
            rungs
                .iter()
                .filter(|r| r.knob == knob)
                .map(|r| r.value.clone())
                .collect()
        };
        let depths: Vec<String> = (0..=8).map(|d: u32| d.to_string()).collect();
        assert_eq!(values("max_depth"), depths);
        assert_eq!(values("fresnel"), ["schlick", "exact"]);
        assert_eq!(values("mode"), ["raster", "hybrid", "raytrace"]);
        // The file is in raster mode, which ignores depth: the depth rungs trace (hybrid).
        for r in rungs.iter().filter(|r| r.knob == "max_depth") {
            assert_eq!(r.scene.render.mode, Mode::Hybrid);
            assert_eq!(r.scene.render.max_depth.to_string(), r.value);
        }

        let mut raster = mirror_scene();
        raster.materials[1] = crate::scene::Material::diffuse("grey", [0.5; 3]);
        assert!(!traces(&raster));
        let rungs = ladder(&raster);
        assert!(!rungs.is_empty());
        assert!(rungs
            .iter()
            .all(|r| !matches!(r.knob, "max_depth" | "fresnel" | "mode")));
    }

    /// Glass between two facing mirrors to max_depth 64: unpruned, each pixel's tree would be
    /// 2^65 rays. The truth is refused at once (it had run until killed), naming the file and
    /// the key; at max_depth 8 the same scene's truth is traced.
    #[test]
    fn a_truth_whose_ray_trees_would_never_end_is_refused_not_traced() {
        let text = "[output]\nwidth = 8\nheight = 8\n[camera]\neye = [0, 0, 0.9]\n\
                    target = [0, 0, -1]\nfov_y = 20\n[render]\nmode = \"raytrace\"\n\
                    max_depth = 64\n[[light]]\ntype = \"point\"\nposition = [0, 0.5, 0]\n\
                    [[material]]\nname = \"mirror\"\nreflectance = [1, 1, 1]\n\
                    [[material]]\nname = \"glass\"\nior = 1.5\ntransparent = true\n\
                    [[object]]\nplane = { center = [0, 0, -1], normal = [0, 0, 1], size = [8, 8] }\n\
                    material = \"mirror\"\n\
                    [[object]]\nplane = { center = [0, 0, 1], normal = [0, 0, -1], size = [8, 8] }\n\
                    material = \"mirror\"\n\
                    [[object]]\nplane = { center = [0, 0, 0], normal = [0, 0, 1], size = [8, 8] }\n\
                    material = \"glass\"\n";
        let mut scene = Scene::from_toml_str(text).unwrap();
        scene.source = Some("deep.toml".into());
        let options = ReportOptions {
            truth_samples_per_axis: 1,
            ..ReportOptions::default()
        };
        let started = std::time::Instant::now();
        let err = truth(&scene, &options).unwrap_err();
        assert_eq!(err.exit_code(), 2);
        let text = err.to_string();
        assert!(
            text.starts_with("deep.toml: ") && text.contains("render.max_depth"),
            "{text}"
        );
        // One pixel's budget, then nothing more: seconds, not forever.
        assert!(started.elapsed().as_secs() < 60, "{:?}", started.elapsed());
        scene.render.max_depth = 8;
        let frame = truth(&scene, &options).unwrap();
        assert!(frame.pixels.iter().all(|p| p.is_finite()));
    }

    #[test]
    fn a_deep_rung_is_closer_to_the_traced_truth_than_depth_zero_on_a_mirror() {
        // In raytrace mode the rung differs from the truth only by depth, Fresnel and sampling;
        // hybrid adds its raster viewer's highlights (SPEC 4), which would drown the depth term.
        let mut scene = mirror_scene();
        scene.render.mode = Mode::Raytrace;
        let options = ReportOptions {
            truth_samples_per_axis: 2,
            ..ReportOptions::default()
        };
        let truth_frame = truth(&scene, &options).unwrap();
        let rungs = ladder(&scene);
        let rmse_at = |depth: &str| {
            let rung = rungs
                .iter()
                .find(|r| r.knob == "max_depth" && r.value == depth)
                .unwrap();
            // The rung's own reference image; the GPU is held to it by the trace-pass tests.
            assert_eq!(rung.scene.render.mode, Mode::Raytrace);
            let frame = trace::trace_image(&rung.scene, 0.0, &trace::TraceOptions::default());
            let (rmse, max_abs, psnr, flip) = errors(&frame, &truth_frame, &rung.scene);
            assert!(rmse.is_finite() && max_abs.is_finite() && flip.is_finite());
            assert!(!psnr.is_nan());
            rmse
        };
        let (shallow, deep) = (rmse_at("0"), rmse_at("8"));
        // What stays at depth 8 is the one ray per pixel against the truth's 2 x 2, the same at
        // both depths; the reflections depth 0 leaves out are a quarter of the error here (0.017
        // against 0.0126): 10% is a margin well clear of that and of any rounding.
        assert!(
            deep < shallow * 0.9,
            "depth 8: RMSE {deep}, depth 0: {shallow}"
        );
    }

    #[test]
    fn log_ticks_are_short() {
        assert_eq!(tick_label(0.5), "0.5");
        assert_eq!(tick_label(20.0), "20");
        assert_eq!(tick_label(200.0), "200");
        assert_eq!(tick_label(1.26), "1.3");
        assert_eq!(tick_label(0.031), "0.031");
        assert_eq!(log_ticks(&(3.0..60.0)), [5.0, 10.0, 20.0, 50.0]);
        assert_eq!(log_ticks(&(0.5..2000.0)), [1.0, 10.0, 100.0, 1000.0]);
    }

    #[test]
    fn the_report_files_have_a_row_per_setting() {
        let mut rows = vec![row("shading", 1.0, 0.1), row("samples", 3.0, 0.02)];
        mark_pareto(&mut rows);
        let report = Report {
            scene: "test".into(),
            device: "none".into(),
            width: 10,
            height: 10,
            time: 0.0,
            truth: "t".into(),
            rows,
            not_measured: vec![("mode".into(), "no tracer".into())],
        };
        assert_eq!(report.csv().lines().count(), 3);
        assert!(report.markdown().contains("| samples | **3** |"));
        assert!(report.markdown().contains("`mode`"));
        let png = report.plot_png().unwrap();
        let decoded = image::load_from_memory(&png).unwrap();
        assert_eq!((decoded.width(), decoded.height()), (960, 640));
    }
}
