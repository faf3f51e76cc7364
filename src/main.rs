//! The `lampa` command line (SPEC section 1). Errors are printed as one paragraph and mapped to
//! exit statuses: 0 success, 1 runtime failure, 2 usage or input error. No panic reaches a user.

use anyhow::Context as _;
use clap::{Args, Parser, Subcommand, ValueEnum};
use lampa::capture::{self, OutputKind};
use lampa::gpu::{self, Context, ContextOptions};
use lampa::scene::{self, Mode, Scene, Shading};
use lampa::{Error, Renderer};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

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
    },
    /// Time the frames of an animation: wall time, GPU time per pass, encoding time.
    Bench(BenchArgs),
    /// Error against run time for a ladder of quality settings: report.csv, report.md, report.png.
    Report(ReportArgs),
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
}

#[derive(Args, Default)]
struct RenderArgs {
    /// The scene file (TOML); omitted: the built-in default scene.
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
}

#[derive(Args)]
struct ReportArgs {
    /// The scene file (TOML).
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

#[derive(Args)]
struct BenchArgs {
    /// The scene file (TOML); omitted: the built-in default scene.
    scene: Option<PathBuf>,
    /// Frames to time (after two warm-up frames, which are not counted).
    #[arg(long, default_value_t = 50)]
    frames: u32,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Read frames back but do not encode them: the render loop alone.
    #[arg(long)]
    no_encode: bool,
    #[command(flatten)]
    overrides: Overrides,
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    let cli = Cli::parse();
    let outcome = std::panic::catch_unwind(|| run(cli));
    match outcome {
        Ok(Ok(code)) => code,
        Ok(Err(e)) => {
            eprintln!("lampa: {e:#}");
            ExitCode::from(exit_code(&e))
        }
        Err(_) => {
            eprintln!("lampa: internal error (a bug in lampa; please report it with the scene)");
            ExitCode::from(1)
        }
    }
}

/// 2 for bad input, 1 for everything else; read off lampa's own error where there is one.
fn exit_code(e: &anyhow::Error) -> u8 {
    e.chain()
        .find_map(|c| c.downcast_ref::<Error>())
        .map(|e| e.exit_code() as u8)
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
        Command::Check { scene, json } => check(&scene, json),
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

/// The frame indices (and times) the arguments ask for.
fn requested_frames(
    scene: &Scene,
    args: &RenderArgs,
    kind: OutputKind,
) -> Result<Vec<(u32, f64)>, Error> {
    let anim = &scene.animation;
    let count = anim.frame_count();
    if let Some(t) = args.time {
        if !t.is_finite() {
            return Err(Error::Usage(format!(
                "--time {t}: must be a finite number of seconds"
            )));
        }
        return Ok(vec![((t * anim.fps).round().max(0.0) as u32, t)]);
    }
    let range = if let Some(spec) = &args.frames {
        let parsed = spec.split_once("..").and_then(|(a, b)| {
            Some((a.trim().parse::<u32>().ok()?, b.trim().parse::<u32>().ok()?))
        });
        match parsed {
            Some((a, b)) if a < b => a..b,
            _ => {
                return Err(Error::Usage(format!(
                    "--frames {spec}: expected A..B with A < B, frame numbers from 0 (end \
                     exclusive; the animation has {count} frames, 0..{count})"
                )))
            }
        }
    } else if args.all_frames || kind == OutputKind::Gif {
        0..count
    } else {
        0..1
    };
    Ok(range.map(|k| (k, anim.frame_time(k))).collect())
}

fn open_context(device: Option<String>) -> Result<Arc<Context>, Error> {
    let mut options = ContextOptions::from_env();
    options.device = device;
    Ok(Arc::new(Context::new(&options)?))
}

/// With LAMPA_VALIDATION=1 every message was printed as it came; any at all fails the run.
fn validation_verdict(ctx: &Context) -> ExitCode {
    let messages = ctx.validation_messages();
    if messages.is_empty() {
        ExitCode::SUCCESS
    } else {
        eprintln!(
            "lampa: {} validation message(s); failing the run",
            messages.len()
        );
        ExitCode::from(1)
    }
}

fn render(args: RenderArgs) -> anyhow::Result<ExitCode> {
    let mut scene = load(args.scene.as_deref())?;
    apply_overrides(&mut scene, &args.overrides)?;
    let kind = capture::output_kind(Path::new(&args.output)).map_err(Error::from)?;
    let frames = requested_frames(&scene, &args, kind)?;
    let several = frames.len() > 1;
    if several && kind != OutputKind::Gif && !capture::has_frame_placeholder(&args.output) {
        return Err(Error::Usage(format!(
            "{} frames asked for, but OUT `{}` has no `{{frame}}` placeholder to number them \
             (e.g. frames/room_{{frame:04}}.png), and is not a .gif",
            frames.len(),
            args.output
        ))
        .into());
    }
    // A typo in the output folder fails now, not after a long render.
    let first_out = match frames.first() {
        Some((k, _)) if several || capture::has_frame_placeholder(&args.output) => {
            capture::frame_path(&args.output, *k).map_err(Error::from)?
        }
        _ => PathBuf::from(&args.output),
    };
    capture::check_target(&first_out).map_err(Error::from)?;
    let ctx = open_context(args.overrides.device.clone())?;
    let fps = scene.animation.fps;
    let encoding = scene.output.encoding;
    let mut renderer = Renderer::new(ctx.clone(), scene)?;
    if args.explain {
        eprint!("{}", renderer.plan().describe());
    }
    let times: Vec<f64> = frames.iter().map(|f| f.1).collect();
    let progress = progress_bar(times.len(), "frames", args.quiet);
    match kind {
        OutputKind::Gif => {
            let (w, h) = (
                renderer.scene().output.width,
                renderer.scene().output.height,
            );
            let mut gif = capture::GifWriter::create_with_fps(Path::new(&args.output), w, h, fps)
                .map_err(Error::from)?;
            renderer.render_sequence(&times, |_, frame| {
                gif.add_frame(&frame, encoding)?;
                progress.inc(1);
                Ok(())
            })?;
            gif.finish().map_err(Error::from)?;
        }
        _ => {
            renderer.render_sequence(&times, |i, frame| {
                let path = if several || capture::has_frame_placeholder(&args.output) {
                    capture::frame_path(&args.output, frames[i].0)?
                } else {
                    PathBuf::from(&args.output)
                };
                capture::write_image(&path, &frame, encoding)?;
                progress.inc(1);
                Ok(())
            })?;
        }
    }
    progress.finish_and_clear();
    drop(renderer);
    Ok(validation_verdict(&ctx))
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
    let mut scene = load(args.scene.as_deref())?;
    apply_overrides(&mut scene, &args.overrides)?;
    let ctx = open_context(args.overrides.device.clone())?;
    let label = args
        .scene
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| "(built-in room)".into());
    let options = lampa::bench::BenchOptions {
        frames: args.frames,
        encode: !args.no_encode,
        ..Default::default()
    };
    let report = lampa::bench::bench(&ctx, scene, &label, &options)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} on {}: {}x{}, {} frames, {} triangles",
            report.scene,
            report.device,
            report.width,
            report.height,
            report.frames,
            report.triangles
        );
        println!("  setup (upload, pipelines): {:.1} ms", report.setup_ms);
        let rows = [
            ("wall per frame", Some(report.wall_ms)),
            ("GPU per frame", Some(report.gpu_ms_per_frame)),
            ("readback", Some(report.readback_ms)),
            ("PNG encoding", report.encode_ms),
        ];
        for (name, stats) in rows {
            if let Some(s) = stats {
                println!(
                    "  {name:<16} median {:8.3} ms, p90 {:8.3} ms",
                    s.median, s.p90
                );
            }
        }
        for pass in &report.passes {
            println!(
                "    pass {:<10} median {:8.3} ms, p90 {:8.3} ms",
                pass.name, pass.gpu_ms.median, pass.gpu_ms.p90
            );
        }
        println!(
            "  wall / (GPU + encoding) = {:.3} (frames overlap: 1 or less means no per-frame setup cost)",
            report.wall_over_gpu_plus_encode
        );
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
    let report = lampa::report::run(&ctx, &scene, &options, |done, _| {
        progress.set_position(done as u64)
    })?;
    progress.finish_and_clear();
    report.write(&args.output)?;
    if !args.quiet {
        print!("{}", report.markdown());
    }
    Ok(validation_verdict(&ctx))
}

fn check(path: &Path, json: bool) -> anyhow::Result<ExitCode> {
    let scene = load(Some(path))?;
    let world = scene::tessellate::build_world(&scene);
    let plan = lampa::plan::plan(&scene, &lampa::plan::DeviceCaps::unlimited(), &world)
        .map_err(Error::from)?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&plan).context("serialising the plan")?
        );
    } else {
        print!("{}", plan.describe());
        println!(
            "memory estimate: {:.1} MiB",
            plan.memory_bytes() as f64 / (1 << 20) as f64
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn info(json: bool) -> anyhow::Result<ExitCode> {
    let devices = gpu::context::list_devices().map_err(Error::from)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&devices)?);
        return Ok(ExitCode::SUCCESS);
    }
    if devices.is_empty() {
        return Err(Error::from(gpu::GpuError::NoDevice).into());
    }
    for d in &devices {
        println!("device {}: {} ({})", d.index, d.name, d.kind);
        println!(
            "  Vulkan {}, driver {} {}",
            d.api_version, d.driver, d.driver_info
        );
        println!(
            "  max image {0}x{0}, samples {1:?}, storage buffer range {2} bytes, push constants {3} bytes",
            d.max_image_dimension_2d, d.max_color_samples, d.max_storage_buffer_range, d.max_push_constants_size
        );
        println!(
            "  device-local memory {:.1} GiB, timestamp period {} ns{}",
            d.device_local_memory_bytes as f64 / (1u64 << 30) as f64,
            d.timestamp_period_ns,
            if d.suitable {
                ""
            } else {
                " (unsuitable: lacks Vulkan 1.3 features lampa needs)"
            }
        );
    }
    Ok(ExitCode::SUCCESS)
}
