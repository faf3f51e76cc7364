//! `lampa view`: a live window on the same renderer. The offscreen [`Renderer`] makes every
//! frame, as it does for `render`; the window is one more consumer of its frames: the renderer's
//! finished image is blitted into a swapchain image in the frame's own submission
//! ([`swapchain::Blit`]), and the newest frame read back is what a screenshot writes.
//!
//! - The animation runs in real time (space pauses; `,` and `.` step a frame; `[` and `]` halve
//!   and double the speed); the left button orbits, the right or middle button pans, the wheel
//!   zooms, R resets the camera; M, V and S switch mode, shading and shadows.
//! - Two frames are in flight: a redraw waits only for the frame two redraws back, whose slot's
//!   acquire semaphore it then reuses ([`Renderer::reclaim`], [`Renderer::submit_frame`]), and
//!   presents without waiting. Whatever replaces what those frames use collects them first.
//! - A change of camera, size, mode, shading or shadows re-plans the renderer in place
//!   ([`Renderer::replan`]: what the new plan asks for unchanged is kept; a camera drag on the
//!   room re-plans in a few ms); the device, window and swapchain stay. A resize recreates the
//!   swapchain first.
//! - The scene file and its meshes are watched ([`watch`]); an edit reloads, and a bad edit
//!   prints the same located error `render` prints and keeps the last good scene on screen.
//! - F12 or P writes a screenshot ([`shot`]); `--script` plays timed input ([`script`]).

pub mod controls;
pub mod script;
pub mod shot;
pub mod swapchain;
pub mod watch;

use crate::frame::Frame;
use crate::gpu::{Context, ContextOptions};
use crate::plan::PassKind;
use crate::renderer::FrameTiming;
use crate::scene::{self, Mode, Scene, Shading};
use crate::{Error, Renderer};
use controls::{Action, Clock, Orbit};
use raw_window_handle::{HasDisplayHandle as _, HasWindowHandle as _};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;
use swapchain::{PresentMode, Surface, Swapchain};
use winit::application::ApplicationHandler;
use winit::dpi::PhysicalSize;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

/// The file format F12 writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ShotFormat {
    /// 8-bit PNG, encoded as the scene's `output.encoding` says.
    #[default]
    Png,
    /// Linear 32-bit float EXR.
    Exr,
}

/// The command line's overrides of a scene, applied to each load.
pub type Overrides = Box<dyn Fn(&mut Scene) -> Result<(), Error>>;

/// What `lampa view` was asked for.
pub struct ViewOptions {
    /// The scene file or model file; `None`: the built-in room.
    pub scene: Option<PathBuf>,
    /// The command line's overrides of the scene file (`--width`, `--mode`, ...), applied to
    /// every load, reloads included.
    pub overrides: Overrides,
    /// What the planner may leave out (`--no-plan`).
    pub plan: crate::plan::PlanOptions,
    /// FIFO, MAILBOX or IMMEDIATE.
    pub present: PresentMode,
    /// What F12 writes.
    pub screenshot_format: ShotFormat,
    /// Timed input to play (`--script`).
    pub script: Option<PathBuf>,
    /// Render this many frames after two warm-up frames, print the frame rate and end.
    pub bench_frames: Option<u32>,
    /// The device to open, as `render --device`.
    pub device: Option<String>,
    /// The validation layer with synchronisation validation (`LAMPA_VALIDATION=1`).
    pub validation: bool,
    /// Asked between frames: an error (such as [`Error::Interrupted`] after Ctrl-C) ends the
    /// session cleanly, the GPU drained and the window closed, and is returned.
    pub interrupted: Box<dyn Fn() -> Result<(), Error>>,
    /// Prints an error that does not end the session (a bad edit of the scene), in the words
    /// `render` would use.
    pub report: Box<dyn Fn(Error)>,
}

/// Opens the window and runs the session until it is closed, quit or the script ends it.
/// Returns the context, whose validation log the caller holds the run to.
pub fn run(options: ViewOptions) -> Result<Arc<Context>, Error> {
    let (base, source) = load(options.scene.as_deref(), &*options.overrides)?;
    let player = match &options.script {
        Some(path) => Some(script::Player::new(script::load(path)?)),
        None => None,
    };
    let window_error = |e: &dyn std::fmt::Display| {
        Error::Window(format!(
            "cannot open a window: {e}. lampa view needs a display: DISPLAY (X11) or \
             WAYLAND_DISPLAY (Wayland); without one, run it under `xvfb-run -a`"
        ))
    };
    let set = |v: &str| std::env::var_os(v).is_some_and(|v| !v.is_empty());
    if !["DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"]
        .into_iter()
        .any(set)
    {
        return Err(window_error(&"no display is set"));
    }
    // winit's OS errors carry the place in its source ("os error at /..../mod.rs:765: ..."):
    // the user needs only what failed.
    let event_loop = EventLoop::new().map_err(|e| {
        let text = e.to_string();
        let reason = text
            .split_once(".rs:")
            .and_then(|(_, rest)| rest.split_once(": "))
            .map_or(text.as_str(), |(_, reason)| reason)
            .trim_end_matches('.')
            .to_string();
        window_error(&reason)
    })?;
    let display = event_loop
        .display_handle()
        .map_err(|e| window_error(&e))?
        .as_raw();
    let required = ash_window::enumerate_required_extensions(display)
        .map_err(|e| crate::gpu::GpuError::from_vk("vkEnumerateInstanceExtensionProperties", e))?;
    let surface_extensions = required
        .iter()
        // SAFETY: ash-window returns pointers to the extension names' static C strings.
        .map(|&p| unsafe { std::ffi::CStr::from_ptr(p) })
        .collect();
    let ctx = Arc::new(Context::new(&ContextOptions {
        validation: options.validation,
        device: options.device.clone(),
        surface_extensions,
    })?);
    let watch = match &options.scene {
        Some(path) => match watch::Watch::new(watch::scene_files(path, &base)) {
            Ok(w) => Some(w),
            Err(e) => {
                log::warn!("not watching the scene's files (no hot reload): {e}");
                None
            }
        },
        None => None,
    };
    let clock = Clock::new(base.animation.fps, base.animation.duration);
    let settings = Settings::of(&base);
    let mut app = App {
        orbit: Orbit::new(&base.camera),
        clock,
        settings,
        base,
        source,
        generation: 0,
        scripted: player.is_some(),
        player,
        bench: options.bench_frames.map(|n| Bench {
            frames: n,
            wall_ms: Vec::new(),
            gpu_ms: Vec::new(),
        }),
        options,
        ctx: ctx.clone(),
        window: None,
        surface: None,
        swapchain: None,
        created_for: (0, 0),
        swapchain_dirty: false,
        renderer: None,
        built: None,
        single_sample_note: false,
        jittered: Vec::new(),
        last: None,
        watch,
        tick: 0,
        started: Instant::now(),
        last_render: None,
        cursor: None,
        buttons: Buttons::default(),
        stats: String::new(),
        last_submit: None,
        timing: None,
        submitted: 0,
        overlapped: 0,
        first_after_replan: false,
        error: None,
    };
    event_loop.set_control_flow(ControlFlow::Poll);
    let outcome = event_loop.run_app(&mut app);
    let error = app.error.take();
    log::info!(
        "{} frames submitted, {} of them while an earlier one was in flight",
        app.submitted,
        app.overlapped
    );
    app.teardown();
    drop(app);
    if let Some(e) = error {
        return Err(e);
    }
    outcome.map_err(|e| Error::Window(format!("the window's event loop failed: {e}")))?;
    Ok(ctx)
}

/// Loads the scene (or the built-in room) with the command line's overrides, and the text a
/// screenshot's scene file is written from.
fn load(
    path: Option<&Path>,
    overrides: &dyn Fn(&mut Scene) -> Result<(), Error>,
) -> Result<(Scene, shot::SourceText), Error> {
    let (mut scene, source) = match path {
        Some(path) => {
            let scene = scene::load_scene(path)?;
            let text = if scene::model::is_model_file(path) {
                scene::model::model_scene_text(path)?
            } else {
                // Read after a clean parse: the text of the scene that loaded.
                std::fs::read_to_string(path).map_err(|e| {
                    Error::Usage(format!(
                        "{}: cannot read the scene file: {e}",
                        path.display()
                    ))
                })?
            };
            (
                scene,
                shot::SourceText {
                    text,
                    path: path.to_path_buf(),
                    embedded: &[],
                },
            )
        }
        None => {
            let (text, path) = scene::builtin::default_scene_text();
            (
                scene::builtin::default_scene()?,
                shot::SourceText {
                    text: text.into(),
                    path,
                    embedded: scene::builtin::embedded_meshes(),
                },
            )
        }
    };
    overrides(&mut scene)?;
    scene.validate()?;
    Ok((scene, source))
}

/// The render settings the keys switch.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Settings {
    mode: Mode,
    shading: Shading,
    shadows: bool,
}

impl Settings {
    fn of(scene: &Scene) -> Settings {
        Settings {
            mode: scene.render.mode,
            shading: scene.render.shading,
            shadows: scene.render.shadows,
        }
    }
}

/// What the renderer was built for; a change of any of it re-plans.
#[derive(Clone, Debug, PartialEq)]
struct Built {
    extent: (u32, u32),
    camera: scene::Camera,
    settings: Settings,
    generation: u64,
}

#[derive(Default)]
struct Buttons {
    left: bool,
    pan: bool,
}

struct Bench {
    frames: u32,
    wall_ms: Vec<f64>,
    gpu_ms: Vec<f64>,
}

/// The frame on screen, with what made it.
struct OnScreen {
    /// Read back from the renderer when a screenshot asks or before a re-plan that may replace
    /// the readback buffer holding it; `None`: still only in that buffer.
    frame: Option<Frame>,
    scene: Scene,
    time: f64,
}

struct App {
    options: ViewOptions,
    ctx: Arc<Context>,
    /// The last scene that loaded cleanly, with the command line's overrides.
    base: Scene,
    source: shot::SourceText,
    generation: u64,
    settings: Settings,
    orbit: Orbit,
    clock: Clock,
    player: Option<script::Player>,
    scripted: bool,
    bench: Option<Bench>,
    // Teardown order (see `teardown`): renderer, swapchain, surface, window.
    renderer: Option<Renderer>,
    built: Option<Built>,
    single_sample_note: bool,
    /// The (mode, scene generation) pairs whose plan jittered: they are planned at 1 sample.
    jittered: Vec<(Mode, u64)>,
    swapchain: Option<Swapchain>,
    created_for: (u32, u32),
    swapchain_dirty: bool,
    surface: Option<Surface>,
    window: Option<Arc<Window>>,
    last: Option<OnScreen>,
    watch: Option<watch::Watch>,
    tick: u64,
    started: Instant,
    last_render: Option<Instant>,
    cursor: Option<(f64, f64)>,
    buttons: Buttons,
    stats: String,
    /// Frames submitted, and how many of them while an earlier frame was still in flight.
    submitted: u64,
    overlapped: u64,
    /// The next collected frame is the first of a re-plan.
    first_after_replan: bool,
    /// The newest collected frame's timing.
    timing: Option<FrameTiming>,
    /// When the last frame was submitted: the frame time is the interval between submissions.
    last_submit: Option<Instant>,
    error: Option<Error>,
}

/// A streamed frame that ran past lavapipe's loop limit (the README's Limits) costs that frame,
/// not the session: the renderer splits its trace work further (fewer pixels per invocation,
/// then light groups), as `lampa render` does, and the frames after it are whole. Any other
/// error, or the limit with nothing left to split, ends the session.
fn recover_from_loop_limit(renderer: &mut Renderer, e: Error) -> Result<(), Error> {
    let Error::LoopLimit {
        time,
        items_per_lane,
        light_groups,
    } = e
    else {
        return Err(e);
    };
    if !renderer.split_trace_work()? {
        return Err(e);
    }
    log::warn!(
        "the frame at t = {time} s ran past lavapipe's loop limit at {items_per_lane} pixel(s) \
         per invocation, the lights in {light_groups} group(s), so it (and a frame in flight \
         after it) was shown with rays missing; the frames from now on take {} pixel(s) per \
         invocation, the lights in {} group(s)",
        renderer.trace_items_per_lane().unwrap_or(1),
        renderer.trace_light_groups().unwrap_or(1)
    );
    Ok(())
}

impl App {
    /// Collects the renderer's frames in flight, their timings into the title's numbers.
    fn flush_renderer(&mut self) -> Result<(), Error> {
        if let Some(renderer) = &mut self.renderer {
            match renderer.flush() {
                Ok(timings) => timings.into_iter().for_each(|t| self.collected(t)),
                Err(e) => recover_from_loop_limit(renderer, e)?,
            }
        }
        Ok(())
    }

    /// Takes a collected frame's timing: the title's GPU time and rays, and the benchmark's.
    fn collected(&mut self, timing: FrameTiming) {
        if std::mem::take(&mut self.first_after_replan) {
            // Lavapipe compiles a new pipeline's shaders at its first use.
            log::info!(
                "first frame after the re-plan: GPU {:.1} ms ({})",
                timing.gpu_ms,
                timing
                    .passes
                    .iter()
                    .map(|p| format!("{} {:.1}", p.name, p.gpu_ms))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        if let Some(bench) = &mut self.bench {
            bench.gpu_ms.push(timing.gpu_ms);
        }
        self.timing = Some(timing);
    }

    /// Collects the frames in flight and reads the frame on screen out of the renderer: for a
    /// screenshot, and before a re-plan that may replace the buffer holding it.
    fn keep_on_screen(&mut self) -> Result<(), Error> {
        self.flush_renderer()?;
        if let (Some(on), Some(renderer)) = (&mut self.last, &mut self.renderer) {
            if on.frame.is_none() {
                on.frame = renderer.latest_frame()?.cloned();
            }
        }
        Ok(())
    }

    fn teardown(&mut self) {
        self.renderer = None;
        self.swapchain = None;
        self.surface = None;
        self.window = None;
    }

    fn fail(&mut self, event_loop: &ActiveEventLoop, e: Error) {
        if self.error.is_none() {
            self.error = Some(e);
        }
        event_loop.exit();
    }

    fn open_window(&mut self, event_loop: &ActiveEventLoop) -> Result<(), Error> {
        let size = PhysicalSize::new(self.base.output.width, self.base.output.height);
        let attributes = Window::default_attributes()
            .with_title("lampa view")
            .with_inner_size(size);
        let window = event_loop
            .create_window(attributes)
            .map_err(|e| Error::Window(format!("cannot create the window: {e}")))?;
        let window = Arc::new(window);
        let handle_error = |e: raw_window_handle::HandleError| {
            Error::Window(format!("the window has no handle Vulkan can use: {e}"))
        };
        let display = window.display_handle().map_err(handle_error)?.as_raw();
        let raw = window.window_handle().map_err(handle_error)?.as_raw();
        let system = match display {
            raw_window_handle::RawDisplayHandle::Wayland(_) => "Wayland",
            raw_window_handle::RawDisplayHandle::Xlib(_)
            | raw_window_handle::RawDisplayHandle::Xcb(_) => "X11",
            _ => "another window system",
        };
        log::info!("window on {system}");
        self.surface = Some(Surface::new(&self.ctx, display, raw)?);
        self.window = Some(window);
        self.swapchain_dirty = true;
        Ok(())
    }

    /// The scene the renderer renders now: the loaded one with the view's size, camera and keys.
    fn viewed_scene(&self, extent: (u32, u32)) -> Scene {
        let mut s = self.base.clone();
        s.output.width = extent.0;
        s.output.height = extent.1;
        s.camera = self.orbit.camera.clone();
        s.render.mode = self.settings.mode;
        s.render.shading = self.settings.shading;
        s.render.shadows = self.settings.shadows;
        s
    }

    fn ensure_swapchain(&mut self, size: (u32, u32)) -> Result<(), Error> {
        let encoding = self.base.output.encoding;
        let stale = self
            .swapchain
            .as_ref()
            .is_none_or(|s| s.encoding != encoding);
        if !(stale || self.swapchain_dirty || size != self.created_for) {
            return Ok(());
        }
        // Nothing may use the old swapchain's images or semaphores while it is replaced: the
        // frames in flight are collected (their timings kept), then the device is idle.
        self.flush_renderer()?;
        let surface = self.surface.as_ref().expect("the window is open");
        self.ctx.wait_idle()?;
        let old = self.swapchain.take();
        let frames_in_flight = crate::plan::FRAME_SLOTS as usize;
        self.swapchain = Some(Swapchain::new(
            &self.ctx,
            surface,
            size,
            self.options.present,
            encoding,
            old,
            frames_in_flight,
        )?);
        self.created_for = size;
        self.swapchain_dirty = false;
        Ok(())
    }

    /// Re-plans the renderer if what it was built for changed. A failure on a reloaded scene is
    /// reported, and the last good scene comes back.
    fn ensure_renderer(&mut self, extent: (u32, u32)) -> Result<(), Error> {
        let wanted = Built {
            extent,
            camera: self.orbit.camera.clone(),
            settings: self.settings,
            generation: self.generation,
        };
        if self.built.as_ref() == Some(&wanted) && self.renderer.is_some() {
            return Ok(());
        }
        let mut scene = self.viewed_scene(extent);
        // Known to jitter (a re-plan of the same scene and mode, such as a camera drag): one
        // sample straight away rather than planning twice.
        let jitter_key = (self.settings.mode, self.generation);
        if self.jittered.contains(&jitter_key) {
            scene.output.samples = 1;
        }
        // A camera move keeps the frame on screen readable in the renderer (same size and
        // target: its readback buffer stays); any other change may replace that buffer, so the
        // frame is read out first.
        let camera_only = self.built.as_ref().is_some_and(|b| {
            (b.extent, b.settings, b.generation) == (extent, self.settings, self.generation)
        });
        if camera_only {
            self.flush_renderer()?;
        } else {
            self.keep_on_screen()?;
        }
        let started = Instant::now();
        self.build_renderer(scene.clone())?;
        let renderer = self.renderer.as_ref().expect("just built");
        if renderer.plan().sampling.jitter_passes > 1 {
            // The jittered passes are averaged on the host; the blit sees one of them. One
            // sample keeps the window, the screenshot and its scene file the same image.
            if !self.single_sample_note {
                log::warn!(
                    "{} samples in {:?} mode are {} jittered renders averaged on the host; the \
                     view renders 1 sample per pixel (screenshots and their scene files too)",
                    scene.output.samples,
                    mode_of(renderer),
                    renderer.plan().sampling.jitter_passes
                );
                self.single_sample_note = true;
            }
            self.jittered.push(jitter_key);
            scene.output.samples = 1;
            self.build_renderer(scene)?;
        }
        let renderer = self.renderer.as_ref().expect("just built");
        let b = renderer.build_report();
        log::info!(
            "re-planned for {}x{}, {:?}: {:.1} ms (plan {:.1} ms, BVH {:.1} ms of it; create \
             {:.1} ms; upload {:.1} ms; pipelines {:.1} ms); kept passes {:?}, built {:?}",
            extent.0,
            extent.1,
            mode_of(renderer),
            started.elapsed().as_secs_f64() * 1e3,
            b.plan_ms,
            b.bvh_build_ms.unwrap_or(0.0),
            b.allocate_ms,
            b.upload_ms,
            b.passes_ms,
            b.kept_passes,
            b.built_passes,
        );
        self.first_after_replan = true;
        self.built = Some(wanted);
        Ok(())
    }

    /// Re-plans the renderer for `scene`, keeping what the new plan leaves unchanged; the first
    /// time, builds it.
    fn build_renderer(&mut self, scene: Scene) -> Result<(), Error> {
        match &mut self.renderer {
            Some(renderer) => {
                renderer.replan(scene)?;
            }
            None => {
                let renderer = Renderer::with_options(self.ctx.clone(), scene, self.options.plan)?;
                self.renderer = Some(renderer);
            }
        }
        Ok(())
    }

    fn redraw(&mut self) -> Result<(), Error> {
        self.tick += 1;
        let Some(window) = self.window.clone() else {
            return Ok(());
        };
        let size = window.inner_size();
        // Minimised (or not yet mapped): nothing to show, nothing rendered.
        if size.width == 0 || size.height == 0 {
            return Ok(());
        }
        self.ensure_swapchain((size.width, size.height))?;
        let extent = {
            let s = self.swapchain.as_ref().expect("just made");
            (s.extent.width, s.extent.height)
        };
        if extent.0 == 0 || extent.1 == 0 {
            return Ok(());
        }
        if let Err(e) = self.ensure_renderer(extent) {
            if self.generation == 0 || !matches!(e, Error::Scene(_) | Error::Plan(_)) {
                return Err(e);
            }
            return Ok(());
        }
        // The slot's previous frame is waited for before its acquire semaphore is signalled
        // again: that frame's submission was the one waiting on it.
        let renderer = self.renderer.as_mut().expect("just built");
        let slot = renderer.next_slot();
        match renderer.reclaim() {
            Ok(Some(timing)) => self.collected(timing),
            Ok(None) => {}
            Err(e) => {
                // That frame is lost (it was presented with rays missing, as may the frame in
                // flight after it, which the error abandoned); the next redraw, which the event
                // loop asks for, submits anew.
                return recover_from_loop_limit(renderer, e);
            }
        }
        let Some(acquired) = self.swapchain.as_mut().expect("made").acquire(slot)? else {
            self.swapchain_dirty = true;
            return Ok(());
        };
        let now = Instant::now();
        let dt = if self.scripted || self.bench.is_some() {
            self.last_render.map_or(0.0, |_| self.clock.frame_seconds())
        } else {
            self.last_render
                .map_or(0.0, |t| now.duration_since(t).as_secs_f64())
        };
        self.last_render = Some(now);
        self.clock.advance(dt);
        let time = self.clock.time;
        let swapchain = self.swapchain.as_ref().expect("made");
        let mut blit = swapchain.blit(&acquired);
        let renderer = self.renderer.as_mut().expect("just built");
        if renderer.in_flight() > 0 {
            self.overlapped += 1;
        }
        let done = renderer.submit_frame(time, Some(&mut blit))?;
        // Presented without waiting: the present waits on the frame's semaphore on the GPU.
        if !swapchain.present(&acquired)? {
            self.swapchain_dirty = true;
        }
        let mode = mode_of(renderer);
        let scene = renderer.scene().clone();
        if let Some(timing) = done {
            self.collected(timing);
        }
        let submitted = Instant::now();
        // The frame time is the pace of submissions (two frames are in flight); the first
        // frame's is its own host time.
        let wall_ms = self.last_submit.map_or(now, |t| t).elapsed().as_secs_f64() * 1e3;
        self.last_submit = Some(submitted);
        self.submitted += 1;
        self.stats = title_stats(self.timing.as_ref(), wall_ms);
        window.set_title(&format!(
            "lampa view: {} | {mode:?} {:?}{} | t {:.2} s{}{} | {}",
            self.source
                .path
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            scene.render.shading,
            if scene.render.shadows { " shadows" } else { "" },
            time,
            if self.clock.paused { " (paused)" } else { "" },
            if self.clock.speed == 1.0 {
                String::new()
            } else {
                format!(" x{}", self.clock.speed)
            },
            self.stats
        ));
        if let Some(bench) = &mut self.bench {
            bench.wall_ms.push(wall_ms);
        }
        self.last = Some(OnScreen {
            frame: None,
            scene,
            time,
        });
        Ok(())
    }

    fn apply(&mut self, action: Action, event_loop: &ActiveEventLoop) -> Result<(), Error> {
        if self.clock.apply(action) {
            return Ok(());
        }
        match action {
            Action::ResetCamera => self.orbit.reset(),
            Action::CycleMode => {
                let current = self.renderer.as_ref().map_or(self.settings.mode, mode_of);
                self.settings.mode = controls::next_mode(current);
            }
            Action::ToggleShading => {
                self.settings.shading = controls::other_shading(self.settings.shading)
            }
            Action::ToggleShadows => self.settings.shadows = !self.settings.shadows,
            Action::Screenshot => {
                let ext = match self.options.screenshot_format {
                    ShotFormat::Png => "png",
                    ShotFormat::Exr => "exr",
                };
                self.screenshot(&shot::next_free_name(ext))?;
            }
            Action::Quit => event_loop.exit(),
            Action::TogglePause | Action::Step(_) | Action::Faster | Action::Slower => {}
        }
        Ok(())
    }

    fn screenshot(&mut self, path: &Path) -> Result<(), Error> {
        // The frame presented last: the frames in flight are collected, the newest read back.
        self.keep_on_screen()?;
        let Some((on, frame)) = self
            .last
            .as_ref()
            .and_then(|on| Some((on, on.frame.as_ref()?)))
        else {
            log::warn!("no frame on screen yet: no screenshot written");
            return Ok(());
        };
        let line = shot::write(path, frame, &on.scene, &self.source, on.time)?;
        println!("{line}");
        Ok(())
    }

    fn play(&mut self, event_loop: &ActiveEventLoop) -> Result<(), Error> {
        let seconds = self.started.elapsed().as_secs_f64();
        while let Some(command) = self
            .player
            .as_mut()
            .and_then(|p| p.next_due(self.tick, seconds))
        {
            match command {
                script::Command::Resize(w, h) => {
                    if let Some(window) = &self.window {
                        if w == 0 || h == 0 {
                            window.set_minimized(true);
                        } else {
                            window.set_minimized(false);
                            let _ = window.request_inner_size(PhysicalSize::new(w, h));
                        }
                    }
                }
                script::Command::Key(name) => {
                    if let Some(action) = controls::key_action(&name) {
                        self.apply(action, event_loop)?;
                    }
                }
                script::Command::Drag(button, dx, dy) => match button {
                    script::Button::Left => self.orbit.orbit(dx, dy),
                    script::Button::Right | script::Button::Middle => {
                        self.orbit.pan(dx, dy, self.created_for.1)
                    }
                },
                script::Command::Wheel(lines) => self.orbit.zoom(lines),
                script::Command::Screenshot(path) => self.screenshot(&path)?,
                script::Command::Quit => event_loop.exit(),
            }
        }
        Ok(())
    }

    /// Reloads the scene file; a bad edit is reported and ends nothing, a device error does.
    fn reload(&mut self) -> Result<(), Error> {
        let Some(path) = self.options.scene.clone() else {
            return Ok(());
        };
        match load(Some(&path), &*self.options.overrides) {
            Ok((scene, source)) => {
                // Keys pressed stay, unless the file's own render settings changed.
                if Settings::of(&scene) != Settings::of(&self.base) {
                    self.settings = Settings::of(&scene);
                }
                self.orbit.rebase(&scene.camera);
                self.clock
                    .retime(scene.animation.fps, scene.animation.duration);
                if let Some(watch) = &mut self.watch {
                    if let Err(e) = watch.follow(watch::scene_files(&path, &scene)) {
                        log::warn!("the watch on the scene's files failed: {e}");
                    }
                }
                // Planned now, so a scene that loads but cannot be planned is reported as a
                // bad edit too, and the last good one stays.
                self.keep_on_screen()?;
                let previous = (
                    std::mem::replace(&mut self.base, scene),
                    self.generation,
                    self.built.clone(),
                );
                self.generation += 1;
                let extent = previous.2.as_ref().map(|b| b.extent);
                let planned = match extent {
                    Some(extent) => self.ensure_renderer(extent),
                    None => Ok(()),
                };
                match planned {
                    Ok(()) => {
                        self.source = source;
                        eprintln!("lampa: reloaded {}", path.display());
                    }
                    Err(e) => {
                        (self.options.report)(e);
                        self.base = previous.0;
                        self.generation = previous.1;
                        // A failed re-plan left the renderer as it was, but its second try at
                        // one sample may have gone through: the next redraw plans the last
                        // good scene again (keeping what it can).
                        self.built = None;
                    }
                }
            }
            Err(e) => (self.options.report)(e),
        }
        Ok(())
    }
}

/// The mode the renderer's plan is in (`auto` resolved).
fn mode_of(renderer: &Renderer) -> Mode {
    let kinds: Vec<PassKind> = renderer.plan().passes.iter().map(|p| p.kind).collect();
    if kinds.contains(&PassKind::HybridTrace) || kinds.contains(&PassKind::GBuffer) {
        Mode::Hybrid
    } else if kinds.contains(&PassKind::Trace) {
        Mode::Raytrace
    } else {
        Mode::Raster
    }
}

/// Frame time and the newest collected frame's GPU time and traced rays per second, for the
/// title.
fn title_stats(t: Option<&FrameTiming>, wall_ms: f64) -> String {
    let Some(t) = t else {
        return format!("{wall_ms:.1} ms/frame");
    };
    let mut s = format!("{wall_ms:.1} ms/frame (GPU {:.1} ms)", t.gpu_ms);
    if let Some(rays) = &t.rays {
        let trace_ms: f64 = t
            .passes
            .iter()
            .filter(|p| p.name.contains("trace"))
            .map(|p| p.gpu_ms)
            .sum();
        if trace_ms > 0.0 {
            let total = (rays.primary + rays.secondary + rays.shadow) as f64;
            s.push_str(&format!(", {:.2} Mrays/s", total / (trace_ms * 1e-3) / 1e6));
        }
    }
    s
}

fn key_name(key: &Key) -> Option<String> {
    match key {
        Key::Character(c) => Some(c.to_string()),
        Key::Named(NamedKey::Space) => Some("space".into()),
        Key::Named(NamedKey::F12) => Some("f12".into()),
        Key::Named(NamedKey::Escape) => Some("escape".into()),
        _ => None,
    }
}

fn median_p90(values: &mut [f64]) -> (f64, f64) {
    values.sort_by(f64::total_cmp);
    let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.9))
}

impl ApplicationHandler for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.window.is_none() {
            if let Err(e) = self.open_window(event_loop) {
                self.fail(event_loop, e);
            }
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let result = match event {
            WindowEvent::CloseRequested => {
                event_loop.exit();
                Ok(())
            }
            WindowEvent::Resized(_) => {
                self.swapchain_dirty = true;
                Ok(())
            }
            WindowEvent::RedrawRequested => self.redraw(),
            WindowEvent::KeyboardInput { event, .. } if event.state == ElementState::Pressed => {
                match key_name(&event.logical_key).and_then(|n| controls::key_action(&n)) {
                    Some(action) => self.apply(action, event_loop),
                    None => Ok(()),
                }
            }
            WindowEvent::MouseInput { state, button, .. } => {
                let down = state == ElementState::Pressed;
                match button {
                    MouseButton::Left => self.buttons.left = down,
                    MouseButton::Right | MouseButton::Middle => self.buttons.pan = down,
                    _ => {}
                }
                Ok(())
            }
            WindowEvent::CursorMoved { position, .. } => {
                if let Some((x, y)) = self.cursor {
                    let (dx, dy) = (position.x - x, position.y - y);
                    if self.buttons.left {
                        self.orbit.orbit(dx, dy);
                    } else if self.buttons.pan {
                        self.orbit.pan(dx, dy, self.created_for.1);
                    }
                }
                self.cursor = Some((position.x, position.y));
                Ok(())
            }
            WindowEvent::MouseWheel { delta, .. } => {
                let lines = match delta {
                    MouseScrollDelta::LineDelta(_, y) => f64::from(y),
                    // A touchpad's pixels: about 50 to a line, as browsers take them.
                    MouseScrollDelta::PixelDelta(p) => p.y / 50.0,
                };
                self.orbit.zoom(lines);
                Ok(())
            }
            _ => Ok(()),
        };
        if let Err(e) = result {
            self.fail(event_loop, e);
        }
    }

    fn about_to_wait(&mut self, event_loop: &ActiveEventLoop) {
        if let Err(e) = (self.options.interrupted)() {
            self.fail(event_loop, e);
            return;
        }
        if self.watch.as_mut().is_some_and(|w| w.due()) {
            if let Err(e) = self.reload() {
                self.fail(event_loop, e);
                return;
            }
        }
        if let Err(e) = self.play(event_loop) {
            self.fail(event_loop, e);
            return;
        }
        if let Some(bench) = &mut self.bench {
            // Two warm-up frames: lavapipe compiles its shaders at the first draw.
            if bench.wall_ms.len() as u32 >= bench.frames + 2 {
                if let Err(e) = self.flush_renderer() {
                    self.fail(event_loop, e);
                    return;
                }
                let Some(bench) = &mut self.bench else {
                    return;
                };
                let mut wall = bench.wall_ms.split_off(2);
                let mut gpu = bench.gpu_ms.split_off(2);
                let (wall_median, wall_p90) = median_p90(&mut wall);
                let (gpu_median, _) = median_p90(&mut gpu);
                let (w, h) = self.created_for;
                let mode = self.renderer.as_ref().map_or(self.settings.mode, mode_of);
                println!(
                    "{} {mode:?} {w}x{h} on {}, present {:?}: {} frames, {:.2} fps, wall per \
                     frame median {wall_median:.1} ms (p90 {wall_p90:.1}), GPU median \
                     {gpu_median:.1} ms",
                    self.source.path.display(),
                    self.ctx.info().name,
                    self.options.present,
                    bench.frames,
                    1e3 / wall_median,
                );
                event_loop.exit();
                return;
            }
        }
        if let Some(window) = &self.window {
            window.request_redraw();
        }
    }
}
