//! Timing a scene's frames: what `lampa bench` measures and prints (`--json` prints
//! [`BenchReport`] as it is), for programs of your own.
//!
//! ```no_run
//! # fn main() -> Result<(), lampa::Error> {
//! let ctx = std::sync::Arc::new(lampa::Context::new(&lampa::ContextOptions::from_env())?);
//! let report = lampa::bench::bench(&ctx, lampa::Scene::room()?, "room", &Default::default())?;
//! println!("median wall time per frame: {:.2} ms", report.wall_ms.median);
//! # Ok(()) }
//! ```

use std::sync::Arc;

use serde::Serialize;

use crate::gpu::Context;
use crate::renderer::FrameTiming;
use crate::{capture, Error, Renderer, Scene};

/// What [`bench()`] does.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Frames to time (at least 1), after the warm-up frames; times go round the scene's
    /// animation.
    pub frames: u32,
    /// Untimed frames first: lavapipe compiles shaders at the first draw, not at pipeline
    /// creation.
    pub warm_up: u32,
    /// Encode each frame to PNG in the scene's encoding, as `render` would (`--no-encode`: false,
    /// the render loop alone; `encode_ms` is then null).
    pub encode: bool,
    /// What the planner may leave out (`--no-plan` keeps everything). Its `count_rays` is not
    /// used: the timed frames never count their rays.
    pub plan: crate::plan::PlanOptions,
    /// Render the timed frames once more, counting their rays, where the scene is traced
    /// (`--no-rays`: false; `rays` and `rays_per_second` are then `None`).
    pub count_rays: bool,
}

impl Default for BenchOptions {
    /// 50 frames after 2 warm-up frames, encoded, rays counted: `lampa bench`'s defaults.
    fn default() -> Self {
        BenchOptions {
            frames: 50,
            warm_up: 2,
            encode: true,
            plan: crate::plan::PlanOptions::default(),
            count_rays: true,
        }
    }
}

/// The median and 90th percentile of a set of milliseconds (nearest rank; NaN when empty).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Stats {
    /// The middle value.
    pub median: f64,
    /// The value 90 % of the way up.
    pub p90: f64,
}

impl Stats {
    /// The statistics of the finite ones of `values`.
    pub fn of(values: &[f64]) -> Stats {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let pick = |q: f64| {
            if v.is_empty() {
                f64::NAN
            } else {
                v[((v.len() - 1) as f64 * q).round() as usize]
            }
        };
        Stats {
            median: pick(0.5),
            p90: pick(0.9),
        }
    }
}

/// One pass of the plan over the timed frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BenchPass {
    /// The pass's name in the plan.
    pub name: String,
    /// GPU milliseconds per frame (its jittered passes together).
    pub gpu_ms: Stats,
    /// Rays the pass traced per second of its GPU time; `None` for passes that trace none.
    pub rays_per_second: Option<f64>,
}

/// Rays per frame, by kind (SPEC section 5's `rays`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RayStats {
    /// Camera rays.
    pub primary: f64,
    /// Reflected and refracted rays.
    pub secondary: f64,
    /// Shadow rays.
    pub shadow: f64,
    /// Per depth of the ray tree from 0 (each count's median over the frames): closest-hit rays
    /// of that depth (primary at 0) and the shadow rays cast from their hits.
    pub levels: Vec<LevelStats>,
    /// The BVH tree walks' work per frame (each count's median over the frames): what limits a
    /// traced scene's rate on a SIMD device, node and primitive tests and the share of a
    /// subgroup's lanes that did them ([`crate::passes::trace::WalkWork`]).
    pub walk: WalkStats,
}

/// [`RayStats::walk`]: closest-hit queries' walks and shadow rays'.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct WalkStats {
    /// Walks of closest-hit queries (primary, reflected and refracted rays).
    pub closest: WalkWorkStats,
    /// Walks of shadow rays.
    pub shadow: WalkWorkStats,
}

/// One kind of query's walks, per frame: [`crate::passes::trace::WalkWork`]'s counts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct WalkWorkStats {
    /// Nodes tested.
    pub nodes: f64,
    /// Lane-turns of the node loop: nodes over node_slots is the share of the loop's lanes that
    /// tested a node.
    pub node_slots: f64,
    /// Primitives tested.
    pub primitives: f64,
    /// Lane-turns of the primitive loop.
    pub primitive_slots: f64,
}

/// One level of [`RayStats::levels`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LevelStats {
    /// Closest-hit rays of this depth.
    pub closest: f64,
    /// Shadow rays from their hits.
    pub shadow: f64,
}

/// One timed frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BenchFrame {
    /// The renderer's own timing of it (index, time, GPU and readback).
    #[serde(flatten)]
    pub timing: FrameTiming,
    /// Milliseconds to encode it as PNG; `None` without encoding.
    pub encode_ms: Option<f64>,
    /// Milliseconds since the frame before it was handed out (the first: since the timed
    /// sequence began, so it includes the pipeline filling up).
    pub wall_ms: f64,
}

/// What `lampa bench --json` prints (SPEC section 5's fields, and the frames themselves).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BenchReport {
    /// The device's name.
    pub device: String,
    /// The driver and its version (VK_KHR_driver_properties): lavapipe's name does not change
    /// between Mesa releases, and its speed does (the README's Benchmarks).
    pub driver: String,
    /// What was timed: the scene file, or a label.
    pub scene: String,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// Samples per pixel asked for.
    pub samples: u32,
    /// Frames timed.
    pub frames: u32,
    /// Triangles drawn per frame.
    pub triangles: u64,
    /// Milliseconds to create the renderer (plan, upload, pipelines).
    pub setup_ms: f64,
    /// Wall milliseconds per frame, steady state: gaps between finished frames.
    pub wall_ms: Stats,
    /// Per pass of the plan, in order.
    pub passes: Vec<BenchPass>,
    /// GPU milliseconds per frame, all passes.
    pub gpu_ms_per_frame: Stats,
    /// Host milliseconds per frame copying it out of the readback buffer.
    pub readback_ms: Stats,
    /// PNG encoding milliseconds per frame; `None` without encoding.
    pub encode_ms: Option<Stats>,
    /// Median wall time over median (GPU + encoding): 1 or less means frames overlap, with no
    /// per-frame setup cost.
    pub wall_over_gpu_plus_encode: f64,
    /// Rays per frame by kind (each kind's median over the frames); `None` for plans that
    /// trace nothing.
    pub rays: Option<RayStats>,
    /// Milliseconds to build the BVH; `None` for plans that trace nothing.
    pub bvh_build_ms: Option<f64>,
    /// The pixels each invocation of the trace kernel took in the timed frames: the plan's
    /// choice, or fewer where a frame ran past lavapipe's loop limit and was traced again
    /// ([`Error::LoopLimit`]); `None` for plans that trace nothing.
    pub trace_items_per_lane: Option<u32>,
    /// The dispatches the trace pass shared each timed frame's lights out among: 1, or more
    /// where a frame at one pixel per invocation still ran past lavapipe's loop limit
    /// ([`crate::plan::PlanOptions::light_groups`]); `None` for plans that trace nothing.
    pub trace_light_groups: Option<u32>,
    /// Whether the trace kernel's subgroups took their work from a counter in the timed frames
    /// ([`crate::plan::DeviceCaps::trace_shared_work`]) rather than each workgroup its own
    /// pixels; `None` for plans that trace nothing.
    pub trace_shared_work: Option<bool>,
    /// Every timed frame, in order.
    pub per_frame: Vec<BenchFrame>,
}

/// The median over the frames that counted their rays of one count of theirs.
fn kind_of(timings: &[FrameTiming], f: impl Fn(&crate::passes::trace::RayCounts) -> u64) -> f64 {
    let v: Vec<f64> = timings
        .iter()
        .filter_map(|t| t.rays.as_ref())
        .map(|r| f(r) as f64)
        .collect();
    Stats::of(&v).median
}

/// Renders `scene` for `options.frames` frames after a warm-up and reports their timings;
/// `label` names the scene in the report.
pub fn bench(
    ctx: &Arc<Context>,
    scene: Scene,
    label: &str,
    options: &BenchOptions,
) -> Result<BenchReport, Error> {
    bench_with(ctx, scene, label, options, || Ok(()))
}

/// The rays of each of the timed frames of `options`, rendered again by a renderer of `scene`
/// that counts them (its own pipelines; nothing of it is timed), calling `on_frame` after each.
fn count_rays(
    ctx: &Arc<Context>,
    scene: Scene,
    options: &BenchOptions,
    on_frame: &mut impl FnMut() -> Result<(), Error>,
) -> Result<Vec<Option<crate::passes::trace::RayCounts>>, Error> {
    let anim = scene.animation.clone();
    let count = anim.frame_count();
    let counting = crate::plan::PlanOptions {
        count_rays: true,
        ..options.plan
    };
    let mut renderer = Renderer::with_options(ctx.clone(), scene, counting)?;
    let mut rays = Vec::new();
    in_batches(0..options.frames, |batch| {
        let times: Vec<f64> = batch.map(|k| anim.frame_time(k % count)).collect();
        renderer.render_each(&times, |_, _| on_frame())?;
        rays.extend(renderer.take_timings().into_iter().map(|t| t.rays));
        Ok(())
    })?;
    Ok(rays)
}

/// Frames are rendered in batches of this many: the times of a long run are never listed at
/// once (`--frames 4294967295` would ask for 34 GB), at the cost of one frame's overlap per batch.
const BATCH: u32 = 256;

/// Calls `work` on consecutive batches of `range` (at most 256 frames each), stopping at its
/// first error: the frames of a range are never listed at once.
fn in_batches(
    range: std::ops::Range<u32>,
    mut work: impl FnMut(std::ops::Range<u32>) -> Result<(), Error>,
) -> Result<(), Error> {
    let mut start = range.start;
    while start < range.end {
        let end = start.saturating_add(BATCH).min(range.end);
        work(start..end)?;
        start = end;
    }
    Ok(())
}

/// [`bench()`], calling `on_frame` as each timed frame arrives (before it is encoded), and again as
/// each is rendered a second time to count its rays where the scene is traced: an error from it
/// (such as [`Error::Interrupted`]) stops the run and is returned.
///
/// The timed frames do not count their rays ([`crate::plan::PlanOptions::count_rays`]): the
/// counts cost the trace pass up to 8% on lavapipe, which the timings would otherwise carry. The
/// same frames rendered again with counting on give every frame's rays; the two plans trace the
/// same rays, as counting changes nothing that is traced (tests/it/raytrace.rs holds the images of
/// both to the same bytes).
pub fn bench_with(
    ctx: &Arc<Context>,
    scene: Scene,
    label: &str,
    options: &BenchOptions,
    mut on_frame: impl FnMut() -> Result<(), Error>,
) -> Result<BenchReport, Error> {
    if options.frames == 0 {
        return Err(Error::Usage("--frames must be at least 1".into()));
    }
    let anim = scene.animation.clone();
    let encoding = scene.output.encoding;
    let (width, height) = (scene.output.width, scene.output.height);
    // The rays are counted in a second run over the same frames (count_rays below).
    let counting_scene = scene.clone();
    let timed_plan = crate::plan::PlanOptions {
        count_rays: false,
        ..options.plan
    };
    let setup_start = std::time::Instant::now();
    let mut renderer = Renderer::with_options(ctx.clone(), scene, timed_plan)?;
    let setup_ms = setup_start.elapsed().as_secs_f64() * 1e3;
    let warm: Vec<f64> = (0..options.warm_up).map(|k| anim.frame_time(k)).collect();
    renderer.render_each(&warm, |_, _| Ok(()))?;
    renderer.take_timings();

    let count = anim.frame_count();
    // Grown as frames arrive, never sized up front.
    let mut arrivals = Vec::new();
    let mut encode_ms = Vec::new();
    // Kept across frames, as `lampa render` keeps them: no frame-sized allocation per frame.
    let mut png = capture::PngBuffers::default();
    let start = std::time::Instant::now();
    in_batches(0..options.frames, |batch| {
        let times: Vec<f64> = batch.map(|k| anim.frame_time(k % count)).collect();
        renderer.render_each(&times, |_, frame| {
            on_frame()?;
            if options.encode {
                let t = std::time::Instant::now();
                std::hint::black_box(png.encode(frame, encoding)?);
                encode_ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
            arrivals.push(start.elapsed().as_secs_f64() * 1e3);
            Ok(())
        })
    })?;
    let wall: Vec<f64> = std::iter::once(arrivals[0])
        .chain(arrivals.windows(2).map(|w| w[1] - w[0]))
        .collect();
    let mut timings = renderer.take_timings();
    let plan = renderer.plan().clone();
    let trace_items_per_lane = renderer.trace_items_per_lane();
    let trace_light_groups = renderer.trace_light_groups();
    let trace_shared_work = renderer.trace_shared_work();
    // One renderer's resources at a time.
    drop(renderer);
    if options.count_rays && plan.bvh.is_some() {
        let counted = count_rays(ctx, counting_scene, options, &mut on_frame)?;
        for (timing, rays) in timings.iter_mut().zip(counted) {
            timing.rays = rays;
        }
    }
    let gpu: Vec<f64> = timings.iter().map(|t| t.gpu_ms).collect();
    let readback: Vec<f64> = timings.iter().map(|t| t.readback_ms).collect();
    let passes = plan
        .passes
        .iter()
        .enumerate()
        .map(|(i, pass)| {
            let ms: Vec<f64> = timings
                .iter()
                .filter_map(|t| t.passes.get(i))
                .map(|p| p.gpu_ms)
                .collect();
            // Every ray a trace pass cast, per second of that pass's GPU time, frame by frame.
            let rays_per_second: Vec<f64> = timings
                .iter()
                .filter(|_| {
                    matches!(
                        pass.kind,
                        crate::plan::PassKind::Trace | crate::plan::PassKind::HybridTrace
                    )
                })
                .filter_map(|t| {
                    Some(t.rays.as_ref()?.total() as f64 / (t.passes.get(i)?.gpu_ms * 1e-3))
                })
                .collect();
            BenchPass {
                name: pass.name.clone(),
                gpu_ms: Stats::of(&ms),
                rays_per_second: (!rays_per_second.is_empty())
                    .then(|| Stats::of(&rays_per_second).median),
            }
        })
        .collect();
    let rays = timings.iter().any(|t| t.rays.is_some()).then(|| {
        let kind = |f: fn(&crate::passes::trace::RayCounts) -> u64| kind_of(&timings, f);
        let deepest = timings
            .iter()
            .filter_map(|t| Some(t.rays.as_ref()?.levels.len()))
            .max()
            .unwrap_or(0);
        let level = |d: usize, f: fn(&crate::passes::trace::LevelRays) -> u64| {
            let v: Vec<f64> = timings
                .iter()
                .filter_map(|t| t.rays.as_ref())
                .map(|r| r.levels.get(d).map_or(0, f) as f64)
                .collect();
            Stats::of(&v).median
        };
        let work = |f: fn(&crate::passes::trace::WalkCounts) -> crate::passes::trace::WalkWork| {
            WalkWorkStats {
                nodes: kind_of(&timings, |r| f(&r.walk).nodes),
                node_slots: kind_of(&timings, |r| f(&r.walk).node_slots),
                primitives: kind_of(&timings, |r| f(&r.walk).primitives),
                primitive_slots: kind_of(&timings, |r| f(&r.walk).primitive_slots),
            }
        };
        RayStats {
            walk: WalkStats {
                closest: work(|w| w.closest),
                shadow: work(|w| w.shadow),
            },
            primary: kind(|r| r.primary),
            secondary: kind(|r| r.secondary),
            shadow: kind(|r| r.shadow),
            levels: (0..deepest)
                .map(|d| LevelStats {
                    closest: level(d, |l| l.closest),
                    shadow: level(d, |l| l.shadow),
                })
                .collect(),
        }
    });
    let encode = options.encode.then(|| Stats::of(&encode_ms));
    let budget = Stats::of(&gpu).median + encode.map_or(0.0, |e| e.median);
    let per_frame = timings
        .into_iter()
        .enumerate()
        .map(|(k, timing)| BenchFrame {
            timing,
            encode_ms: encode_ms.get(k).copied(),
            wall_ms: wall.get(k).copied().unwrap_or(f64::NAN),
        })
        .collect();
    Ok(BenchReport {
        device: ctx.info().name.clone(),
        driver: format!("{} {}", ctx.info().driver, ctx.info().driver_info),
        scene: label.to_string(),
        width,
        height,
        samples: plan.sampling.requested,
        frames: options.frames,
        triangles: plan.triangles,
        setup_ms,
        wall_ms: Stats::of(&wall),
        passes,
        gpu_ms_per_frame: Stats::of(&gpu),
        readback_ms: Stats::of(&readback),
        encode_ms: encode,
        wall_over_gpu_plus_encode: Stats::of(&wall).median / budget,
        rays,
        bvh_build_ms: plan.bvh_build_ms,
        trace_items_per_lane,
        trace_light_groups,
        trace_shared_work,
        per_frame,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_cover_a_range_in_order() {
        let mut seen = Vec::new();
        in_batches(10..600, |b| {
            seen.push(b);
            Ok(())
        })
        .unwrap();
        assert_eq!(seen, [10..266, 266..522, 522..600]);
        let mut top = Vec::new();
        in_batches(u32::MAX - 3..u32::MAX, |b| {
            top.push(b);
            Ok(())
        })
        .unwrap();
        assert_eq!(top.len(), 1);
        assert_eq!(top[0], u32::MAX - 3..u32::MAX);
    }

    #[test]
    fn stats_take_the_nearest_rank_of_finite_values() {
        let s = Stats::of(&[5.0, 1.0, f64::NAN, 3.0, 2.0, 4.0]);
        assert_eq!((s.median, s.p90), (3.0, 5.0));
        assert!(Stats::of(&[]).median.is_nan());
    }
}
