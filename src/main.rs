//! The `lampa` command line (SPEC section 1). Errors are printed as one paragraph and mapped to
//! exit statuses: 0 success, 1 runtime failure, 2 usage or input error, 128 + the signal when
//! interrupted. No panic reaches a user.

mod cli;

use anyhow::Context as _;
use clap::{Args, Parser, Subcommand, ValueEnum};
use lampa::capture::{self, OutputKind};
use lampa::gpu::{self, Context, ContextOptions};
use lampa::scene::{self, Mode, Scene, Shading};
use lampa::{Error, Renderer};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use cli::output::{errln, outln};

#[derive(Parser)]
#[command(
    name = "lampa",
    version,
    about = "An explicit-Vulkan renderer for lighting work"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene (the built-in room when SCENE is omitted) to PNG, EXR or GIF.
    Render(RenderArgs),
    /// Parse and validate a scene, and print its render plan.
    Check {
        scene: PathBuf,
        /// Print the plan as one JSON object.
        #[arg(long)]
        json: bool,
        /// Debugging: the plan that leaves nothing out (see render --no-plan).
        #[arg(long)]
        no_plan: bool,
        /// The output the plan is for, as `render -o` takes it: its kind (.png, .gif or .exr)
        /// decides the colour target's format.
        #[arg(short, long, default_value = "lampa.png")]
        output: PathBuf,
    },
    /// Time the frames of an animation: wall time, GPU time per pass, encoding time.
    Bench(BenchArgs),
    /// Error against run time for a ladder of quality settings: report.csv, report.md, report.png.
    Report(ReportArgs),
    /// A live window on the same renderer: moving lights, mouse camera, keys, hot reload.
    View(ViewArgs),
    /// List the Vulkan devices, their drivers and key limits.
    Info {
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum OnOff {
    On,
    Off,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    Raster,
    Hybrid,
    Raytrace,
    Auto,
}

#[derive(Clone, Copy, ValueEnum)]
enum ShadingArg {
    Vertex,
    Pixel,
}

/// Options that override the scene file, shared by `render` and `bench`.
#[derive(Args, Default)]
struct Overrides {
    #[arg(long)]
    width: Option<u32>,
    #[arg(long)]
    height: Option<u32>,
    /// Anti-aliasing samples per pixel: 1, 2, 4 or 8.
    #[arg(long)]
    samples: Option<u32>,
    #[arg(long, value_enum)]
    mode: Option<ModeArg>,
    #[arg(long, value_enum)]
    shading: Option<ShadingArg>,
    #[arg(long)]
    max_depth: Option<u32>,
    #[arg(long, value_enum)]
    shadows: Option<OnOff>,
    /// A device index or a part of its name (see `lampa info`).
    #[arg(long)]
    device: Option<String>,
    /// Debugging: leave nothing out of the plan (auto builds hybrid's trace pass, BVH and
    /// G-buffer; every light, material and code path is kept). Same image, full cost.
    #[arg(long)]
    no_plan: bool,
    /// Measurement: each trace workgroup takes its own pixels, even on a device where the trace
    /// kernels take their work from a counter (lavapipe on Mesa 25). Same image, same rays.
    #[arg(long)]
    trace_work_per_group: bool,
    /// Measurement: the trace kernels keep their pixels' colours and store them after their
    /// loop, even on a device where each is stored as its items are done (all but lavapipe on
    /// Mesa 22.3). Same image, same rays.
    #[arg(long)]
    trace_store_after_loop: bool,
}

impl Overrides {
    fn plan_options(&self, output: lampa::plan::FrameOutput) -> lampa::plan::PlanOptions {
        lampa::plan::PlanOptions {
            keep_everything: self.no_plan,
            output,
            // bench counts in a run of its own (lampa::bench), view turns it on for its title.
            count_rays: false,
            trace_items_per_lane: None,
            light_groups: None,
            trace_work_per_group: self.trace_work_per_group,
            trace_store_after_loop: self.trace_store_after_loop,
        }
    }
}

#[derive(Args, Default)]
struct RenderArgs {
    /// The scene file (TOML) or a model file (.obj); omitted: the built-in default scene.
    scene: Option<PathBuf>,
    /// Output file: .png, .exr or .gif; with several frames and no .gif, it must contain
    /// `{frame}` or `{frame:04}`.
    #[arg(short, long, default_value = "lampa.png")]
    output: String,
    #[command(flatten)]
    overrides: Overrides,
    /// Seconds into the animation.
    #[arg(long, conflicts_with_all = ["frames", "all_frames"])]
    time: Option<f64>,
    /// Frame range A..B (end exclusive).
    #[arg(long, conflicts_with = "all_frames")]
    frames: Option<String>,
    /// Every frame of the animation.
    #[arg(long)]
    all_frames: bool,
    /// Print the render plan.
    #[arg(long)]
    explain: bool,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
    /// Frames whose output file exists are not rendered again (outputs are written whole, so an
    /// existing one is complete): resumes an interrupted sequence.
    #[arg(long)]
    skip_existing: bool,
}

#[derive(Args)]
struct ReportArgs {
    /// The scene file (TOML) or a model file (.obj).
    scene: PathBuf,
    /// The folder to write report.csv, report.md and report.png into (created if missing).
    #[arg(short, long, default_value = ".")]
    output: PathBuf,
    /// Frames timed per setting (after two warm-up frames).
    #[arg(long, default_value_t = 10)]
    frames: u32,
    /// The animation time rendered.
    #[arg(long, default_value_t = 0.0)]
    time: f64,
    /// The truth's rays per pixel along each axis (n x n, stratified).
    #[arg(long, default_value_t = 4)]
    truth_samples: u32,
    #[command(flatten)]
    overrides: Overrides,
    #[arg(long)]
    quiet: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum PresentArg {
    Fifo,
    Mailbox,
    Immediate,
}

#[derive(Clone, Copy, ValueEnum)]
enum ShotFormatArg {
    Png,
    Exr,
}

#[derive(Args)]
struct ViewArgs {
    /// The scene file (TOML) or a model file (.obj); omitted: the built-in default scene.
    scene: Option<PathBuf>,
    /// --width and --height size the window at first.
    #[command(flatten)]
    overrides: Overrides,
    /// How frames reach the display: fifo (vsync), mailbox or immediate.
    #[arg(long, value_enum, default_value = "fifo")]
    present: PresentArg,
    /// What F12 (or P) writes: png (encoded per the scene) or exr (linear float).
    #[arg(long, value_enum, default_value = "png")]
    screenshot_format: ShotFormatArg,
    /// Timed input to play, one event a line (`4 key M`, `8 screenshot a.png`, `9 quit`).
    #[arg(long)]
    script: Option<PathBuf>,
    /// Render this many frames (after two warm-up frames), print the frame rate, and end.
    #[arg(long)]
    bench_frames: Option<u32>,
}

#[derive(Args)]
struct BenchArgs {
    /// The scene file (TOML) or a model file (.obj); omitted: the built-in default scene.
    scene: Option<PathBuf>,
    /// Frames to time (after two warm-up frames, which are not counted).
    #[arg(long, default_value_t = 50)]
    frames: u32,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Read frames back but neither convert nor encode them: the frame loop alone, so the GPU
    /// times are not inflated by encoding on the same cores (`encode_ms` is then null).
    #[arg(long)]
    no_encode: bool,
    /// Time the frames only: skip the second run over them that counts the trace pass's rays
    /// (`rays` and `rays_per_second` are then null).
    #[arg(long)]
    no_rays: bool,
    #[command(flatten)]
    overrides: Overrides,
}

fn main() -> ExitCode {
    // First of all: it may start the process again (cli/heap.rs says why).
    cli::heap::on_huge_pages();
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    cli::interrupt::install();
    // One line in place of the default hook's message and backtrace (SPEC 1: no panic or backtrace
    // reaches a user); the place and the message stay, so a report can still be acted on.
    std::panic::set_hook(Box::new(|info| {
        let place = info
            .location()
            .map_or_else(String::new, |l| format!(" at {}:{}", l.file(), l.line()));
        let what = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        errln!(
            "lampa: internal error{place}: {what} (a bug in lampa; please report it with the scene)"
        );
    }));
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return argument_error(e),
    };
    let outcome = std::panic::catch_unwind(|| run(cli));
    match outcome {
        Ok(Ok(code)) => code,
        Ok(Err(e)) => {
            errln!("lampa: {}", cli::error_text(&e));
            ExitCode::from(exit_code(&e))
        }
        // The panic hook has already said what happened.
        Err(_) => ExitCode::from(1),
    }
}

/// clap's errors go to stderr (exit 2) as clap prints them; `--help` and `--version` go to
/// stdout, which may be full or closed: written as any output is, so `> /dev/full` exits 1.
fn argument_error(e: clap::Error) -> ExitCode {
    use std::io::IsTerminal as _;
    if e.use_stderr() || std::io::stdout().is_terminal() {
        e.exit()
    }
    match cli::output::print(&e.render().to_string()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(out) => {
            errln!("lampa: {out}");
            ExitCode::from(1)
        }
    }
}

/// 2 for bad input, 1 for everything else; read off lampa's own error where there is one.
fn exit_code(e: &anyhow::Error) -> u8 {
    e.chain()
        .find_map(|c| c.downcast_ref::<Error>())
        .map(|e| u8::try_from(e.exit_code()).unwrap_or(1))
        .or_else(|| {
            e.chain()
                .find_map(|c| c.downcast_ref::<scene::SceneError>())
                .map(|_| 2)
        })
        .unwrap_or(1)
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli
        .command
        .unwrap_or(Command::Render(RenderArgs::default_args()))
    {
        Command::Render(args) => render(args),
        Command::Bench(args) => bench(args),
        Command::Report(args) => report(args),
        Command::Check {
            scene,
            json,
            no_plan,
            output,
        } => check(&scene, json, no_plan, &output),
        Command::View(args) => view(args),
        Command::Info { json } => info(json),
    }
}

impl RenderArgs {
    fn default_args() -> Self {
        RenderArgs {
            output: "lampa.png".into(),
            ..Default::default()
        }
    }
}

fn load(path: Option<&Path>) -> Result<Scene, Error> {
    match path {
        Some(path) => Ok(scene::load_scene(path)?),
        None => Ok(scene::builtin::default_scene()?),
    }
}

/// Applies the command-line overrides, each checked as the scene file's key would be.
fn apply_overrides(scene: &mut Scene, args: &Overrides) -> Result<(), Error> {
    let usage = |m: String| Err(Error::Usage(m));
    if let Some(w) = args.width {
        if w == 0 {
            return usage("--width must be at least 1".into());
        }
        scene.output.width = w;
    }
    if let Some(h) = args.height {
        if h == 0 {
            return usage("--height must be at least 1".into());
        }
        scene.output.height = h;
    }
    if let Some(s) = args.samples {
        if ![1, 2, 4, 8].contains(&s) {
            return usage(format!("--samples {s}: allowed are 1, 2, 4 or 8"));
        }
        scene.output.samples = s;
    }
    if let Some(m) = args.mode {
        scene.render.mode = match m {
            ModeArg::Raster => Mode::Raster,
            ModeArg::Hybrid => Mode::Hybrid,
            ModeArg::Raytrace => Mode::Raytrace,
            ModeArg::Auto => Mode::Auto,
        };
    }
    if let Some(s) = args.shading {
        scene.render.shading = match s {
            ShadingArg::Vertex => Shading::Vertex,
            ShadingArg::Pixel => Shading::Pixel,
        };
    }
    if let Some(d) = args.max_depth {
        if d > 64 {
            return usage(format!("--max-depth {d}: allowed are 0 to 64"));
        }
        scene.render.max_depth = d;
    }
    if let Some(s) = args.shadows {
        scene.render.shadows = matches!(s, OnOff::On);
    }
    Ok(())
}

fn open_context(device: Option<String>) -> Result<Arc<Context>, Error> {
    cli::check_environment()?;
    let mut options = ContextOptions::from_env();
    options.device = device;
    Ok(Arc::new(Context::new(&options)?))
}

/// Runs `load` (the scene's files read and parsed, the command line checked) while the device
/// opens on a thread of its own: the Vulkan loader and drivers take 35-55 ms to start on lavapipe
/// here, and a large OBJ as long again to parse. `load`'s error comes first, as it would with
/// the two in turn (a bad scene is exit status 2 whatever the device); the device is then
/// dropped once open.
fn load_while_opening<T>(
    device: Option<String>,
    load: impl FnOnce() -> anyhow::Result<T>,
) -> anyhow::Result<(T, Arc<Context>)> {
    let fallback = device.clone();
    let opening = std::thread::Builder::new()
        .name("lampa-device".into())
        .spawn(move || open_context(device));
    let loaded = load();
    let opened = match opening {
        Ok(thread) => thread
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic)),
        // No thread to be had: in turn, then.
        Err(_) => {
            let loaded = loaded?;
            return Ok((loaded, open_context(fallback)?));
        }
    };
    let loaded = loaded?;
    Ok((loaded, opened?))
}

/// With LAMPA_VALIDATION=1 every message was printed as it came; any at all fails the run.
fn validation_verdict(ctx: &Context) -> ExitCode {
    let messages = ctx.validation_messages();
    if messages.is_empty() {
        ExitCode::SUCCESS
    } else {
        errln!(
            "lampa: {} validation message(s); failing the run",
            messages.len()
        );
        ExitCode::from(1)
    }
}

/// The exit status of a command stopped by a signal, after `line` says what was done: 128 + the
/// signal, unless validation found something (then 1, as for any run).
fn interrupted_verdict(ctx: &Context, signal: i32, line: &str) -> ExitCode {
    errln!("{line}");
    let verdict = validation_verdict(ctx);
    if verdict == ExitCode::SUCCESS {
        ExitCode::from(u8::try_from(128 + signal).unwrap_or(1))
    } else {
        verdict
    }
}

fn render(args: RenderArgs) -> anyhow::Result<ExitCode> {
    let ((prepared, kind, frames), ctx) =
        load_while_opening(args.overrides.device.clone(), || {
            let mut scene = load(args.scene.as_deref())?;
            apply_overrides(&mut scene, &args.overrides)?;
            let kind = capture::output_kind(Path::new(&args.output)).map_err(Error::from)?;
            let frames = cli::frames::Selection::new(
                &scene.animation,
                args.time,
                args.frames.as_deref(),
                args.all_frames,
                kind,
                &args.output,
            )?;
            if args.skip_existing && kind == OutputKind::Gif {
                let message = format!(
                    "--skip-existing: {} is one file holding every frame, so there are no frames \
                     to skip; write numbered frames (frames/room_{{frame:04}}.png) to render a \
                     sequence that can resume",
                    args.output
                );
                return Err(Error::Usage(message).into());
            }
            // A typo in the output folder fails now, not after a long render.
            frames.check_targets()?;
            let prepared =
                lampa::plan::Prepared::new(scene, args.overrides.plan_options(kind.into()))?;
            Ok((prepared, kind, frames))
        })?;
    let fps = prepared.scene().animation.fps;
    let encoding = prepared.scene().output.encoding;
    let mut renderer = Renderer::from_prepared(ctx.clone(), prepared)?;
    if args.explain {
        cli::output::eprint(&renderer.plan().describe());
    }
    let progress = progress_bar(frames.len() as usize, "frames", args.quiet);
    log::info!("rendering {} frame(s) to {}", frames.len(), args.output);
    let mut tally = cli::sequence::Tally::default();
    let gif = (kind == OutputKind::Gif).then(|| Path::new(&args.output));
    cli::interrupt::graceful(true);
    let result = match gif {
        Some(path) => cli::sequence::render_gif(
            &mut renderer,
            &frames,
            path,
            fps,
            encoding,
            &progress,
            &mut tally,
        ),
        None => cli::sequence::render_files(
            &mut renderer,
            &frames,
            encoding,
            args.skip_existing,
            &progress,
            &mut tally,
        ),
    };
    progress.finish_and_clear();
    drop(renderer);
    // A signal during the last frame or the teardown still counts: the user asked to stop.
    match result.and_then(|()| cli::interrupt::check()) {
        Ok(()) => Ok(validation_verdict(&ctx)),
        Err(Error::Interrupted { signal, name }) => {
            let line = cli::sequence::interrupted_line(
                name,
                gif,
                &tally,
                frames.len(),
                args.skip_existing,
            );
            Ok(interrupted_verdict(&ctx, signal, &line))
        }
        Err(e) => Err(e.into()),
    }
}

/// A bar on stderr for long work (`count` frames or settings); hidden for one, with `--quiet`, or
/// when stderr is not a terminal (indicatif draws nothing then).
fn progress_bar(count: usize, unit: &str, quiet: bool) -> indicatif::ProgressBar {
    if quiet || count < 2 {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(count as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
        "{{bar:40}} {{pos}}/{{len}} {unit}, {{per_sec}}, eta {{eta}}"
    )) {
        bar.set_style(style);
    }
    bar
}

fn bench(args: BenchArgs) -> anyhow::Result<ExitCode> {
    let (scene, ctx) = load_while_opening(args.overrides.device.clone(), || {
        let mut scene = load(args.scene.as_deref())?;
        apply_overrides(&mut scene, &args.overrides)?;
        Ok(scene)
    })?;
    let label = args
        .scene
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| "(built-in room)".into());
    let options = lampa::bench::BenchOptions {
        frames: args.frames,
        encode: !args.no_encode,
        count_rays: !args.no_rays,
        // Frames are timed as `render` captures them by default: to PNG.
        plan: args.overrides.plan_options(lampa::plan::FrameOutput::Png),
        ..Default::default()
    };
    cli::interrupt::graceful(true);
    log::info!("timing {} frame(s)", args.frames);
    let mut timed = 0u32;
    let outcome = lampa::bench::bench_with(&ctx, scene, &label, &options, || {
        cli::interrupt::check()?;
        timed += 1;
        Ok(())
    });
    let report = match outcome {
        Err(Error::Interrupted { signal, name }) => {
            // on_frame runs once per timed frame, then once per frame of the counting run.
            let line = if timed <= args.frames {
                format!(
                    "lampa: interrupted by {name} after {} of {} timed frames; no timings printed",
                    timed, args.frames
                )
            } else {
                format!(
                    "lampa: interrupted by {name} while counting the rays of {} timed frames; no \
                     timings printed",
                    args.frames
                )
            };
            return Ok(interrupted_verdict(&ctx, signal, &line));
        }
        other => other?,
    };
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        outln!(
            "{} on {} ({}): {}x{}, {} frames, {} triangles",
            report.scene,
            report.device,
            report.driver,
            report.width,
            report.height,
            report.frames,
            report.triangles
        )?;
        outln!("  setup (upload, pipelines): {:.1} ms", report.setup_ms)?;
        let rows = [
            ("wall per frame", Some(report.wall_ms)),
            ("GPU per frame", Some(report.gpu_ms_per_frame)),
            ("readback", Some(report.readback_ms)),
            ("PNG encoding", report.encode_ms),
        ];
        for (name, stats) in rows {
            if let Some(s) = stats {
                outln!(
                    "  {name:<16} median {:8.3} ms, p90 {:8.3} ms",
                    s.median,
                    s.p90
                )?;
            }
        }
        for pass in &report.passes {
            outln!(
                "    pass {:<10} median {:8.3} ms, p90 {:8.3} ms",
                pass.name,
                pass.gpu_ms.median,
                pass.gpu_ms.p90
            )?;
            if let (Some(r), Some(rays)) = (pass.rays_per_second, &report.rays) {
                outln!(
                    "         {:.2} Mrays/s, rays per frame: {} primary, {} secondary, {} shadow; \
                     {} pixels per invocation{}{}",
                    r / 1e6,
                    rays.primary,
                    rays.secondary,
                    rays.shadow,
                    report.trace_items_per_lane.unwrap_or(1),
                    match report.trace_light_groups.unwrap_or(1) {
                        1 => String::new(),
                        n => format!(", the lights in {n} groups"),
                    },
                    if report.trace_shared_work == Some(true) {
                        "; the subgroups take their work from a counter"
                    } else {
                        ""
                    }
                )?;
                // The ray tree level by level, so a traversal or pruning change shows as a count.
                let levels: Vec<String> = rays
                    .levels
                    .iter()
                    .enumerate()
                    .map(|(depth, l)| format!("{depth}: {} + {}", l.closest, l.shadow))
                    .collect();
                if !levels.is_empty() {
                    outln!(
                        "         by depth (closest + shadow): {}",
                        levels.join(", ")
                    )?;
                }
                // What the tree walks cost, per ray of each kind, and how many of a subgroup's
                // lanes their loops kept busy: a divergence or tree regression shows here.
                let walk = |w: &lampa::bench::WalkWorkStats, rays: f64| {
                    let share = |n: f64, slots: f64| {
                        if slots > 0.0 {
                            format!("{:.0}%", 100.0 * n / slots)
                        } else {
                            "-".into()
                        }
                    };
                    format!(
                        "{:.2} nodes and {:.2} primitives a ray, lanes busy {} and {}",
                        w.nodes / rays.max(1.0),
                        w.primitives / rays.max(1.0),
                        share(w.nodes, w.node_slots),
                        share(w.primitives, w.primitive_slots)
                    )
                };
                let w = &rays.walk;
                if w.closest.node_slots + w.shadow.node_slots > 0.0 {
                    outln!(
                        "         tree walks (node loop, primitive loop): closest {}; shadow {}",
                        walk(&w.closest, rays.primary + rays.secondary),
                        walk(&w.shadow, rays.shadow)
                    )?;
                }
            }
        }
        outln!(
            "  wall / (GPU + encoding) = {:.3} (frames overlap: 1 or less means no per-frame setup cost)",
            report.wall_over_gpu_plus_encode
        )?;
    }
    Ok(validation_verdict(&ctx))
}

fn report(args: ReportArgs) -> anyhow::Result<ExitCode> {
    if !args.time.is_finite() || args.frames == 0 || !(1..=16).contains(&args.truth_samples) {
        return Err(Error::Usage(
            "--time must be finite, --frames at least 1, --truth-samples 1 to 16".into(),
        )
        .into());
    }
    let mut scene = load(Some(&args.scene))?;
    apply_overrides(&mut scene, &args.overrides)?;
    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("cannot create the report folder {}", args.output.display()))?;
    capture::check_target(&args.output.join("report.md")).map_err(Error::from)?;
    let ctx = open_context(args.overrides.device.clone())?;
    let options = lampa::report::ReportOptions {
        frames: args.frames,
        time: args.time,
        truth_samples_per_axis: args.truth_samples,
    };
    let total = lampa::report::ladder(&scene).len();
    let progress = progress_bar(total, "settings", args.quiet);
    let ours = |name: &str| matches!(name, "report.csv" | "report.md" | "report.png");
    capture::remove_stale_temporaries(&args.output, ours);
    let mut settled = 0;
    let result = lampa::report::run(&ctx, &scene, &options, |done, _| {
        // From the first setting on, a device is at work: an interrupt waits for it.
        if done == 0 {
            cli::interrupt::graceful(true);
            log::info!("measuring {total} settings");
        }
        settled = done;
        progress.set_position(done as u64);
        cli::interrupt::check()
    });
    progress.finish_and_clear();
    let report = match result {
        Err(Error::Interrupted { signal, name }) => {
            let line = format!(
                "lampa: interrupted by {name} after {settled} of {total} settings; no report written"
            );
            return Ok(interrupted_verdict(&ctx, signal, &line));
        }
        result => result?,
    };
    report.write(&args.output)?;
    if !args.quiet {
        cli::output::print(&report.markdown())?;
    }
    Ok(validation_verdict(&ctx))
}

fn view(args: ViewArgs) -> anyhow::Result<ExitCode> {
    use lampa::view::{swapchain::PresentMode, ShotFormat, ViewOptions};
    cli::check_environment()?;
    if args.bench_frames == Some(0) {
        return Err(Error::Usage("--bench-frames must be at least 1".into()).into());
    }
    // The frames `render` makes for the screenshot's format, so a screenshot is what `render`
    // writes for its scene file (an 8-bit target where the plan allows one, for PNG).
    let plan = lampa::plan::PlanOptions {
        // The title shows the trace pass's rays per second.
        count_rays: true,
        ..args.overrides.plan_options(match args.screenshot_format {
            ShotFormatArg::Png => lampa::plan::FrameOutput::Png,
            ShotFormatArg::Exr => lampa::plan::FrameOutput::Exr,
        })
    };
    let device = args.overrides.device.clone();
    let overrides = args.overrides;
    let options = ViewOptions {
        scene: args.scene,
        overrides: Box::new(move |scene| apply_overrides(scene, &overrides)),
        plan,
        present: match args.present {
            PresentArg::Fifo => PresentMode::Fifo,
            PresentArg::Mailbox => PresentMode::Mailbox,
            PresentArg::Immediate => PresentMode::Immediate,
        },
        screenshot_format: match args.screenshot_format {
            ShotFormatArg::Png => ShotFormat::Png,
            ShotFormatArg::Exr => ShotFormat::Exr,
        },
        script: args.script,
        bench_frames: args.bench_frames,
        device,
        validation: gpu::context::validation_requested(),
        interrupted: Box::new(cli::interrupt::check),
        report: Box::new(|e| errln!("lampa: {}", cli::error_text(&anyhow::Error::from(e)))),
    };
    // Between frames a signal ends the session cleanly: the GPU drained, the window closed.
    cli::interrupt::graceful(true);
    match lampa::view::run(options) {
        Ok(ctx) => Ok(validation_verdict(&ctx)),
        Err(Error::Interrupted { signal, name }) => {
            errln!("lampa: interrupted by {name}; the view closed");
            Ok(ExitCode::from(u8::try_from(128 + signal).unwrap_or(1)))
        }
        Err(e) => Err(e.into()),
    }
}

fn check(path: &Path, json: bool, no_plan: bool, output: &Path) -> anyhow::Result<ExitCode> {
    let kind = capture::output_kind(output).map_err(Error::from)?;
    let scene = load(Some(path))?;
    let world = scene::tessellate::build_world(&scene);
    let options = lampa::plan::PlanOptions {
        keep_everything: no_plan,
        output: kind.into(),
        count_rays: false,
        trace_items_per_lane: None,
        light_groups: None,
        trace_work_per_group: false,
        trace_store_after_loop: false,
    };
    let plan = lampa::plan::plan_with(
        &scene,
        &lampa::plan::DeviceCaps::unlimited(),
        &world,
        options,
    )
    .map_err(Error::from)?;
    if json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&plan).context("serialising the plan")?
        )?;
    } else {
        cli::output::print(&plan.describe())?;
        outln!(
            "memory estimate: {:.1} MiB",
            plan.memory_bytes() as f64 / (1 << 20) as f64
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

fn info(json: bool) -> anyhow::Result<ExitCode> {
    cli::check_environment()?;
    let devices = gpu::context::list_devices().map_err(Error::from)?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&devices)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    if devices.is_empty() {
        return Err(Error::from(gpu::GpuError::NoDevice).into());
    }
    for d in &devices {
        outln!("device {}: {} ({})", d.index, d.name, d.kind)?;
        outln!(
            "  Vulkan {}, driver {} {}",
            d.api_version,
            d.driver,
            d.driver_info
        )?;
        outln!(
            "  max image {0}x{0}, samples {1:?}, storage buffer range {2} bytes, push constants {3} bytes",
            d.max_image_dimension_2d, d.max_color_samples, d.max_storage_buffer_range, d.max_push_constants_size
        )?;
        outln!(
            "  device-local memory {:.1} GiB, timestamp period {} ns{}",
            d.device_local_memory_bytes as f64 / (1u64 << 30) as f64,
            d.timestamp_period_ns,
            if d.suitable {
                ""
            } else {
                " (unsuitable: lacks Vulkan 1.3 or features lampa needs)"
            }
        )?;
    }
    Ok(ExitCode::SUCCESS)
}
