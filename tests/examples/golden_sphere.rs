//! A golden-image test of a scene built in code, as a user of lampa writes one: a sphere on a
//! plane, rendered small with validation on and held to `tests/golden/example-sphere.png`.
//!
//! Run with `cargo run --release --example golden_sphere`; `LAMPA_BLESS=new` writes a missing
//! reference, `LAMPA_BLESS=all` replaces a failing one.

use std::sync::Arc;

use lampa::{
    Context, ContextOptions, Golden, GoldenOutcome, Light, Material, Metric, Object, Renderer,
    Scene,
};

fn main() -> Result<(), lampa::Error> {
    let mut scene = Scene::default();
    scene.output.width = 96;
    scene.output.height = 64;
    let red = scene.add_material(Material::phong("red", [0.8, 0.1, 0.1], [1.0; 3], 32.0));
    let floor = scene.add_material(Material::diffuse("floor", [0.6; 3]));
    scene
        .objects
        .push(Object::sphere([0.0, 1.0, 0.0], 1.0).with_material(red));
    scene
        .objects
        .push(Object::plane([0.0; 3], [0.0, 1.0, 0.0], [8.0, 8.0]).with_material(floor));
    scene.lights.push(Light::point([2.0, 4.0, 3.0]));

    let ctx = Arc::new(Context::new(&ContextOptions::for_tests())?);
    let frame = Renderer::new(ctx.clone(), scene)?.render(0.0)?;
    // ꟻLIP mean 0.01: lavapipe and GPUs round the last bits of shading differently; a wrong
    // light or material moves the mean by far more.
    match Golden::new("example-sphere")
        .metric(Metric::Flip { max_mean: 0.01 })
        .check(&frame)?
    {
        GoldenOutcome::Matched(c) => println!("matched: {}", c.summary()),
        GoldenOutcome::WroteNew { path } => println!("wrote a new reference {}", path.display()),
        GoldenOutcome::Replaced { path, .. } => println!("replaced {}", path.display()),
    }
    ctx.assert_no_validation_messages();
    Ok(())
}
