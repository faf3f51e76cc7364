//! Issue 10: the raster pass culls the back faces of closed spheres wholly beyond the near plane
//! (plan::hidden_back_faces). Culled or not, the image must be the same: every test lights back
//! faces with two-sided lighting and a back material of another colour, so a back face that
//! should have shown and was culled (or one that shows through) changes pixels by far more than
//! the tolerance.

use lampa::glam::DVec3;
use lampa::plan::PlanOptions;
use lampa::scene::{Mode, Shading, Transform};
use lampa::{Frame, Light, Material, Object, Renderer, Scene};

use crate::common;

/// Two-sided lighting, red fronts and green backs: a sphere at the origin, a mirrored,
/// squashed and turned one beside it, a small one close to the eye, and a floor (a plane is
/// never culled), seen from `eye` with the near plane at `near`.
fn stage(eye: [f64; 3], near: f64, shading: Shading, samples: u32) -> Scene {
    let mut scene = Scene::default();
    scene.output.width = 96;
    scene.output.height = 64;
    scene.output.samples = samples;
    scene.render.mode = Mode::Raster;
    scene.render.shading = shading;
    scene.lighting.two_side = true;
    scene.camera.eye = DVec3::from(eye);
    scene.camera.target = DVec3::ZERO;
    scene.camera.near = near;
    scene.camera.far = 50.0;
    let green = scene.add_material(Material::diffuse("inside", [0.1, 0.9, 0.1]));
    let mut red = Material::phong("outside", [0.9, 0.1, 0.1], [1.0; 3], 40.0);
    red.back = Some(green);
    let red = scene.add_material(red);
    scene.objects.push(
        Object::sphere([0.0; 3], 1.0)
            .with_segments(24)
            .with_material(red),
    );
    scene.objects.push(
        Object::sphere([0.0; 3], 0.6)
            .with_segments(20)
            .with_material(red)
            .with_transform(Transform {
                translate: DVec3::new(1.8, 0.3, 0.0),
                rotate: DVec3::new(10.0, 20.0, 30.0),
                scale: DVec3::new(-1.0, 0.5, 2.0),
            }),
    );
    scene
        .objects
        .push(Object::plane([0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [8.0, 8.0]).with_material(red));
    scene.objects.push(
        Object::sphere([-0.3, 0.5, 3.6], 0.3)
            .with_segments(16)
            .with_material(red),
    );
    scene.lights.push(Light::point([2.0, 3.0, 4.0]));
    scene
        .lights
        .push(Light::directional([-0.3, -1.0, -0.5]).with_colour([0.3, 0.3, 0.5]));
    scene
}

/// The frame as planned, and as `--no-plan` renders it (no culling, every light path kept),
/// with the objects the plan culled.
fn planned_and_full(scene: &Scene) -> (Frame, Frame, Vec<usize>) {
    let ctx = common::context();
    let mut planned = Renderer::new(ctx.clone(), scene.clone()).unwrap();
    let culled = planned.plan().culled_objects.clone();
    let keep = PlanOptions {
        keep_everything: true,
        ..Default::default()
    };
    let mut full = Renderer::with_options(ctx.clone(), scene.clone(), keep).unwrap();
    assert!(
        full.plan().culled_objects.is_empty(),
        "--no-plan culls nothing"
    );
    let frames = (planned.render(0.0).unwrap(), full.render(0.0).unwrap());
    common::assert_no_validation_messages(&ctx);
    (frames.0, frames.1, culled)
}

/// The largest channel difference between two frames.
fn largest_difference(a: &Frame, b: &Frame) -> f32 {
    a.pixels
        .iter()
        .zip(&b.pixels)
        .map(|(p, q)| (*p - *q).abs().max_element())
        .fold(0.0, f32::max)
}

/// How many pixels are mostly green: back faces seen.
fn green_pixels(frame: &Frame) -> usize {
    frame
        .pixels
        .iter()
        .filter(|p| p.y > 0.2 && p.y > 2.0 * p.x)
        .count()
}

// The planned and the --no-plan frame run the same arithmetic; --no-plan only keeps a general
// light loop that reads each light's kind, which the compiler may schedule differently (a few
// f32 ulps). A back face wrongly culled or wrongly shown moves a pixel by tenths.
const SAME_IMAGE: f32 = 1e-5;

#[test]
fn closed_spheres_beyond_the_near_plane_lose_their_back_faces_and_nothing_else() {
    for shading in [Shading::Vertex, Shading::Pixel] {
        for samples in [1, 4] {
            let scene = stage([0.0, 0.8, 5.0], 0.5, shading, samples);
            let (planned, full, culled) = planned_and_full(&scene);
            assert_eq!(
                culled,
                [0, 1, 3],
                "{shading:?} {samples}: the three spheres"
            );
            let d = largest_difference(&planned, &full);
            assert!(d <= SAME_IMAGE, "{shading:?} {samples}: differs by {d}");
            assert_eq!(green_pixels(&planned), 0, "no back face shows from outside");
        }
    }
}

#[test]
fn a_sphere_around_the_eye_or_cut_by_the_near_plane_keeps_its_back_faces() {
    // The eye inside the sphere at the origin: it sees the sphere's inside, green, all over.
    let inside = stage([0.0, 0.2, 0.3], 0.05, Shading::Pixel, 1);
    let (planned, full, culled) = planned_and_full(&inside);
    assert!(
        !culled.contains(&0),
        "the eye is inside sphere 0: {culled:?}"
    );
    assert!(largest_difference(&planned, &full) <= SAME_IMAGE);
    // Every pixel, measured: the sphere's inside, lit through its flipped normals, fills the
    // view.
    assert!(
        green_pixels(&planned) > planned.pixels.len() / 2,
        "the inside of the sphere fills the view"
    );

    // The near plane slices the small sphere close to the eye (its nearest point 1.13 from the
    // eye, the near plane at 1.2): its inside shows through the cut.
    let cut = stage([0.0, 0.8, 5.0], 1.2, Shading::Vertex, 1);
    let (planned, full, culled) = planned_and_full(&cut);
    assert_eq!(culled, [0, 1], "sphere 3 is cut by the near plane");
    assert!(largest_difference(&planned, &full) <= SAME_IMAGE);
    // 426 of 6144 pixels, measured; culled, none would be.
    assert!(
        green_pixels(&planned) > 100,
        "the cut shows the small sphere's inside"
    );
}
