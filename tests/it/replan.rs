//! `Renderer::replan` (issue 13): a key, camera or size change keeps what the new plan asks for
//! unchanged, and the frame is bit for bit the one a renderer built afresh for the new scene
//! renders (same device, same pipelines). Frames are in flight when each re-plan comes.

use crate::common;
use lampa::plan::ResourceId;
use lampa::scene::Mode;
use lampa::{Renderer, Scene};

fn room(mode: Mode) -> Scene {
    let mut scene = Scene::room().unwrap();
    scene.output.width = 48;
    scene.output.height = 36;
    scene.output.samples = 1;
    scene.render.mode = mode;
    scene
}

/// Streams two frames (left in flight), re-plans for `next` and checks the next frames against
/// a new renderer of `next`; returns what the re-plan kept.
fn replan_matches_fresh(renderer: &mut Renderer, next: &Scene) -> lampa::BuildReport {
    renderer.submit_frame(0.0, None).unwrap();
    renderer.submit_frame(0.04, None).unwrap();
    assert_eq!(renderer.in_flight(), 2);
    let report = renderer.replan(next.clone()).unwrap().clone();
    assert_eq!(
        renderer.in_flight(),
        0,
        "the re-plan collected the frames in flight"
    );
    let ctx = renderer.context().clone();
    let mut fresh = Renderer::new(ctx, next.clone()).unwrap();
    let (a, b) = (renderer.plan(), fresh.plan());
    assert_eq!(
        (&a.passes, &a.buffers, &a.images),
        (&b.passes, &b.buffers, &b.images),
        "the same plan"
    );
    for t in [0.5, 0.54] {
        assert_eq!(
            renderer.render(t).unwrap(),
            fresh.render(t).unwrap(),
            "t = {t} after a re-plan keeping {report:?}"
        );
    }
    // The stream goes on too.
    renderer.submit_frame(0.6, None).unwrap();
    renderer.flush().unwrap();
    let streamed = renderer.latest_frame().unwrap().unwrap().clone();
    assert_eq!(streamed, fresh.render(0.6).unwrap());
    report
}

#[test]
fn a_camera_move_keeps_every_pass_and_resource_and_renders_the_moved_view() {
    let ctx = common::context();
    for mode in [Mode::Raster, Mode::Raytrace, Mode::Hybrid] {
        let mut scene = room(mode);
        if mode == Mode::Hybrid {
            // Four of its planes, which hybrid mode lists beside the tree (plan.rs's
            // HYBRID_BESIDE_LIMIT) as raytrace mode lists all six: their camera-relative words
            // are read from a buffer there too.
            let mut planes = 0;
            scene.objects.retain(|o| {
                let plane = matches!(o.geometry, lampa::scene::Geometry::Plane { .. });
                planes += usize::from(plane);
                !plane || planes <= 4
            });
        }
        let mut renderer = Renderer::new(ctx.clone(), scene.clone()).unwrap();
        if mode != Mode::Raster {
            let beside = renderer.plan().bvh.as_ref().unwrap().beside;
            let planes = if mode == Mode::Hybrid { 4 } else { 6 };
            assert_eq!(beside, Some([0, 0, planes]), "{mode:?}");
        }
        let mut moved = scene.clone();
        moved.camera.eye += lampa::glam::DVec3::new(0.4, 0.1, -0.3);
        let report = replan_matches_fresh(&mut renderer, &moved);
        // The trace pass's stack size is the BVH's depth rounded up, so this move keeps it,
        // pointed at the rebuilt BVH's buffers where their sizes changed.
        assert!(report.built_passes.is_empty(), "{report:?}");
        let geometry = match mode {
            Mode::Raster => ResourceId::Vertices,
            // The primitives' count is the scene's; the tree over the moved, camera-relative
            // boxes may have a node more or fewer, and then gets a buffer of its new size.
            _ => ResourceId::BvhPrimitives,
        };
        assert!(report.kept_buffers.contains(&geometry), "{report:?}");
        assert!(
            report.kept_images.contains(&ResourceId::Colour),
            "{report:?}"
        );
        // The eye-relative geometry was uploaded again: the moved frame differs from the first.
        let mut first = Renderer::new(ctx.clone(), scene).unwrap();
        assert_ne!(renderer.render(0.5).unwrap(), first.render(0.5).unwrap());
    }
    common::assert_no_validation_messages(&ctx);
}

/// A scene of a few primitives has no tree but a list (bvh.glsl): the words of its records that
/// do not move with the camera are specialisation constants, the camera-relative ones are read
/// from a buffer, so a camera move (`lampa view` orbiting) keeps the trace pipeline, where
/// building it again would cost lavapipe a third of a second. Its materials are specialisation
/// constants too (the plan's material_specialisation), so a material edit builds the trace pass
/// again, and so are its only light's colours and attenuation (light_specialisation), not its
/// position.
#[test]
fn a_list_scene_keeps_its_trace_pipeline_across_a_camera_move_not_a_material_edit() {
    let ctx = common::context();
    let mut scene = common::scenes::shipped("whitted");
    scene.output.width = 40;
    scene.output.height = 30;
    let mut renderer = Renderer::new(ctx.clone(), scene.clone()).unwrap();
    assert!(renderer.plan().bvh.as_ref().unwrap().list.is_some());
    let mut moved = scene.clone();
    moved.camera.eye += lampa::glam::DVec3::new(0.3, -0.2, 0.1);
    let report = replan_matches_fresh(&mut renderer, &moved);
    assert!(report.built_passes.is_empty(), "{report:?}");
    assert!(
        report.kept_passes.contains(&"trace".to_string()),
        "{report:?}"
    );
    let mut edited = moved.clone();
    edited.materials[0].diffuse.x += 0.25;
    let report = replan_matches_fresh(&mut renderer, &edited);
    assert_eq!(report.built_passes, ["trace"], "{report:?}");
    // Its only light's colours are constants as well (the plan's light_specialisation), its
    // position is not: a moved light keeps the pipeline, a recoloured one builds it again.
    assert!(renderer
        .plan()
        .passes
        .iter()
        .flat_map(|p| &p.specialisation)
        .any(|c| c.name == "LIGHT_CONSTANTS" && c.value == 1));
    let mut lamp_moved = edited.clone();
    lamp_moved.lights[0].position += lampa::glam::DVec3::new(-0.5, 0.25, 0.5);
    let report = replan_matches_fresh(&mut renderer, &lamp_moved);
    assert!(report.built_passes.is_empty(), "{report:?}");
    let mut recoloured = lamp_moved.clone();
    recoloured.lights[0].specular.y *= 0.5;
    recoloured.lights[0].attenuation.y += 0.1;
    let report = replan_matches_fresh(&mut renderer, &recoloured);
    assert_eq!(report.built_passes, ["trace"], "{report:?}");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn shadows_mode_shading_and_size_changes_rebuild_only_what_changed() {
    let ctx = common::context();
    let mut renderer = Renderer::new(ctx.clone(), room(Mode::Raytrace)).unwrap();
    // Shadows change the trace pass's specialisation: it is rebuilt, the images stay.
    let mut shadows = room(Mode::Raytrace);
    shadows.render.shadows = !shadows.render.shadows;
    let report = replan_matches_fresh(&mut renderer, &shadows);
    assert!(
        report.built_passes.contains(&"trace".to_string()),
        "{report:?}"
    );
    assert!(
        report.kept_images.contains(&ResourceId::Colour),
        "{report:?}"
    );
    // Raytrace to raster: the raster pass is new; the readback and its buffer stay.
    let mut raster = shadows.clone();
    raster.render.mode = Mode::Raster;
    let report = replan_matches_fresh(&mut renderer, &raster);
    assert!(
        report.built_passes.contains(&"raster".to_string()),
        "{report:?}"
    );
    assert!(
        report.kept_buffers.contains(&ResourceId::Readback),
        "{report:?}"
    );
    // Per-vertex shading: other shaders, the same images.
    let mut vertex = raster.clone();
    vertex.render.shading = lampa::scene::Shading::Vertex;
    let report = replan_matches_fresh(&mut renderer, &vertex);
    assert!(
        report.built_passes.contains(&"raster".to_string()),
        "{report:?}"
    );
    // A resize: new images and readback buffers; the raster pipeline, whose viewport is
    // dynamic, and the scene's buffers stay.
    let mut smaller = vertex.clone();
    smaller.output.width = 40;
    smaller.output.height = 30;
    let report = replan_matches_fresh(&mut renderer, &smaller);
    assert!(
        report.kept_passes.contains(&"raster".to_string()),
        "{report:?}"
    );
    assert!(report.kept_images.is_empty(), "{report:?}");
    assert!(
        !report.kept_buffers.contains(&ResourceId::Readback),
        "{report:?}"
    );
    assert!(
        report.kept_buffers.contains(&ResourceId::Vertices),
        "{report:?}"
    );
    // And back to raytrace at the new size, then a resize there: the trace pipeline stays,
    // its sets pointed at the new target and its dispatch at the new size.
    let mut traced = smaller.clone();
    traced.render.mode = Mode::Raytrace;
    replan_matches_fresh(&mut renderer, &traced);
    let mut resized = traced.clone();
    resized.output.width = 52;
    resized.output.height = 28;
    let report = replan_matches_fresh(&mut renderer, &resized);
    assert!(
        report.kept_passes.contains(&"trace".to_string()),
        "{report:?}"
    );
    assert!(report.kept_images.is_empty(), "{report:?}");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn a_replan_that_cannot_be_planned_leaves_the_renderer_as_it_was() {
    let ctx = common::context();
    let scene = room(Mode::Raster);
    let mut renderer = Renderer::new(ctx.clone(), scene.clone()).unwrap();
    let before = renderer.render(0.2).unwrap();
    let mut bad = scene.clone();
    bad.camera.fov_y = 500.0;
    let e = renderer.replan(bad).unwrap_err();
    assert_eq!(e.exit_code(), 2, "{e}");
    assert_eq!(renderer.render(0.2).unwrap(), before);
    common::assert_no_validation_messages(&ctx);
}
