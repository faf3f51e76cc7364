//! raytrace mode end to end, under validation: the trace pass against the exact f64 reference
//! where nothing is traced (local shading of exact spheres and planes), and robustness: the same
//! floor-and-objects scene with mirrors and shadows renders the same image moved 10^5 units from
//! the origin or scaled by 10^-3 and 10^3, with no acne and no NaN or infinity in its EXR.

use crate::common;
use crate::common::scenes::{self, Glass, Stage, FILL_LIGHT};

use glam::DVec3;
use lampa::scene::{Mode, Scene};

/// The plan's options of a renderer that counts its rays.
fn counting() -> lampa::plan::PlanOptions {
    lampa::plan::PlanOptions {
        count_rays: true,
        ..Default::default()
    }
}

fn render(scene: Scene) -> lampa::Frame {
    let ctx = common::context();
    let mut renderer = lampa::Renderer::with_options(ctx.clone(), scene, counting()).unwrap();
    assert_eq!(renderer.plan().passes[0].name, "trace");
    let frame = renderer.render(0.0).unwrap();
    common::assert_no_validation_messages(&ctx);
    let rays = renderer.timings()[0]
        .rays
        .clone()
        .expect("the trace pass counts its rays");
    assert_eq!(
        rays.primary,
        u64::from(frame.width * frame.height * renderer.scene().output.samples)
    );
    for (i, p) in frame.pixels.iter().enumerate() {
        assert!(p.is_finite(), "pixel {i} is {p:?}");
    }
    frame
}

#[test]
fn untraced_materials_match_the_exact_reference() {
    // The shipped spheres scene, small, with a local viewer: then the reference's V (towards the
    // eye) is the traced V (back along the ray), and nothing else differs between the two.
    let mut scene = scenes::shipped("spheres");
    scene.output.width = 120;
    scene.output.height = 75;
    scene.output.samples = 1;
    scene.render.mode = Mode::Raytrace;
    scene.lighting.local_viewer = true;
    let lights: Vec<_> = scene
        .lights
        .iter()
        .map(|l| lampa::scene::animation::pose(l, 0.0))
        .collect();
    let options = lampa::reference::ExactOptions {
        samples_per_axis: 1,
    };
    let expected = lampa::reference::render_exact(&scene, &lights, &options);
    let frame = render(scene);
    let (mut count, mut sum, mut worst) = (0usize, 0.0, 0.0f64);
    for y in 0..frame.height {
        for x in 0..frame.width {
            if expected.info_at(x, y).is_some_and(|i| i.near_edge) {
                continue;
            }
            let want = expected.radiance_at(x, y).unwrap();
            let got = frame.get(x, y).as_dvec3();
            let err = (got - want).abs().max_element();
            // f32 against f64 on the same ray: the hit point and normal agree to ~1e-6
            // relative, which a shininess-77 highlight amplifies tenfold or so (measured: at
            // most 3e-6); 1e-4 leaves room for another driver and still catches a wrong term.
            assert!(
                err <= 1e-4 * want.max_element().max(1.0),
                "pixel ({x}, {y}): {got} against {want}"
            );
            count += 1;
            sum += err;
            worst = worst.max(err);
        }
    }
    assert!(count > 8000, "{count} interior pixels");
    assert!(
        sum / (count as f64) < 1e-5,
        "mean error {}, worst {worst}",
        sum / count as f64
    );
}

/// The shared stage (`common::scenes`) at 96 x 72 in raytrace mode, under the key light and the
/// fill light, scaled by `s` and moved by `offset`. Its glass has no highlight, as the scene this
/// test's bounds were measured on.
fn robust_scene(s: f64, offset: DVec3) -> Scene {
    let stage = Stage {
        mode: Some("raytrace"),
        glass: Some(Glass {
            ior: 1.5,
            highlight: false,
        }),
        scale: s,
        offset,
        ..Stage::new(96, 72)
    };
    let lights = stage.key_light(None) + FILL_LIGHT;
    scenes::scene_file(&stage.toml(&lights), &[])
}

#[test]
fn moved_and_scaled_scenes_render_the_same_without_acne_or_nan() {
    let base = render(robust_scene(1.0, DVec3::ZERO));
    for (s, offset, label) in [
        (1.0, DVec3::new(1e5, -1e5, 1e5), "moved 1e5"),
        (1e-3, DVec3::ZERO, "scaled 1e-3"),
        (1e3, DVec3::ZERO, "scaled 1e3"),
    ] {
        let frame = render(robust_scene(s, offset));
        let mut differing = 0;
        let mut sum = 0.0;
        for (a, b) in frame.pixels.iter().zip(&base.pixels) {
            let d = (*a - *b).abs().max_element();
            sum += f64::from(d);
            // Acne shows as a shadowed or black speckle: a difference of a large fraction of the
            // pixel. Half an 8-bit step (2e-3) is far above the f32 noise of a well-spawned ray.
            if d > 2e-3 {
                differing += 1;
            }
        }
        let n = frame.pixels.len();
        // A silhouette pixel may flip where a primary ray grazes an edge in one rounding and not
        // the other: at most 0.1% of the image (measured: none; moved by 1e5 the images are
        // identical, as camera-relative coordinates make them).
        assert!(
            differing * 1000 <= n,
            "{label}: {differing} of {n} pixels differ"
        );
        assert!(
            sum / (n as f64) < 1e-4,
            "{label}: mean difference {}",
            sum / n as f64
        );

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frame.exr");
        lampa::capture::write_exr(&path, &frame).unwrap();
        let exr = image::open(&path).unwrap().into_rgba32f();
        assert!(
            exr.pixels().all(|p| p.0.iter().all(|c| c.is_finite())),
            "{label}: EXR not finite"
        );
    }
}

/// Rays per level of a ray tree, depth 0 first: (closest-hit rays, shadow rays).
type Levels = Vec<(u64, u64)>;

/// A GPU image against the f64 reference tracer's, with the rays each cast: (per-pixel largest
/// channel differences, sorted; GPU rays; reference rays; GPU rays per level; the reference ray
/// tree's rays per level).
type Compared = (Vec<f32>, [u64; 3], [u64; 3], Levels, Levels);

/// A shipped scene at `width` x `height`, `samples` per pixel, in raytrace mode.
fn shipped_scene(name: &str, width: u32, height: u32, samples: u32) -> Scene {
    let mut scene = scenes::shipped(name);
    scene.output.width = width;
    scene.output.height = height;
    scene.output.samples = samples;
    scene.render.mode = Mode::Raytrace;
    scene
}

/// The GPU's image of a shipped traced scene against the reference's.
fn against_reference(name: &str, width: u32, height: u32, samples: u32) -> Compared {
    against_reference_of(shipped_scene(name, width, height, samples))
}

/// The GPU's image of `scene` against the reference's.
fn against_reference_of(scene: Scene) -> Compared {
    let tracer = lampa::reference::trace::RayTracer::new(&scene, 0.0);
    let expected = tracer.image(&Default::default());
    let mut cpu_levels = Levels::new();
    for ray in tracer.ray_tree(&Default::default()) {
        let d = ray.depth as usize;
        if cpu_levels.len() <= d {
            cpu_levels.resize(d + 1, (0, 0));
        }
        match ray.kind {
            lampa::reference::RayKind::Shadow => cpu_levels[d].1 += 1,
            _ => cpu_levels[d].0 += 1,
        }
    }
    let ctx = common::context();
    let mut renderer = lampa::Renderer::with_options(ctx.clone(), scene, counting()).unwrap();
    let frame = renderer.render(0.0).unwrap();
    common::assert_no_validation_messages(&ctx);
    let rays = renderer.timings()[0].rays.clone().unwrap();
    let gpu_levels = rays.levels.iter().map(|l| (l.closest, l.shadow)).collect();
    let mut diffs: Vec<f32> = frame
        .pixels
        .iter()
        .zip(&expected.radiance)
        .map(|(g, r)| {
            assert!(g.is_finite());
            (g.as_dvec3() - *r).abs().max_element() as f32
        })
        .collect();
    diffs.sort_by(f32::total_cmp);
    let r = expected.rays;
    (
        diffs,
        [rays.primary, rays.secondary, rays.shadow],
        [r.primary, r.secondary, r.shadow],
        gpu_levels,
        cpu_levels,
    )
}

fn check_against_reference(name: &str) {
    check_against_reference_at(name, 128, 80, 1);
}

fn check_against_reference_at(name: &str, width: u32, height: u32, samples: u32) {
    check_compared(name, against_reference(name, width, height, samples));
}

fn check_compared(name: &str, compared: Compared) {
    let (diffs, gpu, cpu, gpu_levels, cpu_levels) = compared;
    let n = diffs.len();
    let mean = diffs.iter().map(|&d| f64::from(d)).sum::<f64>() / n as f64;
    let p99 = diffs[n * 99 / 100];
    let max = diffs[n - 1];
    // Both trace the same exact spheres and flat planes along the same rays, so they differ by
    // f32 rounding carried through the bounces (measured: 99th percentile below 1e-6, at most
    // 2.5e-5, mean below 1e-7). A wrong reflection, refraction, Fresnel or shadow term would
    // move whole regions by 1e-2 or more. The bounds leave a decade for other drivers; the
    // maximum allows a rare ray that grazes an edge and takes the other side in f32.
    assert!(p99 < 1e-5, "{name}: 99th percentile difference {p99}");
    assert!(mean < 1e-6, "{name}: mean difference {mean}");
    assert!(max < 0.1, "{name}: largest difference {max}");
    assert_eq!(gpu[0], cpu[0], "{name}: primary rays");
    // The same reflected and refracted rays are cast, but a ray's fate at a grazing edge or the
    // critical angle can differ in f32: 1%.
    let (g, c) = (gpu[1] as f64, cpu[1] as f64);
    assert!(
        (g - c).abs() <= 0.01 * c.max(100.0),
        "{name}: rays {gpu:?} against {cpu:?}"
    );
    // A light's shadow ray is cast only where its term is non-zero; a highlight of shininess
    // 300 far from its peak underflows to 0 in f32 (0.7^300 = 1e-47) and not in f64, so the GPU
    // casts fewer, never more, shadow rays; the skipped ones add nothing to the image.
    let (g, c) = (gpu[2] as f64, cpu[2] as f64);
    assert!(
        g <= c * 1.01 && g >= 0.9 * c,
        "{name}: rays {gpu:?} against {cpu:?}"
    );
    assert!(
        gpu[1] > 0 && gpu[2] > 0,
        "{name} traces secondary and shadow rays"
    );
    // Level by level: a ray cast one bounce too deep or too shallow, or a level lost (the
    // counters indexed wrong), moves whole levels. Closest-hit rays with the totals' margin
    // (measured: equal at every level of all three scenes). Shadow rays never more than the
    // reference's; fewer by the f32 highlight underflow above, which weighs more in the deep,
    // small levels inside glass (measured: at least 0.83 of the reference's at any level), so
    // 0.75. The sums of the levels are the kinds' totals.
    assert_eq!(gpu_levels.len(), cpu_levels.len(), "{name}: levels");
    assert_eq!(gpu_levels[0].0, cpu_levels[0].0, "{name}: primary rays");
    for (d, (&(g, gs), &(c, cs))) in gpu_levels.iter().zip(&cpu_levels).enumerate() {
        let (g, c, gs, cs) = (g as f64, c as f64, gs as f64, cs as f64);
        assert!(
            (g - c).abs() <= 0.01 * c.max(100.0),
            "{name}: depth {d}: rays per level {gpu_levels:?} against {cpu_levels:?}"
        );
        assert!(
            gs <= cs * 1.01 + 1.0 && gs >= 0.75 * cs - 1.0,
            "{name}: depth {d}: rays per level {gpu_levels:?} against {cpu_levels:?}"
        );
    }
    let sums = [
        gpu_levels[0].0,
        gpu_levels[1..].iter().map(|l| l.0).sum(),
        gpu_levels.iter().map(|l| l.1).sum(),
    ];
    assert_eq!(sums, gpu, "{name}: the levels sum to the kinds");
}

#[test]
fn two_facing_mirrors_match_the_reference_tracer() {
    check_against_reference("mirrors");
}

#[test]
fn glass_metal_and_mirror_match_the_reference_tracer() {
    check_against_reference("glass");
}

#[test]
fn the_whitted_spheres_match_the_reference_tracer() {
    check_against_reference("whitted");
}

/// The Trace stack keeps a waiting ray in its level's slot, the slots of levels past 32 in a second
/// word of its mask (trace.glsl's trace_flip_waiting). A glass slab between two facing perfect
/// mirrors, looked at along their axis, at max_depth 64: a ray bounces back and forth through the
/// slab, and at each of its faces leaves its refracted ray waiting while the reflected one (weight
/// 0.04, which min_weight 0.01 leaves one ray at each face after) is traced, so rays wait at every
/// level down the chain; the reference's ray tree shows them past level 32 (refracted rays of depth
/// over 33 starting inside the slab).
#[test]
fn a_glass_slab_between_facing_mirrors_matches_the_reference_tracer_past_depth_32() {
    let scene = scenes::scene_file(
        "[output]\nwidth = 32\nheight = 24\n\
         [camera]\neye = [0, 0, 1.9]\ntarget = [0, 0, 0]\nfov_y = 20\n\
         [render]\nmode = \"raytrace\"\nmax_depth = 64\nmin_weight = 0.01\nshadows = true\n\
         [[light]]\ntype = \"point\"\nposition = [0.9, 0.9, 1]\n\
         [[material]]\nname = \"mirror\"\ndiffuse = [0.02, 0.02, 0.02]\nreflectance = [1, 1, 1]\n\
         [[material]]\nname = \"glass\"\ndiffuse = [0.1, 0.2, 0.1]\nspecular = [0.5, 0.5, 0.5]\n\
         shininess = 50\nior = 1.5\ntransparent = true\n\
         [[object]]\nplane = { center = [0, 0, -2], normal = [0, 0, 1], size = [4, 4] }\n\
         material = \"mirror\"\n\
         [[object]]\nplane = { center = [0, 0, 2], normal = [0, 0, -1], size = [4, 4] }\n\
         material = \"mirror\"\n\
         [[object]]\nplane = { center = [0, 0, 0.2], normal = [0, 0, 1], size = [4, 4] }\n\
         material = \"glass\"\n\
         [[object]]\nplane = { center = [0, 0, -0.2], normal = [0, 0, -1], size = [4, 4] }\n\
         material = \"glass\"\n",
        &[],
    );
    let eye_z = scene.camera.eye.z;
    let tracer = lampa::reference::trace::RayTracer::new(&scene, 0.0);
    let tree = tracer.ray_tree(&Default::default());
    let deep_inside = tree
        .iter()
        .filter(|r| r.depth > 33 && r.kind == lampa::reference::RayKind::Secondary)
        .filter(|r| (r.origin.z + eye_z).abs() < 0.2)
        .count();
    assert!(deep_inside > 0, "no ray waits past level 32");
    check_compared(
        "a glass slab between facing mirrors",
        against_reference_of(scene),
    );
}

/// Counting the rays (PlanOptions::count_rays, which `bench` turns on for a run of its own after
/// the timed one) changes nothing that is traced: a pipeline with the counts and one without give
/// the same bytes, in raytrace mode and in hybrid mode (the room's mirror and glass, and glass.toml
/// with its deeper levels, whose counts do not share a word), and only the counting one reports
/// rays.
#[test]
fn counting_the_rays_changes_no_pixel() {
    let ctx = common::context();
    for (name, mode) in [
        ("whitted", Mode::Raytrace),
        ("glass", Mode::Raytrace),
        ("room", Mode::Hybrid),
    ] {
        let mut scene = shipped_scene(name, 96, 64, 1);
        scene.render.mode = mode;
        let frames: Vec<(lampa::Frame, bool)> = [false, true]
            .into_iter()
            .map(|count_rays| {
                let options = lampa::plan::PlanOptions {
                    count_rays,
                    ..Default::default()
                };
                let mut renderer =
                    lampa::Renderer::with_options(ctx.clone(), scene.clone(), options).unwrap();
                assert_eq!(renderer.plan().count_rays, count_rays);
                let frame = renderer.render(0.0).unwrap();
                (frame, renderer.timings()[0].rays.is_some())
            })
            .collect();
        common::assert_no_validation_messages(&ctx);
        assert!(!frames[0].1, "{name}: no counts where none are asked for");
        assert!(frames[1].1, "{name}: the counting pipeline's counts");
        assert!(
            frames[0].0 == frames[1].0,
            "{name} in {mode:?}: the images differ"
        );
    }
}

/// Where the device's driver shares a dispatch's workgroups out among its threads up front
/// (lavapipe on Mesa 25, which CI runs), the trace kernels' subgroups take their work from a
/// counter (trace.glsl's TRACE_SHARED_WORK) and the dispatch launches a few workgroups; each pixel
/// is still traced once, by the same code and in a batch of the same lanes, so every image is the
/// same bytes as with each workgroup its own pixels (PlanOptions::trace_work_per_group), and the
/// rays and the walks' work the same counts: a tree in raytrace mode, a list with four samples at
/// a size no workgroup divides (units past the image's edge trace nothing), hybrid mode, and a
/// frame's lights shared out among two dispatches, each with its own counter. Likewise with each
/// pixel's colour kept until the kernel's loop is done and stored after it
/// (PlanOptions::trace_store_after_loop, trace.glsl's TRACE_STORE_PER_ITEM), rather than stored
/// as its items are done: the same bytes, the same rays.
#[test]
fn work_taken_from_a_counter_traces_each_pixel_as_each_workgroup_its_own() {
    let ctx = common::context();
    let caps = lampa::renderer::device_caps(&ctx);
    let info = ctx.info();
    if info.driver.contains("llvmpipe") && info.loop_limiter() == Some(false) {
        assert!(caps.trace_shared_work, "{}: {info:?}", info.driver_info);
    }
    let mut room = shipped_scene("room", 80, 56, 1);
    room.render.mode = Mode::Hybrid;
    let cases = [
        ("bunny", shipped_scene("bunny", 96, 72, 1), None),
        ("glass", shipped_scene("glass", 99, 70, 4), None),
        ("room in hybrid mode", room, None),
        (
            "glass in two light groups",
            shipped_scene("glass", 72, 48, 1),
            Some(2),
        ),
    ];
    for (name, scene, light_groups) in cases {
        let renders: Vec<_> = [(false, false), (true, false), (false, true)]
            .into_iter()
            .map(|(per_group, after_loop)| {
                let options = lampa::plan::PlanOptions {
                    count_rays: true,
                    light_groups,
                    trace_work_per_group: per_group,
                    trace_store_after_loop: after_loop,
                    ..Default::default()
                };
                let mut renderer =
                    lampa::Renderer::with_options(ctx.clone(), scene.clone(), options).unwrap();
                assert_eq!(
                    renderer.trace_shared_work(),
                    Some(caps.trace_shared_work && !per_group),
                    "{name}"
                );
                let trace = renderer.plan().passes.iter().find(|p| {
                    matches!(
                        p.kind,
                        lampa::plan::PassKind::Trace | lampa::plan::PassKind::HybridTrace
                    )
                });
                assert_eq!(
                    trace
                        .unwrap()
                        .constant(lampa::shaders::spec_id::TRACE_STORE_PER_ITEM),
                    (after_loop || caps.trace_stores_after_loop).then_some(0),
                    "{name}"
                );
                assert_eq!(
                    renderer.trace_light_groups(),
                    Some(light_groups.unwrap_or(1))
                );
                let frame = renderer.render(0.0).unwrap();
                let rays = renderer.timings()[0].rays.clone().expect("counted rays");
                (frame, rays)
            })
            .collect();
        common::assert_no_validation_messages(&ctx);
        let (shared, per_group, after_loop) = (&renders[0], &renders[1], &renders[2]);
        assert!(shared.0 == per_group.0, "{name}: the images differ");
        assert_eq!(shared.1, per_group.1, "{name}: the rays differ");
        assert!(
            shared.0 == after_loop.0,
            "{name}: stored after the loop, the image differs"
        );
        assert_eq!(
            shared.1, after_loop.1,
            "{name}: stored after the loop, the rays differ"
        );
        if scene.render.mode == Mode::Raytrace {
            // No unit traced twice, none left out.
            let o = &scene.output;
            assert_eq!(
                shared.1.primary,
                u64::from(o.width * o.height * o.samples),
                "{name}"
            );
        }
    }
}

/// A scene of at most eight materials gets them as specialisation constants (the plan's
/// material_specialisation), every scene above among them; one of more reads them as texels.
/// Whitted's spheres with five more materials, on five small spheres hidden inside its large
/// mirror sphere (no ray reaches them: the mirror is opaque and casts no ray inwards), must match
/// the reference as closely as the scene itself.
#[test]
fn nine_materials_read_as_texels_match_the_reference_tracer() {
    let mut scene = shipped_scene("whitted", 128, 80, 1);
    let red = scene
        .materials
        .iter()
        .position(|m| m.name == "red")
        .unwrap();
    for k in 0..5 {
        let mut m = scene.materials[red].clone();
        m.name = format!("red {k}");
        m.diffuse.y += 0.1 * f64::from(k);
        scene.materials.push(m);
        scene.objects.push(lampa::scene::Object {
            geometry: lampa::scene::Geometry::Sphere {
                center: DVec3::new(-0.3 + 0.15 * f64::from(k), 1.2, -1.8),
                radius: 0.05,
                segments: 16,
            },
            material: Some(scene.materials.len() - 1),
            transform: Default::default(),
        });
    }
    assert_eq!(scene.materials.len(), 9);
    assert_eq!(common::planned_constant(&scene, "MATERIAL_CONSTANTS"), 0);
    check_compared("whitted with nine materials", against_reference_of(scene));
}

/// Each invocation traces several pixels' samples in turn (trace.glsl's trace_items): at a size
/// that fills no workgroup's columns or rows, with four samples, every pixel must still get the
/// mean of its own four, and no item past the image's edge may be traced or counted.
#[test]
fn four_samples_at_a_size_no_workgroup_divides_match_the_reference_tracer() {
    check_against_reference_at("glass", 99, 70, 4);
}

/// The trace kernels take their rows of workgroups in a golden-ratio stride order, not the
/// image's (trace.glsl's trace_group_begin, the stride from src/passes/trace.rs's row_stride), so
/// that each of lavapipe's threads gets rows from all over the image: the order must still give
/// every row to exactly one workgroup. Rows of workgroups are 8 pixels high: 6 rows (the last one
/// partial) take the stride search two steps (3 and 4 share factors with 6), 30 rows one (18
/// shares 6 with 30). A row traced twice or not at all leaves its pixels black against the
/// reference's, or counts its rays twice.
#[test]
fn rows_of_workgroups_out_of_image_order_cover_every_pixel_once() {
    for (width, height) in [(24, 6 * 8 - 5), (16, 30 * 8)] {
        let (diffs, gpu, cpu, _, _) = against_reference("whitted", width, height, 1);
        // The GPU counts a primary ray for each pixel it traces: a row traced twice adds its
        // pixels again, a row left out takes them away.
        assert_eq!(
            gpu[0],
            u64::from(width * height),
            "{width}x{height}: primary rays"
        );
        assert_eq!(gpu[0], cpu[0], "{width}x{height}: primary rays");
        // A row left out is black, the target's clear colour: 8 of the image's rows, over 3% of
        // either image; elsewhere the two differ by f32 rounding (as in
        // check_against_reference_at; these narrow images have relatively more grazing
        // pixels, so its mean bound does not hold here).
        let p99 = diffs[diffs.len() * 99 / 100];
        assert!(
            p99 < 1e-5,
            "{width}x{height}: 99th percentile difference {p99}"
        );
    }
}

/// Two walls facing the camera, red at depth 1 and green at depth 5, against a blue background,
/// with the given clip planes, in `mode`; lit by ambient light alone, so every pixel is exactly
/// one of the three colours.
fn clipped_walls(near: f64, far: f64, mode: &str) -> Scene {
    scenes::scene_file(
        &format!(
            r#"
[output]
width = 16
height = 12
background = [0, 0, 1]

[camera]
eye = [0, 0, 0]
target = [0, 0, -1]
fov_y = 30
near = {near}
far = {far}

[lighting]
ambient = [1, 1, 1]

[render]
mode = "{mode}"

[[material]]
name = "red"
ambient = [1, 0, 0]
diffuse = [0, 0, 0]

[[material]]
name = "green"
ambient = [0, 1, 0]
diffuse = [0, 0, 0]

[[object]]
plane = {{ center = [0, 0, -1], normal = [0, 0, 1], size = [10, 10] }}
material = "red"

[[object]]
plane = {{ center = [0, 0, -5], normal = [0, 0, 1], size = [40, 40] }}
material = "green"
"#
        ),
        &[],
    )
}

#[test]
fn primary_rays_are_clipped_by_the_near_and_far_planes_as_the_raster_pass() {
    // (near, far, the colour every pixel shows). The walls are perpendicular to the view, so
    // each lies at one depth; the corner rays meet them 1.095 times further along than the
    // centre ray (fov 30 at 4:3), so a clip by distance instead of depth would show red corners at
    // near 1.01 and blue corners at far 5.2.
    let cases = [
        (0.5, 10.0, 0),
        (1.01, 10.0, 1),
        (1.01, 5.2, 1),
        (2.0, 4.0, 2),
        (0.5, 0.9, 2),
    ];
    let ctx = common::context();
    for (near, far, want) in cases {
        for mode in ["raytrace", "hybrid"] {
            let scene = clipped_walls(near, far, mode);
            let reference = (mode == "raytrace").then(|| {
                lampa::reference::trace::RayTracer::new(&scene, 0.0).image(&Default::default())
            });
            let mut renderer = lampa::Renderer::new(ctx.clone(), scene).unwrap();
            let frame = renderer.render(0.0).unwrap();
            for (i, p) in frame.pixels.iter().enumerate() {
                let colour = p.to_array();
                assert!(
                    (colour[want] - 1.0).abs() < 1e-3
                        && (0..3).all(|c| c == want || colour[c].abs() < 1e-3),
                    "{mode}, near {near}, far {far}: pixel {i} is {p:?}, not channel {want}"
                );
                if let Some(r) = &reference {
                    let r = r.radiance[i].to_array();
                    assert!(
                        (r[want] - 1.0).abs() < 1e-9,
                        "reference, near {near}, far {far}: pixel {i} is {r:?}"
                    );
                }
            }
        }
    }
    common::assert_no_validation_messages(&ctx);
}

/// bench's `walk` counts what the kernel's tree walks do: its node and primitive tests over a
/// frame of the bunny (a mesh in a tree, the floor a record beside it) are those of the walk's CPU
/// twin (`lampa::bvh::traverse`, the same test, order and stack) over the reference tracer's ray
/// tree, and its loops' lane slots hold every test. A count in the wrong loop or kind, or one
/// that counts waiting lanes as work, moves a count by far more than the margin.
#[test]
fn the_walk_counts_are_the_work_of_the_walks_cpu_twin() {
    use lampa::bvh::traverse::{self, Work};
    let scene = shipped_scene("bunny", 96, 72, 1);
    let tracer = lampa::reference::trace::RayTracer::new(&scene, 0.0);
    let ctx = common::context();
    let mut renderer = lampa::Renderer::with_options(ctx.clone(), scene, counting()).unwrap();
    renderer.render(0.0).unwrap();
    common::assert_no_validation_messages(&ctx);
    let walk = renderer.timings()[0].rays.clone().unwrap().walk;
    let bvh = renderer
        .plan()
        .bvh
        .clone()
        .expect("the bunny is traced over a tree");
    assert!(
        bvh.beside.is_some(),
        "the floor is a record beside the tree"
    );
    // The twin counts the records beside the tree among its primitives; the kernel's loops
    // count the tree's.
    let listed = u64::from(bvh.listed().iter().sum::<u32>());
    let mut cpu = [(0u64, 0u64); 2];
    for ray in tracer.ray_tree(&Default::default()) {
        let start = ray.origin + ray.t_min * ray.dir;
        let (o, d, t_max) = (start.as_vec3(), ray.dir.as_vec3(), ray.t_max - ray.t_min);
        let mut work = Work::default();
        let q = if ray.kind == lampa::reference::RayKind::Shadow {
            traverse::any(&bvh, o, d, t_max, &mut work);
            1
        } else {
            traverse::closest(&bvh, o, d, t_max, &mut work);
            0
        };
        cpu[q].0 += u64::from(work.nodes);
        cpu[q].1 += u64::from(work.primitives) - listed;
    }
    for (name, gpu, (nodes, primitives)) in [
        ("closest", walk.closest, cpu[0]),
        ("shadow", walk.shadow, cpu[1]),
    ] {
        // The kernel's rays are the reference's to f32 rounding (measured on lavapipe: every
        // count equal); another driver's rounding (a fused multiply-add) can move a spawn point
        // or a grazing reflection into another box: 1%.
        for (what, g, c) in [
            ("nodes", gpu.nodes, nodes),
            ("primitives", gpu.primitives, primitives),
        ] {
            assert!(
                (g as f64 - c as f64).abs() <= 0.01 * c as f64 && c > 100,
                "{name} {what}: kernel {g}, CPU twin {c}"
            );
        }
        assert!(gpu.node_slots >= gpu.nodes && gpu.primitive_slots >= gpu.primitives);
        // A slot is a lane of a turn some lane works in, and half or more of them work
        // (measured: 52-54% of the node loop's and 38-39% of the primitive loop's here, 82% and
        // 69-70% at the scene's 640x480); a quarter.
        assert!(
            gpu.node_slots <= 4 * gpu.nodes && gpu.primitive_slots <= 4 * gpu.primitives,
            "{name}: {gpu:?}"
        );
    }
}
