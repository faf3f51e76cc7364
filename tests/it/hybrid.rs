//! hybrid mode end to end, under validation (synchronisation validation on): the G-buffer pass,
//! the hybrid trace pass and their barriers. The GPU image is held to the f64 reference of the
//! same semantics (`reference::hybrid_image`: the surfaces as rasterised, the primary surface lit
//! as the raster pass lights it) on the shipped traced scenes, per pixel and shading mode, and to
//! raytrace mode's image (exact spheres) by ꟻLIP, where only the tessellation differs.

use crate::common;
use crate::common::scenes::{self, Ball, Glass, Stage};

use lampa::compare::{compare_frames, Metric};
use lampa::scene::{Mode, Scene, Shading};

fn shipped(name: &str, mode: Mode, shading: Shading) -> Scene {
    let mut scene = scenes::shipped(name);
    scene.output.width = 96;
    scene.output.height = 72;
    scene.output.samples = 1;
    scene.render.mode = mode;
    scene.render.shading = shading;
    scene
}

fn render(scene: Scene) -> (lampa::Frame, Vec<String>) {
    let ctx = common::context();
    let mut renderer = lampa::Renderer::new(ctx.clone(), scene).unwrap();
    let passes = renderer
        .plan()
        .passes
        .iter()
        .map(|p| p.name.clone())
        .collect();
    let frame = renderer.render(0.0).unwrap();
    common::assert_no_validation_messages(&ctx);
    for (i, p) in frame.pixels.iter().enumerate() {
        assert!(p.is_finite(), "pixel {i} is {p:?}");
    }
    (frame, passes)
}

/// Per-pixel errors of `got` against `want` (largest channel), sorted.
fn errors(got: &lampa::Frame, want: &lampa::Frame) -> Vec<f64> {
    let mut e: Vec<f64> = got
        .pixels
        .iter()
        .zip(&want.pixels)
        .map(|(g, w)| (g.as_dvec3() - w.as_dvec3()).abs().max_element())
        .collect();
    e.sort_by(f64::total_cmp);
    e
}

fn check_against_reference(name: &str, shading: Shading) {
    let scene = shipped(name, Mode::Hybrid, shading);
    let want = lampa::reference::hybrid_image(&scene, 0.0, &Default::default());
    let (got, passes) = render(scene);
    assert_eq!(passes, ["gbuffer", "trace", "readback"]);
    let e = errors(&got, &want);
    let n = e.len();
    let p99 = e[n * 99 / 100];
    let mean = e.iter().sum::<f64>() / n as f64;
    let far = e.iter().filter(|&&x| x > 0.01).count();
    // Same surfaces and rays: f32 against f64 and the G-buffer's snorm16 octahedral normals,
    // amplified by shininess up to 300 (measured on these scenes at 96x72: p99 at most 2.2e-5).
    assert!(
        p99 <= 1e-4,
        "{name} {shading:?}: 99th percentile error {p99}"
    );
    // A few pixels on a triangle edge, where the rasteriser's coverage and the reference's
    // ray/triangle test at the pixel centre pick different triangles, differ by a whole
    // colour, and 64 mirror bounces spread such a choice (measured: mean at most 4.7e-5, at
    // most 0.2% of the pixels off by more than 0.01, all in the mirrors scene).
    assert!(mean <= 2e-4, "{name} {shading:?}: mean error {mean}");
    assert!(
        far * 200 <= n,
        "{name} {shading:?}: {far} of {n} pixels off by more than 0.01"
    );
}

#[test]
fn hybrid_matches_the_reference() {
    for name in ["whitted", "glass", "mirrors"] {
        for shading in [Shading::Pixel, Shading::Vertex] {
            check_against_reference(name, shading);
        }
    }
}

/// Hybrid's trace kernel takes its rows of workgroups out of image order as raytrace's does
/// (raytrace.rs's rows_of_workgroups_out_of_image_order_cover_every_pixel_once says why and
/// which sizes): every row must still be traced once.
#[test]
fn hybrid_rows_of_workgroups_out_of_image_order_cover_every_pixel_once() {
    for (width, height) in [(24, 6 * 8 - 5), (16, 30 * 8)] {
        let mut scene = shipped("whitted", Mode::Hybrid, Shading::Pixel);
        scene.output.width = width;
        scene.output.height = height;
        let want = lampa::reference::hybrid_image(&scene, 0.0, &Default::default());
        let e = errors(&render(scene).0, &want);
        // A row left out keeps the target's clear colour in 8 of the image's rows, over 3% of
        // either image, where the reference has at least the floor's ambient 0.03 or the sky's
        // 0.3. Elsewhere the two differ as in check_against_reference (measured p99 at the
        // earlier 32-pixel rows' sizes: 1.0e-4; narrow images have relatively more edge pixels
        // than 96 x 72).
        let p99 = e[e.len() * 99 / 100];
        assert!(p99 <= 1e-2, "{width}x{height}: 99th percentile error {p99}");
    }
}

#[test]
fn hybrid_agrees_with_raytrace() {
    for name in ["whitted", "glass", "mirrors"] {
        // Raytrace's primary surface has V = -dir, hybrid's the raster pass's infinite viewer; a
        // local viewer makes them the same, leaving only the tessellated spheres of hybrid.
        let local = |mode| {
            let mut scene = shipped(name, mode, Shading::Pixel);
            scene.lighting.local_viewer = true;
            render(scene).0
        };
        let (hybrid, raytrace) = (local(Mode::Hybrid), local(Mode::Raytrace));
        // Measured mean FLIP at 96x72 with the shipped segment counts: at most 0.0038 (facet
        // silhouettes and the facets seen in mirrors and through glass); a missing reflection or
        // shadow gives several times 0.01.
        let c = compare_frames(&hybrid, &raytrace, Metric::Flip { max_mean: 0.01 }).unwrap();
        assert!(c.passed, "{name}: hybrid against raytrace: {}", c.summary());
    }
}

#[test]
fn auto_picks_hybrid_for_traced_scenes_and_raster_otherwise() {
    let caps = lampa::plan::DeviceCaps::unlimited();
    for (name, want) in [("whitted", "hybrid"), ("materials", "raster")] {
        let scene = shipped(name, Mode::Auto, Shading::Pixel);
        let world = lampa::scene::tessellate::build_world(&scene);
        let plan = lampa::plan::plan(&scene, &caps, &world).unwrap();
        assert_eq!(plan.mode, want, "{name}");
        let traced = plan.passes.iter().any(|p| p.name == "trace");
        assert_eq!(traced, want == "hybrid", "{name}");
        assert_eq!(plan.bvh.is_some(), want == "hybrid", "{name}");
    }
}

#[test]
fn no_plan_builds_everything_and_renders_the_same_image() {
    let ctx = common::context();
    let keep = lampa::plan::PlanOptions {
        keep_everything: true,
        ..Default::default()
    };
    // Raytrace mode plans the shipped scenes' few exact primitives as a list; --no-plan walks
    // the tree over the same records.
    for (name, mode) in [
        ("whitted", Mode::Hybrid),
        ("glass", Mode::Hybrid),
        ("whitted", Mode::Raytrace),
    ] {
        let (planned, _) = render(shipped(name, mode, Shading::Pixel));
        let scene = shipped(name, mode, Shading::Pixel);
        let mut renderer = lampa::Renderer::with_options(ctx.clone(), scene, keep).unwrap();
        let spec: std::collections::HashMap<_, _> = renderer
            .plan()
            .passes
            .iter()
            .find(|p| p.name == "trace")
            .unwrap()
            .specialisation
            .iter()
            .map(|c| (c.name.clone(), c.value))
            .collect();
        assert_eq!(spec["HAS_REFRACTION"], 1);
        assert_eq!(spec["HAS_EXACT_FRESNEL"], 1);
        assert_eq!(spec["HAS_SPOT"], 1);
        assert_eq!(spec["LIST_SPHERES"], 0, "{name}: --no-plan walks the tree");
        let scene = shipped(name, mode, Shading::Pixel);
        let world = lampa::scene::tessellate::build_world(&scene);
        let planned_list = lampa::plan::plan(&scene, &lampa::plan::DeviceCaps::unlimited(), &world)
            .unwrap()
            .bvh
            .unwrap()
            .list;
        // Whitted's four spheres and floor; hybrid traces the tessellated spheres' triangles.
        let want = (mode == Mode::Raytrace).then_some([0, 4, 1]);
        assert_eq!(planned_list, want, "{name} {mode:?}");
        let full = renderer.render(0.0).unwrap();
        common::assert_no_validation_messages(&ctx);
        // The same arithmetic on every path a material takes; only dead code differs, which
        // the compiler may schedule differently (f32 reassociation at most a few ulps).
        let e = errors(&full, &planned);
        assert!(
            e[e.len() - 1] <= 1e-5,
            "{name}: largest difference {}",
            e[e.len() - 1]
        );
    }
    // A raster scene under --no-plan gets hybrid's machinery: the measurement's baseline.
    let scene = shipped("materials", Mode::Auto, Shading::Pixel);
    let world = lampa::scene::tessellate::build_world(&scene);
    let caps = lampa::plan::DeviceCaps::unlimited();
    let p = lampa::plan::plan_with(&scene, &caps, &world, keep).unwrap();
    assert_eq!(p.mode, "hybrid");
    assert_eq!(p.lights.len(), scene.lights.len());
    assert_eq!(p.materials.len(), scene.materials.len());
}

/// The stability cases' scene, the shared stage (`common::scenes`) at 64 x 48 in hybrid mode: a
/// floor, a mirror wall, a glass ball of index `ior` with a smaller glass ball inside (nested
/// glass), a red ball without highlight, shadows at depth 8; scaled by `s`, moved by `offset`
/// along every axis, the key light `intensity` times brighter, the eye at `eye`.
struct Case {
    label: &'static str,
    s: f64,
    offset: f64,
    ior: f64,
    intensity: f64,
    eye: [f64; 3],
}

fn case_scene(c: &Case) -> Scene {
    let stage = Stage {
        eye: c.eye,
        // Nearer than the stage's 0.1, as these cases were written and their bound measured.
        clip: Some((0.01, 100.0)),
        mode: Some("hybrid"),
        max_depth: 8,
        glass: Some(Glass {
            ior: c.ior,
            highlight: true,
        }),
        red_highlight: false,
        balls: vec![
            Ball::GLASS,
            // Nested in the first.
            Ball {
                radius: 0.3,
                ..Ball::GLASS
            },
            Ball::RED,
        ],
        scale: c.s,
        offset: glam::DVec3::splat(c.offset),
        ..Stage::new(64, 48)
    };
    scenes::scene_file(&stage.toml(&stage.key_light(Some(c.intensity))), &[])
}

#[test]
fn stability_cases_are_finite_and_match_the_reference() {
    let outside = [0.0, 2.0, 5.0];
    // Inside the big glass ball, outside the small one.
    let inside = [-0.7, 0.75, 0.75];
    let base = Case {
        label: "",
        s: 1.0,
        offset: 0.0,
        ior: 1.5,
        intensity: 1.0,
        eye: outside,
    };
    let cases = [
        Case {
            label: "ior 1",
            ior: 1.0,
            ..base
        },
        Case {
            label: "ior 1.0001",
            ior: 1.0001,
            ..base
        },
        Case {
            label: "ior 10",
            ior: 10.0,
            ..base
        },
        // Less dense than air: total internal reflection on the way in.
        Case {
            label: "ior 0.5 (TIR)",
            ior: 0.5,
            ..base
        },
        Case {
            label: "camera inside glass",
            eye: inside,
            ..base
        },
        Case {
            label: "moved 1e5",
            offset: 1e5,
            ..base
        },
        Case {
            label: "moved 1e6",
            offset: 1e6,
            ..base
        },
        Case {
            label: "scaled 1e-4",
            s: 1e-4,
            ..base
        },
        Case {
            label: "scaled 1e4",
            s: 1e4,
            ..base
        },
        Case {
            label: "light 1e6",
            intensity: 1e6,
            ..base
        },
    ];
    for c in &cases {
        let scene = case_scene(c);
        let want = lampa::reference::hybrid_image(&scene, 0.0, &Default::default());
        let (got, _) = render(scene);
        let mut far = 0usize;
        for (g, w) in got.pixels.iter().zip(&want.pixels) {
            let (g, w) = (g.as_dvec3(), w.as_dvec3());
            assert!(w.is_finite(), "{}: the reference is not finite", c.label);
            // Relative above 1, so the 1e6 light is judged by its own scale.
            if (g - w).abs().max_element() > 0.01 * w.max_element().max(1.0) {
                far += 1;
            }
        }
        let n = got.pixels.len();
        // Edge pixels only (coverage against the pixel-centre ray test, spread by glass and the
        // mirror); a wrong spawn, acne or a NaN path shows as whole regions.
        assert!(far * 50 <= n, "{}: {far} of {n} pixels differ", c.label);
    }
}
