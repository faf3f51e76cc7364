//! lampa beside Mesa's fixed-function OpenGL on the same rasteriser (lavapipe and llvmpipe are
//! both gallium's llvmpipe): the same triangles, lights, camera and size
//! (tests/bench/eight_lights.toml: 8 lights, ~41k triangles, 1280x720), timed in one process in
//! short turns (R rounds of N frames of each), so that both see the same machine load.
//!
//! ```text
//! cargo bench --bench versus_opengl [-- --frames N --rounds R --shading vertex|pixel --samples 1|4
//!     --target float|8-bit --gl-cull]
//! ```
//!
//! lampa's plan culls the back faces of closed spheres wholly beyond the near plane (the scene's
//! four spheres here), which the depth test would reject anyway, and leaves those that face away
//! beyond doubt out of its index buffer; GL draws every triangle, as the OpenGL 1.x program it
//! stands for would. `--gl-cull` has GL draw the same triangles with the same culling, for the
//! ratio with that work taken out of both sides.
//!
//! For vertex and pixel shading at 1 and 4 samples it prints, in milliseconds per frame (medians):
//!
//! - GL: a display list replayed into an RGBA8 framebuffer (MSAA resolved by a blit) and read back
//!   with glReadPixels, which waits for the frame: OpenGL's whole frame.
//! - raster, raster + copy: lampa's GPU time (timestamps) for the raster pass, and with its
//!   readback copy, from the frame loop with readback but no conversion or encoding (`bench
//!   --no-encode`'s loop).
//! - frame: lampa's wall time per frame in that loop; PNG: per frame when each is also encoded
//!   to PNG, as `lampa render` and `lampa bench` capture frames.
//!
//! each for lampa's two colour targets side by side: RGBA32F (the library's default, and every
//! output's before issue 10) and the 8-bit target the plan picks for a PNG (frames packed to RGB8
//! from the readback, no float round trip);
//!
//! and the ratios to GL's frame time (below 1: lampa is faster), and the CPU time per frame of
//! both (all threads), which shows the work even while other processes load the machine. OpenGL 1.x has no per-pixel
//! lighting, so pixel shading is set beside GL's Gouraud frame: the ratio is what lighting every
//! fragment costs over the fixed-function frame. Before timing, lampa's vertex-shaded frame is
//! checked against GL's, so both sides are known to draw the same picture.
//!
//! Needs Mesa's EGL and DRI drivers, as the OpenGL comparison test does.

#[allow(dead_code)]
#[path = "../it/gl/mod.rs"]
mod gl;

use lampa::gpu::{Context, ContextOptions};
use lampa::plan::{FrameOutput, PlanOptions};
use lampa::scene::{self, Shading};
use lampa::{capture, Renderer, Scene};
use std::sync::Arc;
use std::time::Instant;

struct Options {
    frames: usize,
    rounds: usize,
    /// Only this shading (`vertex` or `pixel`), only this sample count; all when `None`.
    shading: Option<String>,
    samples: Option<u32>,
    /// Only this colour target (`float` or `8-bit`); both when `None`.
    target: Option<String>,
    /// GL culls the back faces lampa's plan culls (`--gl-cull`); by default it draws them all,
    /// as the OpenGL 1.x program it stands for, which knows nothing of closed surfaces, would.
    gl_cull: bool,
}

fn options() -> Result<Options, String> {
    let mut o = Options {
        frames: 8,
        rounds: 8,
        shading: None,
        samples: None,
        target: None,
        gl_cull: false,
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut number = |name: &str| {
            args.next()
                .and_then(|v| v.parse::<usize>().ok())
                .filter(|&v| v >= 2)
                .ok_or_else(|| format!("{name} takes a whole number of at least 2"))
        };
        match arg.as_str() {
            "--frames" => o.frames = number("--frames")?,
            "--rounds" => o.rounds = number("--rounds")?,
            "--shading" => o.shading = args.next(),
            "--samples" => o.samples = args.next().and_then(|v| v.parse().ok()),
            "--target" => o.target = args.next(),
            "--gl-cull" => o.gl_cull = true,
            // cargo bench passes --bench; other harness flags mean nothing here.
            _ => {}
        }
    }
    Ok(o)
}

fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

/// Gaps between consecutive arrivals: the steady-state time per frame of a pipelined loop (the
/// first frame, which fills the pipeline, is not counted).
fn gaps(arrivals: &[f64]) -> Vec<f64> {
    arrivals.windows(2).map(|w| w[1] - w[0]).collect()
}

fn png(rgb: &[u8], width: u32, height: u32) -> Vec<u8> {
    capture::encode_png_rgb8(width, height, rgb).expect("PNG encoding")
}

/// CPU time this process has used (all threads: lavapipe's and llvmpipe's rasteriser threads
/// included), in milliseconds, from /proc/self/stat (utime + stime, in USER_HZ = 100 ticks).
/// Summed over a turn of several frames it shows the work a frame costs even while other
/// processes load the machine, which wall and GPU times do not.
fn cpu_ms() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // The fields after the command name, which is in parentheses and may hold spaces.
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map_or("", |(_, rest)| rest)
        .split_whitespace()
        .collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok());
    // utime and stime are fields 14 and 15 of stat(5); 12 and 13 after the name.
    match (ticks(11), ticks(12)) {
        (Some(user), Some(system)) => (user + system) * 10.0,
        _ => f64::NAN,
    }
}

#[derive(Default)]
struct Samples {
    /// CPU milliseconds per frame, one entry per turn.
    gl_cpu: Vec<f64>,
    cpu: Vec<f64>,
    gl: Vec<f64>,
    gl_png: Vec<f64>,
    raster: Vec<f64>,
    raster_copy: Vec<f64>,
    frame: Vec<f64>,
    png: Vec<f64>,
}

/// Mean absolute difference in 8-bit steps, and the share of channels more than 2 steps apart.
fn difference(a: &[u8], b: &[u8]) -> (f64, f64) {
    let sum: u64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| u64::from(x.abs_diff(*y)))
        .sum();
    let far = a.iter().zip(b).filter(|(x, y)| x.abs_diff(**y) > 2).count();
    (sum as f64 / a.len() as f64, far as f64 / a.len() as f64)
}

fn run(
    ctx: &Arc<Context>,
    gl: &gl::Gl,
    base: &Scene,
    (shading, samples): (Shading, u32),
    output: FrameOutput,
    o: &Options,
) -> Result<Samples, String> {
    let mut scene = base.clone();
    scene.render.shading = shading;
    scene.output.samples = samples;
    let (width, height) = (scene.output.width, scene.output.height);
    let encoding = scene.output.encoding;
    let world = scene::tessellate::build_world(&scene);
    let lights: Vec<_> = scene
        .lights
        .iter()
        .map(|l| scene::animation::pose(l, 0.0))
        .collect();
    let options = PlanOptions {
        output,
        ..Default::default()
    };
    let mut renderer =
        Renderer::with_options(ctx.clone(), scene.clone(), options).map_err(|e| e.to_string())?;
    let gl_culled = if o.gl_cull {
        renderer.plan().culled_objects.clone()
    } else {
        Vec::new()
    };
    let gl_frame = gl::scene::gl_frame_culling(&scene, &world, &lights, &gl_culled);
    let replay = gl.replay(&gl_frame, samples)?;
    let mut rgba = vec![0u8; width as usize * height as usize * 4];
    let format = renderer.plan().target.format;
    let times = vec![0.0; o.frames];

    // Warm-up (lavapipe compiles shaders at the first draw), and the check that both draw the
    // same picture.
    for _ in 0..3 {
        replay.frame(&mut rgba)?;
    }
    renderer
        .render_each(&times[..3], |_, _| Ok(()))
        .map_err(|e| e.to_string())?;
    if shading == Shading::Vertex {
        let frame = renderer.render(0.0).map_err(|e| e.to_string())?;
        let ours = capture::encode_rgb8(&frame, encoding);
        let (mean, far) = difference(&ours, &gl::top_down_rgb(&rgba, width));
        eprintln!(
            "  vertex, {samples} sample(s), {format:?} target: lampa against GL: mean {mean:.4} \
             steps, {:.3}% of channels more than 2 steps apart (silhouettes)",
            far * 100.0
        );
        // Silhouettes and MSAA resolves differ a little; a wrong light or camera is far more.
        if mean > 0.25 {
            return Err(format!(
                "lampa and GL draw different pictures (mean difference {mean:.3} steps)"
            ));
        }
    }
    renderer.take_timings();

    let mut s = Samples::default();
    let mut png_buffers = capture::PngBuffers::default();
    for _ in 0..o.rounds {
        let cpu = cpu_ms();
        for _ in 0..o.frames {
            let start = Instant::now();
            replay.frame(&mut rgba)?;
            s.gl.push(start.elapsed().as_secs_f64() * 1e3);
        }
        s.gl_cpu.push((cpu_ms() - cpu) / o.frames as f64);
        // GL's frame captured: the rows flipped to top-down RGB and encoded as lampa encodes.
        let start = Instant::now();
        std::hint::black_box(png(&gl::top_down_rgb(&rgba, width), width, height));
        s.gl_png.push(start.elapsed().as_secs_f64() * 1e3);

        // The frame loop with readback, no conversion or encoding.
        let cpu = cpu_ms();
        let start = Instant::now();
        let mut arrivals = Vec::with_capacity(o.frames);
        renderer
            .render_each(&times, |_, frame| {
                std::hint::black_box(frame);
                arrivals.push(start.elapsed().as_secs_f64() * 1e3);
                Ok(())
            })
            .map_err(|e| e.to_string())?;
        s.cpu.push((cpu_ms() - cpu) / o.frames as f64);
        s.frame.extend(gaps(&arrivals));
        for t in renderer.take_timings() {
            let raster: f64 = t
                .passes
                .iter()
                .filter(|p| p.name == "raster")
                .map(|p| p.gpu_ms)
                .sum();
            s.raster.push(raster);
            s.raster_copy.push(t.gpu_ms);
        }

        // Captured frames: each encoded to PNG as it arrives, into buffers kept from frame to
        // frame as `lampa render` keeps them.
        let start = Instant::now();
        let mut arrivals = Vec::with_capacity(o.frames);
        renderer
            .render_each(&times, |_, frame| {
                std::hint::black_box(png_buffers.encode(frame, encoding)?);
                arrivals.push(start.elapsed().as_secs_f64() * 1e3);
                Ok(())
            })
            .map_err(|e| e.to_string())?;
        s.png.extend(gaps(&arrivals));
        renderer.take_timings();
    }
    Ok(s)
}

fn main() -> std::process::ExitCode {
    match bench() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("versus_opengl: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn bench() -> Result<(), String> {
    let o = options()?;
    // The comparison is against llvmpipe, as lampa runs on lavapipe: keep Mesa off any hardware
    // driver a render node might offer. Set before EGL loads, while this is the only thread.
    std::env::set_var("LIBGL_ALWAYS_SOFTWARE", "1");
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bench/eight_lights.toml");
    let scene = scene::load_scene(&path).map_err(|e| e.to_string())?;
    let gl = gl::Gl::new()?;
    let (gl_renderer, gl_version) = gl.renderer();
    let ctx = Arc::new(
        Context::new(&ContextOptions {
            validation: false,
            device: None,
            ..Default::default()
        })
        .map_err(|e| e.to_string())?,
    );
    let world = scene::tessellate::build_world(&scene);
    println!(
        "{}: {}x{}, {} lights, {} triangles, {} rounds of {} frames",
        path.display(),
        scene.output.width,
        scene.output.height,
        scene.lights.len(),
        world.triangles.len(),
        o.rounds,
        o.frames
    );
    println!(
        "OpenGL: {gl_renderer}, {gl_version}; Vulkan: {}",
        ctx.info().name
    );
    println!(
        "GL culls {}",
        if o.gl_cull {
            "the back faces lampa's plan culls (--gl-cull)"
        } else {
            "nothing (lampa culls the back faces its plan lists; --gl-cull has GL cull them too)"
        }
    );
    println!();
    println!(
        "| shading, samples, target | GL frame | raster | raster + copy | frame (no encode) | PNG frame | GL + PNG | raster + copy / GL | PNG frame / GL | CPU: GL, lampa (no encode) |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (shading, name) in [(Shading::Vertex, "vertex"), (Shading::Pixel, "pixel")] {
        for samples in [1, 4] {
            if o.shading.as_ref().is_some_and(|s| s != name)
                || o.samples.is_some_and(|n| n != samples)
            {
                continue;
            }
            // Side by side: the float target every output had before issue 10 (the library's
            // default), then the 8-bit target the plan now picks for a PNG.
            for (output, target, flag) in [
                (FrameOutput::Float, "RGBA32F", "float"),
                (FrameOutput::Png, "8-bit", "8-bit"),
            ] {
                if o.target.as_ref().is_some_and(|t| t != flag) {
                    continue;
                }
                let s = run(&ctx, &gl, &scene, (shading, samples), output, &o)?;
                let gl_ms = median(&s.gl);
                println!(
                "| {name}, {samples}, {target} | {gl_ms:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1}, {:.1} |",
                median(&s.raster),
                median(&s.raster_copy),
                median(&s.frame),
                median(&s.png),
                gl_ms + median(&s.gl_png),
                median(&s.raster_copy) / gl_ms,
                median(&s.png) / gl_ms,
                median(&s.gl_cpu),
                median(&s.cpu),
            );
            }
        }
    }
    Ok(())
}
