//! # lampa
//!
//! A renderer for lighting work, written directly on `ash` (explicit Vulkan 1.3). It renders
//! scenes lit by moving point, spot and directional lights with the OpenGL light model
//! (Phong-Blinn: ambient, Lambert diffuse, Blinn specular, emission, attenuation, spot cone,
//! two-sided lighting, local viewer), shaded per vertex (Gouraud, as OpenGL 1.x) or per pixel, and
//! captures frames headless to PNG, EXR or GIF. It runs on Mesa's lavapipe (CPU) as on real GPUs.
//!
//! The library is what the `lampa` command line uses, and what a frame-capture test of your own
//! needs: load a [`Scene`], open a [`gpu::Context`], render with a [`Renderer`], and hold the
//! [`Frame`] to a golden image with [`compare`], or to the double-precision CPU oracle in
//! [`reference`](mod@reference).
//!
//! ```no_run
//! use std::sync::Arc;
//! let scene = lampa::scene::load_scene("assets/scenes/materials.toml".as_ref())?;
//! let ctx = Arc::new(lampa::gpu::Context::new(&lampa::gpu::ContextOptions::from_env())?);
//! let mut renderer = lampa::Renderer::new(ctx, scene)?;
//! let frame = renderer.render(0.0)?;
//! lampa::capture::write_png("out.png".as_ref(), &frame, lampa::scene::Encoding::Srgb)?;
//! # Ok::<(), lampa::Error>(())
//! ```
//!
//! The data flows one way: scene file -> [`Scene`] (validated, every error located) -> [`plan::Plan`]
//! (passes, specialisation constants, buffers, and what was left out) -> GPU resources, uploaded
//! once -> per frame, only the light buffer is written -> readback -> encoders.
#![warn(missing_docs)]

pub mod bench;
pub mod bvh;
pub mod capture;
pub mod compare;
pub mod frame;
#[doc(hidden)]
pub mod fuzzing;
pub mod golden;
pub mod gpu;
pub mod passes;
pub mod plan;
pub mod reference;
pub mod renderer;
pub mod report;
pub mod scene;
pub mod shaders;
pub mod view;

pub use compare::{CompareError, Comparison, Metric};
pub use frame::Frame;
pub use glam;
pub use golden::{Bless, Golden, GoldenError, GoldenOutcome};
pub use gpu::{Context, ContextOptions};
pub use renderer::{BuildReport, FrameTiming, PassTiming, Renderer};
pub use scene::Scene;
pub use scene::{
    Animation, Camera, Encoding, Fresnel, Geometry, Interpolation, Light, LightKind, LightModel,
    Material, Mode, Motion, Object, Output, PosedLight, RenderSettings, SceneError, Shading,
    Transform, TriangleMesh,
};

/// Everything that can stop lampa, sorted by whose fault it is: [`Error::exit_code`] is 2 for bad
/// input or usage, 1 for runtime failures (device, memory, I/O), 128 + the signal when the user
/// interrupted it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A scene file, or a scene built in code, with a bad value (exit status 2).
    #[error(transparent)]
    Scene(#[from] scene::SceneError),
    /// The scene cannot be planned for the device.
    #[error(transparent)]
    Plan(#[from] plan::PlanError),
    /// The Vulkan device failed or lacks what lampa needs (exit status 1).
    #[error(transparent)]
    Gpu(#[from] gpu::GpuError),
    /// Writing or encoding an image failed.
    #[error(transparent)]
    Capture(#[from] capture::CaptureError),
    /// A comparison failed or could not be made.
    #[error(transparent)]
    Compare(#[from] compare::CompareError),
    /// A golden-image check failed.
    #[error(transparent)]
    Golden(#[from] golden::GoldenError),
    /// A command-line value that is not allowed.
    #[error("{0}")]
    Usage(String),
    /// The user asked lampa to stop (SIGINT, SIGTERM or SIGHUP, numbered `signal`): a frame sink
    /// returns it to end [`Renderer::render_sequence`] early, which then drains the GPU.
    #[error("interrupted by {name}")]
    Interrupted {
        /// The signal's number (2 for SIGINT), from which the exit status 128 + `signal` follows.
        signal: i32,
        /// The signal's name, as the message shows it.
        name: &'static str,
    },
    /// A frame-sized host buffer could not be allocated.
    #[error(transparent)]
    HostMemory(#[from] frame::HostMemoryError),
    /// `lampa view`: no window could be opened (no display, or the window system refused).
    #[error("{0}")]
    Window(String),
    /// lavapipe's loop limiter cut the trace pass of the frame at `time` short, so the frame
    /// would have had rays missing (trace.glsl's `trace_loop_check`; the README's Limits): exit
    /// status 1, and the frame is not delivered.
    #[error(
        "the frame at t = {time} s needs more loop turns than lavapipe allows an invocation batch \
         (llvmpipe's LP_MAX_TGSI_LOOP_ITERATIONS, 65,535), so its trace pass would have lost rays \
         ({items_per_lane} pixel(s) per invocation, the lights in {light_groups} group(s)); \
         lower render.max_depth, raise render.min_weight, or render on another Vulkan driver"
    )]
    LoopLimit {
        /// The frame's time, seconds.
        time: f64,
        /// The pixels each invocation of the trace kernel took.
        items_per_lane: u32,
        /// The dispatches its lights were shared out among
        /// ([`plan::PlanOptions::light_groups`]).
        light_groups: u32,
    },
}

impl Error {
    /// The process exit status this error calls for: 2 for bad input or usage, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            // The shell's convention for a process ended by a signal: 130 for SIGINT, 143 for
            // SIGTERM, 129 for SIGHUP.
            Error::Interrupted { signal, .. } => 128 + signal,
            Error::Plan(e) => e.exit_code(),
            Error::Scene(_) | Error::Usage(_) => 2,
            Error::Capture(e) if e.is_usage() => 2,
            Error::Gpu(_)
            | Error::Capture(_)
            | Error::HostMemory(_)
            | Error::Compare(_)
            | Error::Golden(_)
            | Error::Window(_)
            | Error::LoopLimit { .. } => 1,
        }
    }
}
