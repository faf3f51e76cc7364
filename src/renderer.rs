//! The renderer: uploads a planned scene once, then renders frames at any time `t`, writing only
//! the light buffer per frame. Frames are pipelined over two slots, so the readback and encoding
//! of frame k overlap the rendering of frame k + 1.

use crate::frame::Frame;
use crate::gpu::commands::Commands;
use crate::gpu::timing::Timestamps;
use crate::gpu::types::{
    GpuFrame, GpuLight, GpuMaterial, GpuTraceCamera, GpuVertex, LIGHT_DIRECTIONAL, LIGHT_POINT,
    LIGHT_SPOT,
};
use crate::gpu::{readback, upload, Buffer, Context, GpuError, Image};
use crate::passes::{self, access, FrameInput, Pass, Resources, Tracker};
use crate::plan::{self, DeviceCaps, Draw, Memory, PassPlan, Plan, ResourceId};
use crate::reference::light::cos_cutoff;
use crate::scene::tessellate::{build_world, WorldMesh};
use crate::scene::{animation, camera, Light, LightKind, Material, PosedLight, Scene};
use crate::Error;
use ash::vk;
use glam::{DVec3, Vec4};
use gpu_allocator::MemoryLocation;
use std::sync::Arc;

/// The device capabilities the planner needs, read off an open context.
pub fn device_caps(ctx: &Context) -> DeviceCaps {
    let info = ctx.info();
    DeviceCaps {
        name: info.name.clone(),
        max_image_dimension: info.max_image_dimension_2d,
        sample_counts: info.max_color_samples.clone(),
        max_storage_buffer_range: u64::from(info.max_storage_buffer_range),
        max_uniform_buffer_range: u64::from(ctx.limits().max_uniform_buffer_range),
        device_memory_bytes: info.device_local_memory_bytes,
        max_allocation_bytes: info.max_allocation_bytes,
        trace_shared_work: shares_dispatches_out_up_front(info)
            && info.loop_limiter() == Some(false)
            && info.full_subgroups
            && (1..=64).contains(&info.max_subgroup_size),
        trace_stores_after_loop: info.loop_limiter() != Some(false),
    }
}

/// Whether the device's driver shares a dispatch's workgroups out among CPU threads before any
/// of them runs: lavapipe's (llvmpipe's `lp_cs_tpool.c` gives each thread one run of a
/// dispatch's workgroups, the same share however long each takes). GPUs hand workgroups to
/// their cores as cores free up; other CPU drivers lampa has not measured.
fn shares_dispatches_out_up_front(info: &crate::gpu::DeviceInfo) -> bool {
    info.kind == "CPU" && info.driver.contains("llvmpipe")
}

/// Sub-pixel offsets of the jittered passes: the standard Vulkan sample positions for `passes`
/// samples, relative to the pixel centre, shrunk to the cell of one MSAA sample so the passes
/// interleave with the hardware pattern.
pub(crate) fn jitter_offsets(passes: u32, msaa: u32) -> Vec<(f64, f64)> {
    // One table of the standard positions, shared with the reference tracer's primary rays.
    let cell = 1.0 / f64::from(msaa).sqrt();
    crate::reference::sample_offsets(passes)
        .into_iter()
        .map(|(x, y)| (x * cell, y * cell))
        .collect()
}

/// What the GPU spent on one pass of one frame, from its timestamp pairs.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PassTiming {
    /// The pass's name in the plan (`raster`, `readback`, ...).
    pub name: String,
    /// GPU milliseconds, summed over the frame's jittered passes.
    pub gpu_ms: f64,
}

/// What one frame cost: one entry per frame rendered, however many jittered passes it took.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct FrameTiming {
    /// The frame's index among all frames this renderer has rendered, from 0.
    pub frame: u64,
    /// The scene time it was rendered at, in seconds.
    pub time: f64,
    /// How many times the plan's passes ran for it (jittered anti-aliasing runs them several
    /// times and averages).
    pub jitter_passes: u32,
    /// GPU milliseconds over all of the frame's passes and jittered passes.
    pub gpu_ms: f64,
    /// Host milliseconds spent copying the frame out of the mapped readback buffer (after its
    /// fence), all jittered passes together.
    pub readback_ms: f64,
    /// Per pass of the plan, in order.
    pub passes: Vec<PassTiming>,
    /// The rays the frame's trace pass cast; `None` without one, or where the plan does not
    /// count them ([`plan::PlanOptions::count_rays`]).
    pub rays: Option<passes::trace::RayCounts>,
}

/// What a window records after a frame's passes, in the same submission: the copy of the
/// finished image into its swapchain image, and the semaphores that order it with acquire and
/// present. The image stays the renderer's; the window only reads it.
pub trait Present {
    /// Records the copy out of `source`, the frame's finished single-sample image (the one the
    /// readback pass copies), which is in `TRANSFER_SRC_OPTIMAL` after a `COPY`-stage read.
    /// The recording must leave `source` as it found it.
    fn record(&mut self, rec: &mut crate::gpu::Recording, source: &Image);
    /// Semaphores the submission waits on before it runs.
    fn waits(&self) -> Vec<vk::SemaphoreSubmitInfo<'static>>;
    /// Semaphores the submission signals when it is done.
    fn signals(&self) -> Vec<vk::SemaphoreSubmitInfo<'static>>;
}

/// Field order is drop order: the command buffers (whose drop waits for the GPU) go first, then
/// the passes (pipelines and descriptor sets), then the resources they point at.
pub struct Renderer {
    commands: Commands,
    passes: Vec<Box<dyn Pass>>,
    timestamps: Timestamps,
    resources: Resources,
    tracker: Tracker,
    ctx: Arc<Context>,
    scene: Scene,
    plan: Plan,
    /// What the plan was made with, for a re-plan.
    options: plan::PlanOptions,
    /// The raster pass's draws, one per material (baked into its recording).
    draws: Vec<Draw>,
    /// What the last construction or re-plan kept, built and spent.
    build: BuildReport,
    /// Per frame slot, the job (frame and jittered pass) in flight in it, if any.
    pending: Vec<Option<usize>>,
    /// Per frame slot, the time of the frame last submitted into it.
    slot_times: Vec<f64>,
    jitter: Vec<(f64, f64)>,
    /// One entry per frame rendered, in order.
    timings: Vec<FrameTiming>,
    /// The frame being rendered's timing, summed over its jittered passes so far.
    partial: Option<FrameTiming>,
    frames_done: u64,
    /// Lights the caller posed for the frames being rendered, instead of the scene's motion.
    posed: Option<Vec<PosedLight>>,
    /// The frame [`Renderer::render_each`] lends out and the jittered pass it averages in,
    /// allocated at the first frame and kept for every later one.
    frames: Option<(Frame, Frame)>,
    /// Per frame slot, the time of the streamed frame ([`Renderer::submit_frame`]) in flight in
    /// it, if any.
    streamed: Vec<Option<f64>>,
    /// The slot the next streamed frame goes into.
    stream_next: usize,
    /// The slot whose readback buffer holds the newest streamed frame, once it is collected
    /// and until the slot is submitted again.
    latest: Option<usize>,
}

impl Renderer {
    /// Plans `scene` for the device and uploads everything a frame needs. Nothing else is created
    /// later: frames write only the light buffer.
    ///
    /// The scene is first held to the scene file's rules ([`Scene::validate`]): a bad value built
    /// in code is an [`Error::Scene`], exit status 2.
    pub fn new(ctx: Arc<Context>, scene: Scene) -> Result<Renderer, Error> {
        Renderer::with_options(ctx, scene, plan::PlanOptions::default())
    }

    /// [`Renderer::new`] with the planner's options: what it may leave out (`--no-plan`), and
    /// what consumes the frames ([`plan::FrameOutput`]), which decides the colour target. The
    /// default keeps float frames; `FrameOutput::Png` or `Gif` lets a raster plan that averages
    /// nothing on the host render into an 8-bit target and hand over 8-bit frames
    /// ([`Frame::rgb8`]), which every encoder of [`crate::capture`] takes as they are.
    ///
    /// ```no_run
    /// # fn main() -> Result<(), lampa::Error> {
    /// let ctx = std::sync::Arc::new(lampa::Context::new(&lampa::ContextOptions::from_env())?);
    /// let options = lampa::plan::PlanOptions {
    ///     output: lampa::plan::FrameOutput::Png,
    ///     ..Default::default()
    /// };
    /// let mut renderer = lampa::Renderer::with_options(ctx, lampa::Scene::room()?, options)?;
    /// println!("{}", renderer.plan().target.reason);
    /// let frame = renderer.render(0.0)?;
    /// lampa::capture::write_png("room.png".as_ref(), &frame, lampa::scene::Encoding::Srgb)?;
    /// # Ok(()) }
    /// ```
    pub fn with_options(
        ctx: Arc<Context>,
        scene: Scene,
        options: plan::PlanOptions,
    ) -> Result<Renderer, Error> {
        Renderer::from_prepared(ctx, plan::Prepared::new(scene, options)?)
    }

    /// [`Renderer::with_options`] of a scene prepared (validated, flattened, its BVH built)
    /// beforehand, perhaps on another thread while `ctx` was opening.
    ///
    /// ```no_run
    /// # fn main() -> Result<(), lampa::Error> {
    /// let opening = std::thread::spawn(|| lampa::Context::new(&lampa::ContextOptions::from_env()));
    /// let scene = lampa::Scene::load("assets/scenes/bunny.toml")?;
    /// let prepared = lampa::plan::Prepared::new(scene, Default::default())?;
    /// let ctx = std::sync::Arc::new(opening.join().expect("no panic")?);
    /// let mut renderer = lampa::Renderer::from_prepared(ctx, prepared)?;
    /// let frame = renderer.render(0.0)?;
    /// # Ok(()) }
    /// ```
    pub fn from_prepared(ctx: Arc<Context>, prepared: plan::Prepared) -> Result<Renderer, Error> {
        let started = std::time::Instant::now();
        let plan = prepared.plan(&device_caps(&ctx))?;
        let plan_ms = prepared.ms + ms_since(started);
        let plan::Prepared {
            scene,
            world,
            options,
            ..
        } = prepared;
        let mut renderer = Renderer::with_plan(ctx, scene, plan, &world, options)?;
        renderer.build.plan_ms = plan_ms;
        Ok(renderer)
    }

    /// Allocates exactly what `plan` lists, uploads the initial buffers in one submission and
    /// builds the plan's passes.
    fn with_plan(
        ctx: Arc<Context>,
        scene: Scene,
        plan: Plan,
        world: &WorldMesh,
        options: plan::PlanOptions,
    ) -> Result<Renderer, Error> {
        let slot_count = plan::FRAME_SLOTS as usize;
        let data = InitialData::new(&scene, &plan, world);
        let mut build = BuildReport {
            bvh_build_ms: plan.bvh_build_ms,
            ..BuildReport::default()
        };
        let started = std::time::Instant::now();
        let mut resources = Resources::default();
        for b in &plan.buffers {
            resources.insert_buffers(b.id, allocate_buffer(&ctx, b)?);
        }
        for i in &plan.images {
            resources.insert_image(i.id, allocate_image(&ctx, &plan, i)?, i.format);
        }
        build.allocate_ms = ms_since(started);
        let started = std::time::Instant::now();
        upload(&ctx, &plan, &resources, &data)?;
        build.upload_ms = ms_since(started);
        let started = std::time::Instant::now();
        let passes = plan
            .passes
            .iter()
            .map(|p| passes::build(&ctx, &plan, p, &resources, &data.draws))
            .collect::<Result<Vec<_>, GpuError>>()?;
        build.passes_ms = ms_since(started);
        build.built_passes = plan.passes.iter().map(|p| p.name.clone()).collect();
        let commands = Commands::new(&ctx, slot_count)?;
        let timestamps = Timestamps::new(&ctx, slot_count, 2 * passes.len() as u32)?;
        let jitter = jitter_offsets(plan.sampling.jitter_passes, plan.sampling.msaa);
        Ok(Renderer {
            ctx,
            scene,
            plan,
            options,
            draws: data.draws.clone(),
            build,
            commands,
            passes,
            timestamps,
            resources,
            tracker: Tracker::default(),
            pending: vec![None; slot_count],
            slot_times: vec![0.0; slot_count],
            jitter,
            timings: Vec::new(),
            partial: None,
            frames_done: 0,
            posed: None,
            frames: None,
            streamed: vec![None; slot_count],
            stream_next: 0,
            latest: None,
        })
    }

    /// Re-plans for `scene` (a new camera, size, mode, shading, shadows, lights or materials) and
    /// keeps what the new plan asks for unchanged: a pass whose plan (shaders, specialisation
    /// constants, uses), sample count, shading, image formats and draws are the same, its
    /// descriptor sets pointed at the new plan's resources; an image of the same id, format,
    /// samples, usage and size; a buffer of the same id, size, copies, memory and usage, its
    /// initial data uploaded again. The rest is built anew and the old dropped. The frame is
    /// the one a new [`Renderer::with_options`] of `scene` would render.
    ///
    /// Frames in flight are collected first (their timings join [`Renderer::timings`]). A
    /// scene or plan error leaves the renderer as it was; so does a device error while building,
    /// which puts back what it had moved (should pointing the kept passes back fail too, they
    /// are dropped and frames record nothing until a re-plan succeeds).
    pub fn replan(&mut self, scene: Scene) -> Result<&BuildReport, Error> {
        scene.validate()?;
        let started = std::time::Instant::now();
        let world = build_world(&scene);
        let plan = plan::plan_with(&scene, &device_caps(&self.ctx), &world, self.options)?;
        let plan_ms = ms_since(started);
        let flushed = self.flush()?;
        self.timings.extend(flushed);
        // Nothing of the old plan may be in use while it is taken apart.
        self.commands.wait_all()?;
        let data = InitialData::new(&scene, &plan, &world);
        let mut build = BuildReport {
            plan_ms,
            bvh_build_ms: plan.bvh_build_ms,
            ..BuildReport::default()
        };
        let same_size = (plan.width, plan.height) == (self.plan.width, self.plan.height);
        let mut fresh = Resources::default();
        for b in &plan.buffers {
            if self.plan.buffers.iter().any(|old| same_buffer(old, b)) {
                let copies = self.resources.take_buffers(b.id).expect("planned before");
                fresh.insert_buffers(b.id, copies);
                build.kept_buffers.push(b.id);
            }
        }
        for i in &plan.images {
            if same_size && self.plan.images.iter().any(|old| same_image(old, i)) {
                let (image, format) = self.resources.take_image(i.id).expect("planned before");
                fresh.insert_image(i.id, image, format);
                build.kept_images.push(i.id);
            }
        }
        // A pass is kept where everything it was built from is the same; its descriptor sets are
        // pointed at the new resources below.
        let old_key = |p: &PassPlan| PassKey::of(&self.plan, p);
        let mut old_passes: Vec<Option<(PassKey, Box<dyn Pass>)>> = self
            .plan
            .passes
            .iter()
            .map(old_key)
            .zip(std::mem::take(&mut self.passes))
            .map(Some)
            .collect();
        let mut kept_from: Vec<Option<usize>> = Vec::new();
        let mut passes: Vec<Option<Box<dyn Pass>>> = Vec::new();
        for p in &plan.passes {
            let key = PassKey::of(&plan, p);
            let found = old_passes
                .iter()
                .position(|old| old.as_ref().is_some_and(|(k, _)| *k == key));
            kept_from.push(found);
            passes.push(found.and_then(|j| old_passes[j].take().map(|(_, pass)| pass)));
        }
        let built = self.build_rest(&plan, &mut fresh, &mut passes, &data, &mut build);
        let (passes, timestamps) = match built {
            Ok(done) => done,
            Err(e) => {
                // Back as it was: the kept objects return to the old plan's places.
                for id in std::mem::take(&mut build.kept_buffers) {
                    let copies = fresh.take_buffers(id).expect("moved above");
                    self.resources.insert_buffers(id, copies);
                }
                for id in std::mem::take(&mut build.kept_images) {
                    let (image, format) = fresh.take_image(id).expect("moved above");
                    self.resources.insert_image(id, image, format);
                }
                let mut pointed_back = true;
                for (pass, from) in passes.into_iter().zip(kept_from) {
                    if let (Some(mut pass), Some(j)) = (pass, from) {
                        // It may point at the new resources already: back at the old ones,
                        // which it was built over and fitted.
                        pointed_back &= pass
                            .rebind(&self.plan, &self.resources, &self.draws)
                            .is_ok();
                        let key = old_key(&self.plan.passes[j]);
                        old_passes[j] = Some((key, pass));
                    }
                }
                if pointed_back {
                    self.passes = old_passes
                        .into_iter()
                        .map(|p| p.expect("every old pass is back").1)
                        .collect();
                } else {
                    // No descriptor set may name a freed object: without passes the renderer
                    // records nothing until a re-plan succeeds and builds them all.
                    drop(old_passes);
                    self.plan.passes.clear();
                }
                return Err(e);
            }
        };
        for (p, from) in plan.passes.iter().zip(&kept_from) {
            match from {
                Some(_) => build.kept_passes.push(p.name.clone()),
                None => build.built_passes.push(p.name.clone()),
            }
        }
        // The newest frame stays readable where its readback buffer and layout are the same.
        let readable = build.kept_buffers.contains(&ResourceId::Readback)
            && same_size
            && plan.target.format == self.plan.target.format;
        if !readable {
            self.latest = None;
        }
        if !(same_size
            && plan.target.format == self.plan.target.format
            && plan.sampling.jitter_passes == self.plan.sampling.jitter_passes
            && scene.output.encoding == self.scene.output.encoding)
        {
            self.frames = None;
        }
        // What was not kept goes now (passes before the resources they point at); the GPU is
        // idle.
        drop(old_passes);
        self.passes = passes;
        drop(std::mem::replace(&mut self.resources, fresh));
        self.timestamps = timestamps;
        self.tracker.keep_images(&build.kept_images);
        self.jitter = jitter_offsets(plan.sampling.jitter_passes, plan.sampling.msaa);
        self.partial = None;
        self.draws = data.draws;
        self.scene = scene;
        self.plan = plan;
        self.build = build;
        Ok(&self.build)
    }

    /// The fallible part of a re-plan: allocates what `fresh` lacks, builds the passes that
    /// were not kept, then uploads the initial data (last: the kept buffers are the old plan's
    /// until then).
    fn build_rest(
        &self,
        plan: &Plan,
        fresh: &mut Resources,
        passes: &mut [Option<Box<dyn Pass>>],
        data: &InitialData,
        build: &mut BuildReport,
    ) -> Result<(Vec<Box<dyn Pass>>, Timestamps), Error> {
        let started = std::time::Instant::now();
        for b in &plan.buffers {
            if !build.kept_buffers.contains(&b.id) {
                fresh.insert_buffers(b.id, allocate_buffer(&self.ctx, b)?);
            }
        }
        for i in &plan.images {
            if !build.kept_images.contains(&i.id) {
                fresh.insert_image(i.id, allocate_image(&self.ctx, plan, i)?, i.format);
            }
        }
        build.allocate_ms = ms_since(started);
        let started = std::time::Instant::now();
        let mut built: Vec<Option<Box<dyn Pass>>> = Vec::new();
        for (p, kept) in plan.passes.iter().zip(passes.iter()) {
            built.push(match kept {
                Some(_) => None,
                None => Some(passes::build(&self.ctx, plan, p, fresh, &data.draws)?),
            });
        }
        build.passes_ms = ms_since(started);
        let timestamps = Timestamps::new(
            &self.ctx,
            self.commands.slots(),
            2 * plan.passes.len() as u32,
        )?;
        let started = std::time::Instant::now();
        upload(&self.ctx, plan, fresh, data)?;
        build.upload_ms = ms_since(started);
        // Last: an error before it leaves the kept passes pointing at the old resources.
        for pass in passes.iter_mut().flatten() {
            pass.rebind(plan, fresh, &data.draws)?;
        }
        let passes = passes
            .iter_mut()
            .zip(built)
            .map(|(kept, built)| kept.take().or(built).expect("kept or built"))
            .collect();
        Ok((passes, timestamps))
    }

    /// What the last construction or [`Renderer::replan`] kept, built and spent.
    pub fn build_report(&self) -> &BuildReport {
        &self.build
    }

    /// The plan this renderer was built from: its passes, specialisation constants and what was
    /// left out.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The validated scene being rendered (lights move per frame; the rest is fixed at
    /// construction).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The Vulkan context shared with any other renderer or capture on the same device.
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// What was created for each planned resource, in bytes (all copies of a per-slot buffer; an
    /// image's texels): `check`'s numbers are held to these.
    pub fn allocated(&self) -> Vec<(ResourceId, u64)> {
        self.resources.allocated()
    }

    /// The device memory each image got, the driver's tile padding included.
    pub fn image_memory(&self) -> Vec<(ResourceId, u64)> {
        self.resources.image_memory()
    }

    /// The timings of every frame rendered so far, oldest first. [`Renderer::take_timings`]
    /// empties the list.
    pub fn timings(&self) -> &[FrameTiming] {
        &self.timings
    }

    /// The timings so far, leaving the list empty.
    pub fn take_timings(&mut self) -> Vec<FrameTiming> {
        std::mem::take(&mut self.timings)
    }

    /// Renders the frame at time `t` (seconds) and reads it back.
    pub fn render(&mut self, t: f64) -> Result<Frame, Error> {
        let mut out = None;
        self.render_sequence(&[t], |_, frame| {
            out = Some(frame);
            Ok(())
        })?;
        Ok(out.expect("one frame was rendered"))
    }

    /// [`Renderer::render`], and hands the finished image to `present` in the same submission
    /// (after its last jittered pass): what a window shows is exactly the frame returned.
    pub fn render_presenting(&mut self, t: f64, present: &mut dyn Present) -> Result<Frame, Error> {
        let mut out = None;
        self.render_each_presenting(
            &[t],
            &mut |_, frame: &Frame| {
                out = Some(frame.clone());
                Ok(())
            },
            Some(present),
        )?;
        Ok(out.expect("one frame was rendered"))
    }

    /// Renders one frame lit by `lights`, posed by the caller, instead of the scene's lights at a
    /// time: one [`PosedLight`] per light of the scene, in order (start from
    /// [`Scene::lights_at`]). Everything else is as [`Renderer::render`] at time `t`.
    ///
    /// The lights are held to the scene file's rules (an error names `light[i]`); a count other
    /// than the scene's is an [`Error::Usage`].
    pub fn render_with_lights(&mut self, t: f64, lights: &[PosedLight]) -> Result<Frame, Error> {
        if lights.len() != self.scene.lights.len() {
            return Err(Error::Usage(format!(
                "render_with_lights: {} lights given, but the scene has {} (one pose per light)",
                lights.len(),
                self.scene.lights.len()
            )));
        }
        let check = Scene {
            source: self.scene.source.clone(),
            camera: self.scene.camera.clone(),
            lights: lights.iter().map(Light::from).collect(),
            ..Scene::default()
        };
        check.validate()?;
        self.posed = Some(lights.to_vec());
        let frame = self.render(t);
        self.posed = None;
        frame
    }

    /// Renders a frame at each of `times`, handing each to `sink` in order. Frame k + 1 is
    /// recorded and submitted before frame k is read back and passed on, so the GPU works while
    /// the caller encodes.
    ///
    /// Each frame is the caller's to keep; [`Renderer::render_each`] lends them instead and
    /// allocates no frame per frame.
    ///
    /// On lavapipe, a frame whose trace pass ran past llvmpipe's loop limit is not handed on:
    /// it is traced again with half as many pixels per invocation, and the renderer keeps that
    /// (re-planned as [`Renderer::replan`] does; [`Renderer::trace_items_per_lane`] says how
    /// many). At one pixel per invocation the frame is an [`Error::LoopLimit`] instead.
    pub fn render_sequence(
        &mut self,
        times: &[f64],
        mut sink: impl FnMut(usize, Frame) -> Result<(), Error>,
    ) -> Result<(), Error> {
        self.render_each(times, |i, frame| sink(i, frame.clone()))
    }

    /// [`Renderer::render_sequence`], lending each frame to `sink`: the frame's buffer is
    /// allocated at the renderer's first frame and refilled by every frame's readback, so a
    /// frame loop allocates nothing frame-sized, however it splits its frames into calls (as
    /// `lampa render` and `lampa bench` run).
    ///
    /// A frame is an 8-bit frame ([`Frame::rgb8`]) when the plan's colour target is 8-bit
    /// ([`Plan::target`]), else linear floats.
    pub fn render_each(
        &mut self,
        times: &[f64],
        mut sink: impl FnMut(usize, &Frame) -> Result<(), Error>,
    ) -> Result<(), Error> {
        self.render_each_presenting(times, &mut sink, None)
    }

    /// The frame slot the next [`Renderer::submit_frame`] goes into. A window ties the semaphore
    /// its acquire signals to this slot: after [`Renderer::reclaim`], the slot's previous
    /// submission, and every wait on a semaphore it made, is complete.
    pub fn next_slot(&self) -> usize {
        self.stream_next
    }

    /// How many streamed frames are in flight (submitted, not yet collected).
    pub fn in_flight(&self) -> usize {
        self.streamed.iter().filter(|s| s.is_some()).count()
    }

    /// Waits for the streamed frame in flight in [`Renderer::next_slot`], if any, and hands
    /// back its timing; its pixels stay in the slot's readback buffer until the slot is
    /// submitted again ([`Renderer::latest_frame`] reads them).
    pub fn reclaim(&mut self) -> Result<Option<FrameTiming>, Error> {
        let slot = self.stream_next;
        let Some(time) = self.streamed[slot] else {
            return Ok(None);
        };
        let result = self.collect_streamed(slot, time);
        if result.is_err() {
            self.abandon();
        }
        result.map(Some)
    }

    fn collect_streamed(&mut self, slot: usize, time: f64) -> Result<FrameTiming, Error> {
        self.collect_timing(slot)?;
        self.streamed[slot] = None;
        self.latest = Some(slot);
        let mut timing = self.partial.take().unwrap_or_default();
        timing.frame = self.frames_done;
        timing.time = time;
        self.frames_done += 1;
        Ok(timing)
    }

    /// Submits the frame at time `t` (seconds) into [`Renderer::next_slot`] and returns without
    /// waiting for it: the streaming counterpart of [`Renderer::render_presenting`], for a
    /// consumer that takes one frame at a time (a window). `present` records the copy into a
    /// swapchain image in the same submission.
    ///
    /// When the slot still holds a frame in flight, it is waited for first and its timing
    /// returned (as [`Renderer::reclaim`] would have). Frames are collected in submission order;
    /// [`Renderer::flush`] collects those still in flight. A plan with jittered passes is
    /// averaged on the host and cannot be streamed: [`Error::Usage`]. A streamed frame whose
    /// trace pass ran past lavapipe's loop limit is not traced again, as
    /// [`Renderer::render_sequence`] does: its collection is an [`Error::LoopLimit`], after
    /// which [`Renderer::split_trace_work`] lets the stream go on.
    ///
    /// ```no_run
    /// # fn main() -> Result<(), lampa::Error> {
    /// let ctx = std::sync::Arc::new(lampa::Context::new(&lampa::ContextOptions::from_env())?);
    /// let mut renderer = lampa::Renderer::new(ctx, lampa::Scene::room()?)?;
    /// for k in 0..10 {
    ///     // Two frames are in flight: this waits only for the one submitted two calls ago.
    ///     if let Some(done) = renderer.submit_frame(k as f64 / 25.0, None)? {
    ///         println!("frame {}: GPU {:.1} ms", done.frame, done.gpu_ms);
    ///     }
    /// }
    /// let rest = renderer.flush()?;
    /// let last = renderer.latest_frame()?.expect("a frame was streamed");
    /// println!("{} more frames; the last is {}x{}", rest.len(), last.width, last.height);
    /// # Ok(()) }
    /// ```
    pub fn submit_frame(
        &mut self,
        t: f64,
        present: Option<&mut dyn Present>,
    ) -> Result<Option<FrameTiming>, Error> {
        if self.jitter.len() > 1 {
            return Err(Error::Usage(format!(
                "submit_frame: the plan averages {} jittered passes on the host, which a \
                 stream of single submissions cannot; render 1 sample, or use render_each",
                self.jitter.len()
            )));
        }
        crate::scene::animation::check_time(&self.scene.lights, t).map_err(|e| {
            let file = self.scene.source.as_deref().unwrap_or("scene".as_ref());
            Error::Usage(format!("{}: {e}", file.display()))
        })?;
        let done = self.reclaim()?;
        let slot = self.stream_next;
        if self.latest == Some(slot) {
            // Its readback buffer is about to be overwritten.
            self.latest = None;
        }
        if let Err(e) = self.submit(slot, t, self.jitter[0], present) {
            self.abandon();
            return Err(e);
        }
        self.streamed[slot] = Some(t);
        self.stream_next = (slot + 1) % self.streamed.len();
        Ok(done)
    }

    /// Waits for every streamed frame still in flight and returns their timings, oldest first.
    /// Anything that replaces or drops what those frames use (a swapchain, the renderer) calls
    /// this first.
    pub fn flush(&mut self) -> Result<Vec<FrameTiming>, Error> {
        let slots = self.streamed.len();
        let mut done = Vec::new();
        // The oldest frame in flight is in the next slot: slots are filled round in order.
        for _ in 0..slots {
            if let Some(timing) = self.reclaim()? {
                done.push(timing);
            }
            self.stream_next = (self.stream_next + 1) % slots;
        }
        Ok(done)
    }

    /// The newest streamed frame, read back: what a window presented last. Call
    /// [`Renderer::flush`] first: `None` while any streamed frame is in flight, before any was
    /// collected, after [`Renderer::render_each`] reused the slots, and after a
    /// [`Renderer::replan`] that replaced the readback buffers or changed the size or target.
    /// The frame is lent, as [`Renderer::render_each`] lends its frames.
    pub fn latest_frame(&mut self) -> Result<Option<&Frame>, Error> {
        let Some(slot) = self.latest else {
            return Ok(None);
        };
        if self.streamed.iter().any(Option::is_some) {
            return Ok(None);
        }
        let (mut frame, pass) = self.take_frames()?;
        let read = self.read_pixels(slot, &mut frame);
        self.frames = Some((frame, pass));
        read?;
        Ok(self.frames.as_ref().map(|(frame, _)| frame))
    }

    fn render_each_presenting(
        &mut self,
        times: &[f64],
        sink: &mut impl FnMut(usize, &Frame) -> Result<(), Error>,
        present: Option<&mut dyn Present>,
    ) -> Result<(), Error> {
        // Refused before any work: a damped pendulum cannot be simulated without bound (issue 15).
        // The latest time is the one to check: each pendulum reaches every time up to its horizon.
        let latest = times.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        crate::scene::animation::check_time(&self.scene.lights, latest).map_err(|e| {
            let file = self.scene.source.as_deref().unwrap_or("scene".as_ref());
            Error::Usage(format!("{}: {e}", file.display()))
        })?;
        // Streamed frames still in flight are collected first (their timings join
        // `timings()`): the jobs below reuse their slots and readback buffers.
        let flushed = self.flush()?;
        self.timings.extend(flushed);
        self.latest = None;
        let mut present = present;
        let mut first = 0;
        loop {
            let mut delivered = 0;
            let mut counted = |i: usize, frame: &Frame| {
                delivered = i + 1;
                sink(first + i, frame)
            };
            let present = present.as_mut().map(|p| &mut **p as &mut dyn Present);
            let result = self.render_sequence_inner(&times[first..], &mut counted, present);
            if result.is_err() {
                self.abandon();
            }
            match result {
                // The frames before it were whole and are delivered; from it on, the work split
                // further (the README's Limits).
                Err(e @ Error::LoopLimit { time, .. }) => {
                    let was = self.trace_work();
                    if !self.split_trace_work()? {
                        return Err(e);
                    }
                    log::info!(
                        "the frame at t = {time} s ran past lavapipe's loop limit at {was}: \
                         traced again at {}",
                        self.trace_work()
                    );
                    first += delivered;
                }
                result => return result,
            }
        }
    }

    /// The pixels each invocation of the plan's trace kernel takes ([`plan::trace_items_per_lane`],
    /// or fewer once a frame ran past lavapipe's loop limit: [`Error::LoopLimit`]); `None`
    /// without a trace pass.
    pub fn trace_items_per_lane(&self) -> Option<u32> {
        self.trace_pass()?
            .constant(crate::shaders::spec_id::TRACE_ITEMS_PER_LANE)
    }

    /// The dispatches the trace pass shares a frame's lights out among
    /// ([`plan::PlanOptions::light_groups`]: 1 but after a fallback past lavapipe's loop limit);
    /// `None` without a trace pass.
    pub fn trace_light_groups(&self) -> Option<u32> {
        let pass = self.trace_pass()?;
        Some(
            pass.constant(crate::shaders::spec_id::LIGHT_GROUPS)
                .unwrap_or(1),
        )
    }

    /// Whether the trace kernel's subgroups take their work from a counter
    /// ([`plan::DeviceCaps::trace_shared_work`], [`plan::PlanOptions::trace_work_per_group`]);
    /// `None` without a trace pass.
    pub fn trace_shared_work(&self) -> Option<bool> {
        let pass = self.trace_pass()?;
        Some(pass.constant(crate::shaders::spec_id::TRACE_SHARED_WORK) == Some(1))
    }

    /// After an [`Error::LoopLimit`], re-plans so that each invocation batch of the trace kernel
    /// runs fewer loop turns: half as many pixels per invocation while it takes more than one,
    /// then twice as many light groups (each dispatch shades a share of the lights,
    /// [`plan::PlanOptions::light_groups`]) up to one light a group. Returns whether it could;
    /// `false`, with nothing changed, without a trace pass or with nothing left to split.
    /// [`Renderer::render_each`] and [`Renderer::render_sequence`] do this themselves and trace
    /// the frame again; a stream ([`Renderer::submit_frame`], [`Renderer::reclaim`]) has lost the
    /// frame, and its other frames in flight were abandoned with the error, so it goes on with
    /// its next submission.
    pub fn split_trace_work(&mut self) -> Result<bool, Error> {
        let (Some(items), Some(groups)) = (self.trace_items_per_lane(), self.trace_light_groups())
        else {
            return Ok(false);
        };
        let lights = self.plan_light_count();
        if items > 1 {
            self.options.trace_items_per_lane = Some(items / 2);
        } else if groups < lights {
            self.options.light_groups = Some((groups * 2).min(lights));
        } else {
            return Ok(false);
        }
        self.replan(self.scene.clone())?;
        Ok(true)
    }

    /// How the trace kernel splits its work, in words, for the fallback's log line.
    fn trace_work(&self) -> String {
        let items = self.trace_items_per_lane().unwrap_or(1);
        match self.trace_light_groups().unwrap_or(1) {
            1 => format!("{items} pixel(s) per invocation"),
            groups => format!("{items} pixel(s) per invocation and {groups} light groups"),
        }
    }

    /// The lights the plan uploads (`LIGHT_COUNT`: the scene's, less any it leaves out).
    fn plan_light_count(&self) -> u32 {
        self.trace_pass()
            .and_then(|p| p.constant(crate::shaders::spec_id::LIGHT_COUNT))
            .unwrap_or(0)
    }

    /// The plan's trace pass (raytrace or hybrid), if it has one.
    fn trace_pass(&self) -> Option<&plan::PassPlan> {
        self.plan
            .passes
            .iter()
            .find(|p| matches!(p.kind, plan::PassKind::Trace | plan::PassKind::HybridTrace))
    }

    /// Leaves no submission pending on resources the caller may drop, after an error.
    fn abandon(&mut self) {
        let _ = self.commands.drain();
        self.pending.iter_mut().for_each(|p| *p = None);
        self.streamed.iter_mut().for_each(|p| *p = None);
        self.partial = None;
        self.latest = None;
    }

    /// The frames [`Renderer::render_each`] lends, allocated at the first call: the frame as it
    /// is handed on, and the jittered pass averaged into it.
    fn take_frames(&mut self) -> Result<(Frame, Frame), Error> {
        if let Some(frames) = self.frames.take() {
            return Ok(frames);
        }
        let (width, height) = (self.scene.output.width, self.scene.output.height);
        let passes = self.jitter.len();
        // The plan gives an 8-bit target only without jittered passes, so an 8-bit frame is
        // never averaged; only jittered anti-aliasing needs a second frame to average into.
        Ok((
            if self.plan.target.format.is_8bit() {
                Frame::try_new_rgb8(width, height, self.scene.output.encoding)?
            } else {
                Frame::try_new(width, height)?
            },
            Frame::try_new(width, if passes > 1 { height } else { 0 })?,
        ))
    }

    /// Every frame is one job per jittered pass (one job without jittering). Jobs go round the
    /// frame slots: job j + 1 is submitted before job j is read back, and a frame's passes are
    /// averaged as they arrive, so jittered anti-aliasing overlaps just as plain frames do.
    fn render_sequence_inner(
        &mut self,
        times: &[f64],
        sink: &mut impl FnMut(usize, &Frame) -> Result<(), Error>,
        mut present: Option<&mut dyn Present>,
    ) -> Result<(), Error> {
        let slots = self.pending.len();
        let passes = self.jitter.len();
        let jobs = times.len() * passes;
        let (mut sum, mut pass) = self.take_frames()?;
        // Reads back job `job` (in slot `job % slots`), adds it to the frame being averaged, and
        // hands the frame on after its last pass.
        let mut finish = |this: &mut Self, job: usize, sum: &mut Frame, pass: &mut Frame| {
            let target = if passes == 1 { &mut *sum } else { &mut *pass };
            this.collect(job % slots, target)?;
            if passes > 1 {
                if job % passes == 0 {
                    sum.pixels.copy_from_slice(&pass.pixels);
                } else {
                    sum.pixels
                        .iter_mut()
                        .zip(&pass.pixels)
                        .for_each(|(s, p)| *s += *p);
                }
            }
            if job % passes == passes - 1 {
                if passes > 1 {
                    let n = passes as f32;
                    sum.pixels.iter_mut().for_each(|s| *s /= n);
                }
                let mut timing = this.partial.take().unwrap_or_default();
                timing.frame = this.frames_done;
                timing.time = times[job / passes];
                this.frames_done += 1;
                this.timings.push(timing);
                sink(job / passes, &*sum)?;
            }
            Ok::<(), Error>(())
        };
        for job in 0..jobs {
            let slot = job % slots;
            if let Some(previous) = self.pending[slot] {
                finish(self, previous, &mut sum, &mut pass)?;
            }
            // The window gets the frame's last jittered pass, the image complete.
            let hook: Option<&mut dyn Present> = match present {
                Some(ref mut p) if job % passes == passes - 1 => Some(&mut **p),
                _ => None,
            };
            self.submit(slot, times[job / passes], self.jitter[job % passes], hook)?;
            self.pending[slot] = Some(job);
        }
        // The last jobs, in submission order.
        for job in jobs.saturating_sub(slots)..jobs {
            if self.pending[job % slots] == Some(job) {
                finish(self, job, &mut sum, &mut pass)?;
            }
        }
        self.frames = Some((sum, pass));
        Ok(())
    }

    /// Writes the lights at time `t` into slot `slot` and records the plan's passes: before each,
    /// the barriers its declared uses need, a debug label and a timestamp pair around it.
    fn submit(
        &mut self,
        slot: usize,
        t: f64,
        jitter: (f64, f64),
        present: Option<&mut dyn Present>,
    ) -> Result<(), Error> {
        // Waiting for the slot's fence first: its light buffer may still be read by the GPU.
        let mut rec = self.commands.begin(slot)?;
        self.slot_times[slot] = t;
        let lights = match &self.posed {
            Some(posed) => gpu_posed_lights(&self.scene, &self.plan.lights, posed),
            None => gpu_lights(&self.scene, &self.plan.lights, t),
        };
        self.resources
            .buffer_mut(ResourceId::Lights, slot)
            .write(0, bytemuck::cast_slice(&lights))?;
        let frame = gpu_frame(&self.scene, jitter);
        let input = FrameInput {
            frame: &frame,
            background: self.scene.output.background.as_vec3().to_array(),
        };
        self.timestamps.reset(&mut rec);
        self.tracker.begin_frame(&self.resources);
        for (i, (pass, planned)) in self.passes.iter().zip(&self.plan.passes).enumerate() {
            let i = i as u32;
            rec.begin_label(&planned.name);
            // ALL_COMMANDS: each stamp waits for the work before it, so a pair brackets one pass.
            let stage = vk::PipelineStageFlags2::ALL_COMMANDS;
            self.timestamps.write(&mut rec, 2 * i, stage);
            self.tracker
                .before(&mut rec, &self.resources, &planned.uses);
            pass.record(&mut rec, &self.resources, &input);
            self.timestamps.write(&mut rec, 2 * i + 1, stage);
            rec.end_label();
        }
        self.tracker
            .end_frame(&mut rec, &self.resources, &self.plan);
        self.timestamps.copy(
            &mut rec,
            self.resources.buffer(ResourceId::Timestamps, slot),
        );
        match present {
            Some(present) => {
                present.record(&mut rec, self.resources.image(self.presented_image()));
                let (waits, signals) = (present.waits(), present.signals());
                self.commands.submit_with(rec, &waits, &signals)?;
            }
            None => self.commands.submit(rec)?,
        }
        Ok(())
    }

    /// Waits for slot `slot` and reads its frame into `frame`.
    fn collect(&mut self, slot: usize, frame: &mut Frame) -> Result<(), Error> {
        self.collect_timing(slot)?;
        self.read_pixels(slot, frame)
    }

    /// Waits for slot `slot` and adds its GPU time and rays to the frame being timed.
    fn collect_timing(&mut self, slot: usize) -> Result<(), Error> {
        self.commands.wait(slot, "a frame")?;
        self.pending[slot] = None;
        let t = self
            .timestamps
            .read_ms(self.resources.buffer(ResourceId::Timestamps, slot))?;
        let rays = self.trace_counts(slot)?;
        let timing = self.partial.get_or_insert_with(|| FrameTiming {
            passes: self
                .plan
                .passes
                .iter()
                .map(|p| PassTiming {
                    name: p.name.clone(),
                    gpu_ms: 0.0,
                })
                .collect(),
            ..FrameTiming::default()
        });
        timing.jitter_passes += 1;
        if let Some(r) = rays {
            // Summed over the frame's jittered passes, as its GPU time is.
            let sum = timing.rays.get_or_insert_with(Default::default);
            *sum = sum.plus(&r);
        }
        for (i, pass) in timing.passes.iter_mut().enumerate() {
            let ms = t[2 * i + 1] - t[2 * i];
            pass.gpu_ms += ms;
            timing.gpu_ms += ms;
        }
        Ok(())
    }

    /// Copies slot `slot`'s readback buffer into `frame`, after its fence.
    fn read_pixels(&mut self, slot: usize, frame: &mut Frame) -> Result<(), Error> {
        let extent = vk::Extent2D {
            width: self.plan.width,
            height: self.plan.height,
        };
        let started = std::time::Instant::now();
        let buffer = self.resources.buffer(ResourceId::Readback, slot);
        match frame.rgb8_mut() {
            Some(rgb) => readback::read_rgb8(buffer, extent, rgb)?,
            None => readback::read_rgb(buffer, extent, &mut frame.pixels)?,
        }
        if let Some(timing) = &mut self.partial {
            timing.readback_ms += started.elapsed().as_secs_f64() * 1e3;
        }
        Ok(())
    }
}

impl Renderer {
    /// The image the readback pass copies out: the frame as it is read back.
    fn presented_image(&self) -> ResourceId {
        self.plan
            .passes
            .iter()
            .filter(|p| p.kind == plan::PassKind::Readback)
            .flat_map(|p| &p.uses)
            .find(|u| u.access == plan::Access::TransferRead)
            .map_or(ResourceId::Colour, |u| u.resource)
    }

    /// The rays slot `slot`'s trace pass counted, after its fence; `None` without a trace pass
    /// or where the plan does not count them. [`Error::LoopLimit`] where the pass flagged a batch
    /// that lavapipe's loop limiter cut short.
    fn trace_counts(&self, slot: usize) -> Result<Option<passes::trace::RayCounts>, Error> {
        if self.trace_pass().is_none() {
            return Ok(None);
        }
        let bytes = self.resources.buffer(ResourceId::RayCounts, slot).read()?;
        let words: Vec<u32> = bytes
            .chunks_exact(4)
            .take(2 * passes::trace::COUNT_ENTRIES)
            .map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]))
            .collect();
        if passes::trace::loop_limit_reached(&words) {
            return Err(Error::LoopLimit {
                time: self.slot_times[slot],
                items_per_lane: self.trace_items_per_lane().unwrap_or(1),
                light_groups: self.trace_light_groups().unwrap_or(1),
            });
        }
        Ok(self.plan.count_rays.then(|| passes::trace::RayCounts {
            walk: passes::trace::WalkCounts::from_words(&words[2 * passes::trace::WALK_ENTRY..]),
            ..passes::trace::RayCounts::from_levels(&words[..2 * passes::trace::LEVELS])
        }))
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // Nothing may be freed while the GPU still uses it; the fields then drop themselves.
        let _ = self.commands.drain();
    }
}

/// What a construction or a re-plan kept, built and spent (host milliseconds).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct BuildReport {
    /// Planning, the world mesh and the BVH build included.
    pub plan_ms: f64,
    /// Of which the BVH build, when something is traced.
    pub bvh_build_ms: Option<f64>,
    /// Creating the buffers and images that were not kept.
    pub allocate_ms: f64,
    /// The one submission of initial data (every buffer that has some, kept or not).
    pub upload_ms: f64,
    /// Creating the pipelines and descriptor sets of the passes that were not kept.
    pub passes_ms: f64,
    /// The passes kept from the previous plan, by name.
    pub kept_passes: Vec<String>,
    /// The passes built.
    pub built_passes: Vec<String>,
    /// The buffers kept (their data uploaded again).
    pub kept_buffers: Vec<ResourceId>,
    /// The images kept.
    pub kept_images: Vec<ResourceId>,
}

fn ms_since(started: std::time::Instant) -> f64 {
    started.elapsed().as_secs_f64() * 1e3
}

/// Everything a built pass's pipeline depends on: its plan, and what of the whole plan its
/// constructor reads (samples, shading, every image's format). The size and the draws are not
/// in it: [`Pass::rebind`] gives a kept pass the new ones (the raster pass's viewport, scissor
/// and cull mode are dynamic, and it records the draws it was given; the trace pass's dispatch
/// is recorded from the size), so a camera move that changes which back faces the index buffer
/// holds keeps the pipeline.
#[derive(PartialEq)]
struct PassKey {
    pass: PassPlan,
    sampling: plan::Sampling,
    shading: String,
    formats: Vec<(ResourceId, plan::Format)>,
}

impl PassKey {
    fn of(plan: &Plan, pass: &PassPlan) -> PassKey {
        PassKey {
            pass: pass.clone(),
            sampling: plan.sampling,
            shading: plan.shading.clone(),
            formats: plan.images.iter().map(|i| (i.id, i.format)).collect(),
        }
    }
}

/// Whether an old plan's buffer can serve as the new one: created alike (size, copies, memory
/// and usage, which follows from the accesses).
fn same_buffer(old: &plan::BufferPlan, new: &plan::BufferPlan) -> bool {
    old.id == new.id
        && old.bytes_each == new.bytes_each
        && old.copies == new.copies
        && old.memory == new.memory
        && access::buffer_usage(&old.accesses) == access::buffer_usage(&new.accesses)
}

/// Whether an old plan's image can serve as the new one (the plans' sizes are compared apart).
fn same_image(old: &plan::ImagePlan, new: &plan::ImagePlan) -> bool {
    old.id == new.id
        && old.format == new.format
        && old.samples == new.samples
        && access::image_usage(&old.accesses) == access::image_usage(&new.accesses)
}

fn allocate_buffer(ctx: &Arc<Context>, b: &plan::BufferPlan) -> Result<Vec<Buffer>, GpuError> {
    let usage = access::buffer_usage(&b.accesses);
    let location = match b.memory {
        Memory::DeviceLocal => MemoryLocation::GpuOnly,
        Memory::HostToDevice => MemoryLocation::CpuToGpu,
        Memory::DeviceToHost => MemoryLocation::GpuToCpu,
    };
    (0..b.copies)
        .map(|_| Buffer::new(ctx, &b.name, b.bytes_each, usage, location))
        .collect()
}

fn allocate_image(ctx: &Arc<Context>, plan: &Plan, i: &plan::ImagePlan) -> Result<Image, GpuError> {
    let extent = vk::Extent2D {
        width: plan.width,
        height: plan.height,
    };
    Image::new(
        ctx,
        &i.name,
        extent,
        access::vk_format(i.format),
        vk::SampleCountFlags::from_raw(i.samples),
        access::image_usage(&i.accesses),
        access::aspect(i.format),
    )
}

/// The buffers' initial contents for a plan of a scene: vertices relative to the eye, indices,
/// materials in GPU order, the trace camera and the BVH.
struct InitialData {
    vertex_data: Vec<GpuVertex>,
    index_data: Vec<u32>,
    draws: Vec<Draw>,
    material_data: Vec<GpuMaterial>,
    camera_data: GpuTraceCamera,
    bvh: Option<Arc<crate::bvh::Bvh>>,
    root_box: Option<crate::bvh::GpuRootBox>,
}

impl InitialData {
    fn new(scene: &Scene, plan: &Plan, world: &WorldMesh) -> InitialData {
        let gpu_index = plan::gpu_material_index(scene.materials.len(), &plan.materials);
        let material_data = gpu_materials(scene, &plan.materials, &gpu_index);
        let (index_data, draws) = plan::raster_draws(
            world,
            &gpu_index,
            &material_data,
            &plan.culled_objects,
            scene.camera.eye,
        );
        let eye = scene.camera.eye;
        let vertex_data = world
            .positions
            .iter()
            .zip(&world.normals)
            .map(|(&p, n)| GpuVertex {
                position: (p - eye).as_vec3().to_array(),
                normal: n.as_vec3().to_array(),
            })
            .collect();
        InitialData {
            vertex_data,
            index_data,
            draws,
            material_data,
            camera_data: passes::trace::camera(scene, &jitter_offsets(scene.output.samples, 1)),
            bvh: plan.bvh.clone(),
            root_box: plan.bvh.as_ref().map(|b| b.root_box()),
        }
    }

    fn initial(&self, id: ResourceId) -> Option<&[u8]> {
        match id {
            ResourceId::Vertices => Some(bytemuck::cast_slice(&self.vertex_data)),
            ResourceId::Indices => Some(bytemuck::cast_slice(&self.index_data)),
            ResourceId::Materials => Some(bytemuck::cast_slice(&self.material_data)),
            ResourceId::TraceCamera => Some(bytemuck::bytes_of(&self.camera_data)),
            ResourceId::BvhNodes => Some(bytemuck::cast_slice(&self.bvh.as_ref()?.nodes)),
            ResourceId::BvhPrimitives => Some(bytemuck::cast_slice(&self.bvh.as_ref()?.primitives)),
            ResourceId::BvhNormals => Some(bytemuck::cast_slice(&self.bvh.as_ref()?.normals)),
            ResourceId::BvhRoot => Some(bytemuck::bytes_of(self.root_box.as_ref()?)),
            _ => None,
        }
    }
}

/// Uploads every buffer of `plan` that has initial data, in one submission.
fn upload(
    ctx: &Arc<Context>,
    plan: &Plan,
    resources: &Resources,
    data: &InitialData,
) -> Result<(), GpuError> {
    let targets: Vec<(&Buffer, &[u8])> = plan
        .buffers
        .iter()
        .filter_map(|b| {
            let bytes = data.initial(b.id)?;
            // The plan sized the buffer from the same data: a mismatch is a bug in one of them.
            assert_eq!(
                bytes.len() as u64,
                b.bytes_each,
                "planned size of {}",
                b.name
            );
            Some((resources.buffer(b.id, 0), bytes))
        })
        .collect();
    upload::upload_all(ctx, &targets)
}

fn v4(v: DVec3, w: f32) -> Vec4 {
    v.as_vec3().extend(w)
}

/// The uploaded materials in GPU order; a back index points at the back material's GPU index,
/// or at the material itself when it has none.
pub(crate) fn gpu_materials(
    scene: &Scene,
    uploaded: &[usize],
    gpu_index: &[u32],
) -> Vec<GpuMaterial> {
    let mut out: Vec<GpuMaterial> = uploaded
        .iter()
        .enumerate()
        .map(|(g, &i)| {
            let m = &scene.materials[i];
            let back = m
                .back
                .filter(|_| scene.lighting.two_side)
                .map_or(g as u32, |b| gpu_index[b]);
            gpu_material(m, back)
        })
        .collect();
    if out.is_empty() {
        out.push(GpuMaterial::default());
    }
    out
}

/// The kept lights at time `t`, positions relative to the camera eye.
pub(crate) fn gpu_lights(scene: &Scene, kept: &[usize], t: f64) -> Vec<GpuLight> {
    let mut out: Vec<GpuLight> = kept
        .iter()
        .map(|&i| gpu_light(&animation::pose(&scene.lights[i], t), scene.camera.eye))
        .collect();
    if out.is_empty() {
        out.push(GpuLight::default());
    }
    out
}

/// The kept lights of the caller's posed `lights` (one per scene light), relative to the eye.
fn gpu_posed_lights(scene: &Scene, kept: &[usize], lights: &[PosedLight]) -> Vec<GpuLight> {
    let mut out: Vec<GpuLight> = kept
        .iter()
        .filter_map(|&i| lights.get(i))
        .map(|l| gpu_light(l, scene.camera.eye))
        .collect();
    if out.is_empty() {
        out.push(GpuLight::default());
    }
    out
}

/// A posed light as `types.glsl` lays it out, its position relative to `eye`, the cosine of its
/// cutoff computed in f64 (exactly 0 at 90 degrees).
pub fn gpu_light(l: &PosedLight, eye: DVec3) -> GpuLight {
    let kind = match l.kind {
        LightKind::Directional => LIGHT_DIRECTIONAL,
        LightKind::Point => LIGHT_POINT,
        LightKind::Spot => LIGHT_SPOT,
    };
    GpuLight {
        position: v4(l.position - eye, 0.0),
        direction: v4(l.direction, cos_cutoff(l.cutoff) as f32),
        ambient: v4(l.ambient, l.exponent as f32),
        diffuse: v4(l.diffuse, 0.0),
        specular: v4(l.specular, 0.0),
        attenuation: v4(l.attenuation, 0.0),
        kind: glam::UVec4::new(kind, 0, 0, 0),
    }
}

/// A material as `types.glsl` lays it out, with `back` the GPU index of its back material.
pub fn gpu_material(m: &Material, back: u32) -> GpuMaterial {
    GpuMaterial {
        ambient: v4(m.ambient, 0.0),
        diffuse: v4(m.diffuse, 0.0),
        specular: v4(m.specular, m.shininess as f32),
        emission: v4(m.emission, 0.0),
        back: glam::UVec4::new(back, 0, 0, 0),
        ..gpu_traced_terms(m)
    }
}

/// The ray-traced terms of a material (SPEC 2) as types.glsl lays them out: flags for which of
/// reflectance, Fresnel and transparency apply, and their values (n = 1 and kappa = 0 where not
/// given, as src/reference/trace.rs takes them).
fn gpu_traced_terms(m: &Material) -> GpuMaterial {
    use crate::gpu::types::{
        MATERIAL_EXACT, MATERIAL_FRESNEL, MATERIAL_MIRROR, MATERIAL_TRANSPARENT,
    };
    let mut flags = 0;
    if m.reflectance.is_some() {
        flags |= MATERIAL_MIRROR;
    } else if m.ior.is_some() || m.kappa.is_some() {
        flags |= MATERIAL_FRESNEL;
    }
    if m.transparent {
        flags |= MATERIAL_TRANSPARENT;
    }
    if m.fresnel == crate::scene::Fresnel::Exact {
        flags |= MATERIAL_EXACT;
    }
    GpuMaterial {
        reflectance: v4(m.reflectance.unwrap_or(DVec3::ZERO), 0.0),
        ior: v4(m.ior.unwrap_or(DVec3::ONE), 0.0),
        kappa: v4(m.kappa.unwrap_or(DVec3::ZERO), 0.0),
        transmittance: v4(m.transmittance, 0.0),
        trace: glam::UVec4::new(flags, 0, 0, 0),
        ..GpuMaterial::default()
    }
}

fn gpu_frame(scene: &Scene, jitter: (f64, f64)) -> GpuFrame {
    let (forward, _, _) = camera::basis(&scene.camera);
    GpuFrame {
        view_proj: camera::view_proj_relative(
            &scene.camera,
            scene.output.width,
            scene.output.height,
            jitter,
        )
        .as_mat4(),
        view_back: v4(-forward, 0.0),
        global_ambient: v4(scene.lighting.ambient, 0.0),
    }
}
