//! Times a light the program moves itself over ten frames: a spot circling a sphere, posed in
//! the caller's own code and handed to `Renderer::render_with_lights`, with each frame's GPU,
//! readback and PNG encoding time.
//!
//! Run with `cargo run --release --example moving_light`.

use std::sync::Arc;

use lampa::glam::DVec3;
use lampa::{Context, ContextOptions, Light, Material, Object, Renderer, Scene};

fn main() -> Result<(), lampa::Error> {
    let mut scene = Scene::default();
    scene.output.width = 128;
    scene.output.height = 96;
    let white = scene.add_material(Material::phong("white", [0.8; 3], [0.5; 3], 16.0));
    scene
        .objects
        .push(Object::sphere([0.0, 1.0, 0.0], 1.0).with_material(white));
    scene
        .objects
        .push(Object::plane([0.0; 3], [0.0, 1.0, 0.0], [8.0, 8.0]).with_segments(16));
    scene
        .lights
        .push(Light::spot([3.0, 3.0, 0.0], [-1.0, -1.0, 0.0], 30.0).aimed_at([0.0; 3]));

    let ctx = Arc::new(Context::new(&ContextOptions::from_env())?);
    // The frames go to PNG: the plan may then render into an 8-bit target and hand over the
    // 8-bit bytes a PNG stores (Renderer::new keeps full float frames).
    let options = lampa::plan::PlanOptions {
        output: lampa::plan::FrameOutput::Png,
        ..Default::default()
    };
    let mut renderer = Renderer::with_options(ctx.clone(), scene.clone(), options)?;
    eprintln!(
        "colour target: {:?} ({})",
        renderer.plan().target.format,
        renderer.plan().target.reason
    );
    let mut lights = scene.lights_at(0.0);
    println!("frame  gpu_ms  readback_ms  encode_ms");
    for k in 0..10 {
        let angle = k as f64 * std::f64::consts::TAU / 10.0;
        let position = DVec3::new(3.0 * angle.cos(), 3.0, 3.0 * angle.sin());
        lights[0].position = position;
        lights[0].direction = (DVec3::ZERO - position).normalize();
        let frame = renderer.render_with_lights(k as f64 / 25.0, &lights)?;
        let start = std::time::Instant::now();
        let png = lampa::capture::encode_png(&frame, scene.output.encoding)?;
        let encode_ms = start.elapsed().as_secs_f64() * 1e3;
        let timing = renderer.timings().last().expect("a frame was timed");
        println!(
            "{:5}  {:6.3}  {:11.3}  {:9.3}  ({} bytes)",
            timing.frame,
            timing.gpu_ms,
            timing.readback_ms,
            encode_ms,
            png.len()
        );
    }
    if ctx.validation_enabled() {
        ctx.assert_no_validation_messages();
    }
    Ok(())
}
