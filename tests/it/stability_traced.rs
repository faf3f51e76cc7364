//! The traced modes' stability suite (issue 9 point 5), the cases hybrid.rs and raytrace.rs do not
//! already cover: grazing rays, a light of 10^6 through the binary's EXR and PNG, 1024 lights with
//! shadows, degenerate triangles and zero normals in an OBJ, hybrid's sub-pixel samples, and the
//! traced rungs of `report`. Each image is rendered on the GPU under validation (synchronisation
//! validation on), read back as f32, and held to the f64 reference of the same mode
//! (`reference::trace_image` for raytrace, `reference::hybrid_image` for hybrid).

use crate::common;
use crate::common::scenes::{self, Ball, Stage};

use lampa::scene::{Mode, Scene, Shading};
use lampa::Frame;

fn with_mode(scene: &Scene, mode: Mode) -> Scene {
    let mut s = scene.clone();
    s.render.mode = mode;
    s
}

/// The GPU's image of `scene` (in its own mode) under validation; fails on any non-finite pixel.
fn gpu(scene: &Scene) -> Frame {
    let ctx = common::context();
    let mut renderer = lampa::Renderer::new(ctx.clone(), scene.clone()).unwrap();
    let want = match scene.render.mode {
        Mode::Hybrid => "gbuffer",
        Mode::Raytrace => "trace",
        m => panic!("not a traced mode: {m:?}"),
    };
    assert_eq!(renderer.plan().passes[0].name, want);
    let frame = renderer.render(0.0).unwrap();
    common::assert_no_validation_messages(&ctx);
    for (i, p) in frame.pixels.iter().enumerate() {
        assert!(p.is_finite(), "pixel {i} is {p:?}");
    }
    frame
}

/// The f64 reference image of `scene` in its own mode, checked finite.
fn reference(scene: &Scene) -> Frame {
    let options = lampa::reference::trace::TraceOptions::default();
    let frame = match scene.render.mode {
        Mode::Hybrid => lampa::reference::hybrid_image(scene, 0.0, &options),
        Mode::Raytrace => lampa::reference::trace_image(scene, 0.0, &options),
        m => panic!("not a traced mode: {m:?}"),
    };
    for (i, p) in frame.pixels.iter().enumerate() {
        assert!(p.is_finite(), "reference pixel {i} is {p:?}");
    }
    frame
}

/// How far a GPU pixel is from its reference pixel: the largest channel difference, relative above
/// 1 so that a bright light is judged by its own scale.
fn error(got: glam::Vec3, want: glam::Vec3) -> f64 {
    let (g, w) = (got.as_dvec3(), want.as_dvec3());
    (g - w).abs().max_element() / w.abs().max_element().max(1.0)
}

/// What [`agreement`] measured.
#[derive(Debug)]
struct Agreement {
    /// Mean of [`error`] over the image.
    mean: f64,
    /// Pixels whose [`error`] exceeds 0.01 (one sRGB step is about 0.004 at mid-grey).
    off: usize,
    /// Speckles: pixels off the reference by more than [`SPECKLE`] and off every one of their
    /// eight neighbours (in the GPU image) by more than that too.
    speckles: Vec<(u32, u32)>,
    /// Pixels.
    n: usize,
}

/// A speckle's size: a black or white dot (NaN path, acne, a ray through a crack) differs from
/// its surroundings by a large part of the image's range. A tenth of it is far above the f32
/// noise of these scenes (below 1e-3) and below any dot a viewer would see.
const SPECKLE: f64 = 0.1;

/// Whether pixel (x, y) of `f` differs from every one of its neighbours (eight, fewer at the
/// border) by more than [`SPECKLE`].
fn stands_out(f: &Frame, x: u32, y: u32) -> bool {
    let at = |x: u32, y: u32| f.pixels[(y * f.width + x) as usize];
    let xs = x.saturating_sub(1)..=(x + 1).min(f.width - 1);
    let ys = y.saturating_sub(1)..=(y + 1).min(f.height - 1);
    ys.flat_map(|ny| xs.clone().map(move |nx| (nx, ny)))
        .filter(|&p| p != (x, y))
        .all(|(nx, ny)| error(at(x, y), at(nx, ny)) > SPECKLE)
}

/// The pixels of `f` that stand out from all their neighbours: dots, where nothing in the scene
/// is a pixel wide.
fn isolated(f: &Frame) -> Vec<(u32, u32)> {
    (0..f.height)
        .flat_map(|y| (0..f.width).map(move |x| (x, y)))
        .filter(|&(x, y)| stands_out(f, x, y))
        .collect()
}

fn agreement(got: &Frame, want: &Frame) -> Agreement {
    assert_eq!((got.width, got.height), (want.width, want.height));
    let mut sum = 0.0;
    let mut off = 0;
    let mut speckles = Vec::new();
    for y in 0..got.height {
        for x in 0..got.width {
            let i = (y * got.width + x) as usize;
            let e = error(got.pixels[i], want.pixels[i]);
            sum += e;
            if e > 0.01 {
                off += 1;
            }
            if e > SPECKLE && stands_out(got, x, y) {
                speckles.push((x, y));
            }
        }
    }
    let n = got.pixels.len();
    Agreement {
        mean: sum / n as f64,
        off,
        speckles,
        n,
    }
}

/// Renders `scene` in hybrid and raytrace mode and holds each to its reference: no speckle, at
/// most half a percent of the pixels off by more than 0.01, a mean error at most 1e-4.
///
/// Both sides trace the same surfaces along the same rays (hybrid's reference the tessellated
/// spheres the raster pass draws), so they differ by f32 rounding carried through the bounces and
/// by the G-buffer's 16-bit normals: measured means of 3e-8 to 3e-6 and no pixel off by 0.01 in
/// these scenes. The half percent is hybrid.rs's room for a triangle-edge pixel where the
/// rasteriser's coverage and the reference's ray test pick different triangles; a NaN path,
/// acne, a missing reflection or a wrong Fresnel term moves whole regions and fails both bounds.
fn check_both_modes(label: &str, scene: &Scene) {
    for mode in [Mode::Hybrid, Mode::Raytrace] {
        let s = with_mode(scene, mode);
        let (got, want) = (gpu(&s), reference(&s));
        let a = agreement(&got, &want);
        eprintln!("{label} {mode:?}: {a:?}");
        assert!(
            a.speckles.is_empty(),
            "{label} {mode:?}: speckles at {:?}",
            a.speckles
        );
        assert!(
            a.off * 200 <= a.n,
            "{label} {mode:?}: {} of {} pixels off",
            a.off,
            a.n
        );
        assert!(a.mean <= 1e-4, "{label} {mode:?}: mean error {}", a.mean);
    }
}

/// check_both_modes's bounds, for an image already compared: no speckle, at most one pixel in
/// 200 off by 0.01, and a mean error under 1e-4.
fn assert_within_bounds(label: &str, a: &Agreement) {
    assert!(
        a.speckles.is_empty(),
        "{label}: speckles at {:?}",
        a.speckles
    );
    assert!(a.off * 200 <= a.n, "{label}: {a:?}");
    assert!(a.mean < 1e-4, "{label}: {a:?}");
}

/// A camera 0.02 above a Fresnel floor (a dielectric of index 1.5, which reflects almost all of a
/// ray that grazes it) looking 20 units ahead through a 2-degree view: every floor pixel meets
/// it at 89 degrees or more, the centre row at 89.94 and the rows by the horizon beyond 89.99. A
/// glass ball and a red ball stand on the floor, their silhouettes grazed by the rays beside
/// them; a glass pane stands edge-on beside the view axis (the rays that cross it meet it at 89.6
/// degrees and more); a point light sits 0.01 above the floor far to the side and a directional
/// light skims it at 0.06 degrees.
const GRAZING: &str = r#"
[output]
width = 64
height = 48
background = [0.2, 0.3, 0.5]
[camera]
eye = [0, 0.02, 0]
target = [0, 0, -20]
fov_y = 2
near = 0.001
far = 1000
[lighting]
ambient = [0.1, 0.1, 0.1]
[render]
shadows = true
max_depth = 6
[[light]]
type = "point"
position = [30, 0.01, -25]
[[light]]
type = "directional"
direction = [-1, -0.001, 0]
diffuse = [0.5, 0.5, 0.5]
[[material]]
name = "floor"
diffuse = [0.2, 0.2, 0.2]
specular = [0.5, 0.5, 0.5]
shininess = 50
ior = 1.5
[[material]]
name = "glass"
diffuse = [0, 0, 0]
specular = [0.5, 0.5, 0.5]
shininess = 100
ior = 1.5
transparent = true
fresnel = "exact"
[[material]]
name = "red"
diffuse = [0.8, 0.1, 0.1]
[[material]]
name = "pane"
diffuse = [0, 0, 0]
ior = 1.5
transparent = true
[[object]]
plane = { center = [0, 0, -200], normal = [0, 1, 0], size = [400, 400] }
material = "floor"
[[object]]
sphere = { center = [-0.1, 0.3, -20], radius = 0.3 }
material = "glass"
[[object]]
plane = { center = [0.08, 0.5, -16], normal = [1, 0, 0], size = [8, 1] }
material = "pane"
[[object]]
sphere = { center = [0.35, 0.2, -22], radius = 0.2 }
material = "red"
"#;

#[test]
fn grazing_rays_are_finite_without_speckle_and_match_the_reference() {
    let scene = scenes::scene_file(GRAZING, &[]);
    check_both_modes("grazing", &scene);
}

/// A bright ball on a dark background over a mirror floor: every silhouette pixel's value is the
/// fraction of its samples that hit the ball, so a sample pattern mirrored about the pixel centre
/// shows on every edge that is not axis-aligned (Vulkan's 8-sample pattern is not symmetric).
const EDGES: &str = r#"
[output]
width = 48
height = 36
[camera]
eye = [0, 1, 4]
target = [0, 0.5, 0]
[lighting]
ambient = [0, 0, 0]
[render]
max_depth = 2
[[light]]
type = "point"
position = [2, 4, 3]
[[material]]
name = "bright"
diffuse = [0, 0, 0]
emission = [1, 1, 1]
[[material]]
name = "mirror"
diffuse = [0, 0, 0]
reflectance = [0.5, 0.5, 0.5]
[[object]]
sphere = { center = [0, 0.8, 0], radius = 0.7, segments = 32 }
material = "bright"
[[object]]
plane = { center = [0, 0, 0], normal = [0, 1, 0], size = [8, 8] }
material = "mirror"
"#;

/// Issue 9 point 5: hybrid's samples are jittered G-buffer passes, and the reference traces the
/// same sub-pixel positions (`reference::sample_offsets`). The G-buffer pass's projection moved
/// the image by the offset, which samples the scene at minus the offset: the 2- and 4-sample
/// patterns are symmetric about the pixel centre and hid it, the 8-sample one is not.
#[test]
fn hybrid_samples_are_the_references_sub_pixel_positions() {
    let base = scenes::scene_file(EDGES, &[]);
    for samples in [4, 8] {
        let mut scene = with_mode(&base, Mode::Hybrid);
        scene.output.samples = samples;
        let got = gpu(&scene);
        let want = reference(&scene);
        let a = agreement(&got, &want);
        eprintln!("samples {samples}: {a:?}");
        // The same tessellated ball at the same sample points: only a sample that lands on a
        // triangle edge can go either way (measured: identical images at 4 and 8 samples).
        // Mirrored samples put 40 of the 48 x 36 pixels off by an eighth or more at 8.
        assert!(
            a.off * 200 <= a.n,
            "samples {samples}: {} of {} pixels off",
            a.off,
            a.n
        );
        assert!(a.mean < 1e-3, "samples {samples}: mean error {}", a.mean);
    }
}

/// The shared stage (`common::scenes`) at 24 x 16 with two red balls under `count` lights with
/// shadows, from further down than its default camera's clip planes allow: a 32-wide grid of
/// point, spot and directional lights in turn, each 2/`count` of the light, so the sum stays near
/// one and every light's term and shadow ray counts. The first row lies in the mirror's plane,
/// along and beside its top edge (lights on a surface).
fn many_lights(count: usize) -> Scene {
    let stage = Stage {
        target: [0.0, 0.5, 0.0],
        clip: None,
        ambient: 0.05,
        max_depth: 3,
        glass: None,
        // Two red balls, the first where the stage's glass ball stands.
        balls: vec![
            Ball {
                material: "red",
                ..Ball::GLASS
            }
            .segments(16),
            Ball {
                center: [0.9, 0.5, -0.4],
                radius: 0.5,
                ..Ball::RED
            }
            .segments(16),
        ],
        // 32 rows: every lane has a pixel for each of the four items it would take at the
        // plan's usual TRACE_ITEMS_PER_LANE, so the test fails (a speckle, lavapipe's loop limit)
        // unless the plan gives such a scene one item a lane (plan::MANY_SHADOWED_LIGHTS).
        ..Stage::new(24, 32)
    };
    let mut text = String::new();
    let share = 2.0 / count as f64;
    for i in 0..count {
        let (gx, gz) = ((i % 32) as f64, (i / 32) as f64);
        let (x, z) = (gx * 0.25 - 4.0, gz * 0.25 - 2.0);
        let colour = format!("[{share}, {share}, {share}]");
        let kind = match i % 3 {
            0 => format!("type = \"point\"\nposition = [{x}, 4, {z}]"),
            1 => format!(
                "type = \"spot\"\nposition = [{x}, 3, {z}]\naim_at = [0, 0, 0]\ncutoff = 40\n\
                 exponent = 2"
            ),
            _ => format!(
                "type = \"directional\"\ndirection = [{}, -1, {}]",
                -x * 0.1,
                -z * 0.1
            ),
        };
        text += &format!("[[light]]\n{kind}\ndiffuse = {colour}\nspecular = {colour}\n");
    }
    scenes::scene_file(&stage.toml(&text), &[])
}

#[test]
fn a_thousand_lights_with_shadows_match_the_reference() {
    // Raytrace reads its lights from a storage buffer: 1024 on any device.
    let scene = with_mode(&many_lights(1024), Mode::Raytrace);
    let (got, want) = (gpu(&scene), reference(&scene));
    let a = agreement(&got, &want);
    eprintln!("1024 lights Raytrace: {a:?}");
    // The shadows are there to be got right: without them a tenth of the image or more changes.
    let mut unshadowed = scene.clone();
    unshadowed.render.shadows = false;
    let lit = agreement(&want, &reference(&unshadowed)).off;
    assert!(lit * 10 >= want.pixels.len(), "{lit} pixels shadowed");
    // 1024 f32 terms summed against f64 ones (relative 1e-7 each) on the same exact spheres and
    // planes (measured: mean 2.7e-7, no pixel off by 0.01); a lost or doubled light or shadow is
    // 2e-3 a light, and a whole row of them moves pixels by several hundredths.
    assert!(a.speckles.is_empty(), "speckles at {:?}", a.speckles);
    assert_eq!(a.off, 0, "{a:?}");
    assert!(a.mean < 1e-5, "{a:?}");

    // Hybrid with pixel shading: the G-buffer pass reads no lights, the trace pass reads them
    // from a storage buffer, so 1024 renders on any device.
    let scene = with_mode(&many_lights(1024), Mode::Hybrid);
    assert_eq!(scene.render.shading, lampa::Shading::Pixel);
    let (got, want) = (gpu(&scene), reference(&scene));
    let a = agreement(&got, &want);
    eprintln!("1024 lights Hybrid: {a:?}");
    // check_both_modes's bounds (measured: mean 1.4e-6, no pixel off by 0.01).
    assert_within_bounds("1024 lights Hybrid", &a);

    // With vertex shading the G-buffer pass lights the vertices from a uniform buffer, as the
    // raster pass does (README's Limits: maxUniformBufferRange / 112, 585 on lavapipe): where
    // 1024 does not fit it is refused with a usage error.
    let ctx = common::context();
    let light_bytes = std::mem::size_of::<lampa::gpu::types::GpuLight>();
    let fits = ctx.limits().max_uniform_buffer_range as usize / light_bytes;
    let mut gouraud = scene.clone();
    gouraud.render.shading = lampa::Shading::Vertex;
    if fits < 1024 {
        let err = lampa::Renderer::new(ctx.clone(), gouraud).err().unwrap();
        assert_eq!(err.exit_code(), 2, "{err}");
        assert!(err.to_string().contains("use fewer lights"), "{err}");
    }
}

/// One light between two facing mirrors with a glass plane between them: deep enough that no
/// split of the work fits lavapipe's loop limit.
const DEEP_GLASS_BETWEEN_MIRRORS: &str = r#"
[output]
width = 16
height = 16
[camera]
eye = [0, 0, 0.9]
target = [0, 0, -1]
fov_y = 20
[render]
mode = "hybrid"
max_depth = 64
min_weight = 1e-9
shadows = true
[[light]]
type = "point"
position = [0, 0.5, 0]
[[material]]
name = "mirror"
diffuse = [0.02, 0.02, 0.02]
reflectance = [1, 1, 1]
[[material]]
name = "glass"
diffuse = [0.02, 0.02, 0.02]
ior = 1.5
transparent = true
[[object]]
plane = { center = [0, 0, -1], normal = [0, 0, 1], size = [8, 8] }
material = "mirror"
[[object]]
plane = { center = [0, 0, 1], normal = [0, 0, -1], size = [8, 8] }
material = "mirror"
[[object]]
plane = { center = [0, 0, 0], normal = [0, 0, 1], size = [8, 8] }
material = "glass"
"#;

#[test]
fn a_batch_past_lavapipes_loop_limit_is_traced_again_rather_than_lose_rays() {
    // The thousand shadowed lights above at four pixels a lane, which the plan would not choose
    // (plan::MANY_SHADOWED_LIGHTS): on a lavapipe with the loop limiter (DeviceInfo::loop_limiter)
    // their batches run past llvmpipe's 65,535 loop turns, which ended the loops silently and
    // left speckles before trace.glsl's trace_loop_check. Now the frame is rendered again at
    // fewer pixels a lane. Without the limiter the same frames must come out whole as planned.
    let ctx = common::context();
    let limiter = ctx.info().loop_limiter();
    let scene = with_mode(&many_lights(1024), Mode::Hybrid);
    let four = lampa::plan::PlanOptions {
        trace_items_per_lane: Some(4),
        ..Default::default()
    };
    let items = |r: &lampa::Renderer| r.trace_items_per_lane();
    let mut renderer = lampa::Renderer::with_options(ctx.clone(), scene.clone(), four).unwrap();
    assert_eq!(items(&renderer), Some(4));
    let mut got = Vec::new();
    renderer
        .render_sequence(&[0.0, 0.25], |i, frame| {
            got.push((i, frame));
            Ok(())
        })
        .unwrap();
    common::assert_no_validation_messages(&ctx);
    // Each frame once, in order, whole.
    assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), [0, 1]);
    let want = reference(&scene);
    for (i, frame) in &got {
        let a = agreement(frame, &want);
        eprintln!("frame {i}: {a:?}");
        // a_thousand_lights_with_shadows_match_the_reference's bounds for hybrid; the speckles
        // were what the cut loops left.
        assert_within_bounds(&format!("frame {i}"), &a);
    }
    let timings = renderer.timings();
    assert_eq!(timings.iter().map(|t| t.frame).collect::<Vec<_>>(), [0, 1]);
    let fewer = items(&renderer).unwrap();
    match limiter {
        Some(true) => assert!(
            fewer < 4,
            "the renderer fell back to fewer pixels a lane: {fewer}"
        ),
        Some(false) => assert_eq!(fewer, 4, "no loop limit, so no fallback"),
        None => {}
    }

    // Streamed frames are not rendered again: the error, exit status 1, and no frame. Then the
    // stream goes on at half as many pixels a lane (what `lampa view` does), whole again.
    let mut streamed = lampa::Renderer::with_options(ctx.clone(), scene, four).unwrap();
    let result = streamed
        .submit_frame(0.25, None)
        .and_then(|_| streamed.flush());
    common::assert_no_validation_messages(&ctx);
    if limiter.unwrap_or_else(|| result.is_err()) {
        let err = result.expect_err("the loop limit is reported");
        assert!(
            matches!(
                err,
                lampa::Error::LoopLimit {
                    time: 0.25,
                    items_per_lane: 4,
                    light_groups: 1,
                }
            ),
            "{err:?}"
        );
        assert_eq!(err.exit_code(), 1);
        assert!(err.to_string().contains("t = 0.25 s"), "{err}");
        assert!(streamed.latest_frame().unwrap().is_none());
        assert!(streamed.split_trace_work().unwrap());
        assert_eq!(items(&streamed), Some(2));
        // Two frames in flight at once, as a window streams them.
        streamed.submit_frame(0.0, None).unwrap();
        streamed.submit_frame(0.25, None).unwrap();
        let done = streamed.flush().unwrap();
        assert_eq!(done.iter().map(|t| t.time).collect::<Vec<_>>(), [0.0, 0.25]);
        let frame = streamed
            .latest_frame()
            .unwrap()
            .expect("the stream went on")
            .clone();
        common::assert_no_validation_messages(&ctx);
        assert_within_bounds("the stream after halving", &agreement(&frame, &want));
    } else {
        result.unwrap();
    }

    // Past the limit at one pixel a lane too (5120 lights, which the plan gives one): the lights
    // are shared out among dispatches until a batch fits, and the frame is whole. (2560 had been
    // enough until the walks took fewer loop turns: on Mesa 22.3 their batches came to fit within
    // the limit, so this part no longer tested the split there.)
    let scene = with_mode(&many_lights(5120), Mode::Hybrid);
    let mut renderer = lampa::Renderer::new(ctx.clone(), scene.clone()).unwrap();
    assert_eq!(items(&renderer), Some(1));
    assert_eq!(renderer.trace_light_groups(), Some(1));
    let frame = renderer.render(0.5).unwrap();
    common::assert_no_validation_messages(&ctx);
    let groups = renderer.trace_light_groups().unwrap();
    match limiter {
        Some(true) => assert!(groups > 1, "the lights were shared out: {groups}"),
        Some(false) => assert_eq!(groups, 1, "no loop limit, so one dispatch"),
        None => {}
    }
    assert_within_bounds(
        "5120 lights in groups",
        &agreement(&frame, &reference(&scene)),
    );

    // Nothing left to split: one light, and a ray tree no batch of one pixel a lane fits (glass
    // between two facing mirrors to max_depth 64 and a min_weight of 1e-9: the glass splits
    // every ray that crosses it). The error, exit status 1, and no frame. Without a limiter the
    // tree is finite but large (near normal incidence a split keeps 0.04 and 0.96 of the weight,
    // so about a million paths a pixel stay above min_weight), and it is not rendered here.
    if limiter != Some(false) {
        let deep = Scene::from_toml_str(DEEP_GLASS_BETWEEN_MIRRORS).unwrap();
        let mut renderer = lampa::Renderer::new(ctx.clone(), deep).unwrap();
        let mut delivered = 0;
        let result = renderer.render_each(&[0.5], |_, _| {
            delivered += 1;
            Ok(())
        });
        common::assert_no_validation_messages(&ctx);
        if limiter.unwrap_or_else(|| result.is_err()) {
            let err = result.expect_err("the loop limit is reported");
            assert!(
                matches!(
                    err,
                    lampa::Error::LoopLimit {
                        time: 0.5,
                        items_per_lane: 1,
                        light_groups: 1,
                    }
                ),
                "{err:?}"
            );
            assert!(err.to_string().contains("lower render.max_depth"), "{err}");
            assert_eq!(delivered, 0);
            assert!(!renderer.split_trace_work().unwrap());
        } else {
            result.unwrap();
        }
    }

    // Out of range, a plan error.
    let options = lampa::plan::PlanOptions {
        trace_items_per_lane: Some(lampa::plan::MAX_TRACE_ITEMS_PER_LANE + 1),
        ..Default::default()
    };
    let err = lampa::Renderer::with_options(ctx, many_lights(2), options)
        .err()
        .unwrap();
    assert!(
        err.to_string().contains("trace_items_per_lane = 17"),
        "{err}"
    );
}

#[test]
fn a_thousand_lights_in_raster_pixel_shading_match_the_reference() {
    // The fragment stage reads its lights as texels (bindings.glsl's LAMPA_LIGHTS_AS_TEXELS), so
    // more than a uniform buffer holds (585 on lavapipe) render.
    let ctx = common::context();
    let light_bytes = std::mem::size_of::<lampa::gpu::types::GpuLight>();
    assert!(ctx.limits().max_uniform_buffer_range as usize / light_bytes < 1024);
    let scene = with_mode(&many_lights(1024), Mode::Raster);
    assert_eq!(scene.render.shading, lampa::Shading::Pixel);
    let (frame, expected) = common::render_with_reference(&ctx, scene, 0.0);
    common::assert_no_validation_messages(&ctx);
    let (mut worst, mut compared) = (0.0f64, 0);
    for (_, _, got, want) in common::interior_pixels(&frame, &expected) {
        worst = worst.max((got - want).abs().max_element());
        compared += 1;
    }
    eprintln!("1024 lights Raster: {compared} interior pixels, worst {worst:.2e}");
    // The exercise scenes' bound (tests/it/exercise_scenes.rs): 1024 f32 terms against f64 ones
    // stay far below it, and a light read from the wrong texels moves a pixel by its share,
    // 2e-3, or more.
    assert!(worst < 1e-3, "worst interior error {worst:.3e}");
    assert!(compared > (frame.width * frame.height / 2) as usize);
}

/// A mirror panel of two triangles whose vertex normals are partly `vn 0 0 0`, and in front of
/// it: a triangle with a repeated vertex index, one with two vertices at the same position
/// (zero area, a repeated vertex), a triangle 1e-7 high, a needle 1e-7 wide, and a triangle whose
/// normals are all zero (its face normal stands in).
const DEGENERATE_OBJ: &str = "\
v -1 0 0
v 1 0 0
v 1 2 0
v -1 2 0
v 0 1 0.1
v 0.5 1 0.1
v 0 1 0.1
v 0.3 0.5 0.2
v 0.8 0.5 0.2
v 0.55 0.5000001 0.2
v 0.55 1.5 0.2
v -0.5 0.1 0.3
v -0.4999999 0.1 0.3
v -0.2 1.9 0.3
vn 0 0 1
vn 0 0 0
f 1//1 2//1 3//2
f 1//1 3//2 4//2
f 5//1 6//1 7//1
f 5//2 5//2 6//2
f 8//1 9//1 10//1
f 12//1 13//1 14//1
f 8//2 9//2 11//2
";

/// The OBJ twice, as a mirror and as glass, over a floor with a red ball, seen at an angle.
const DEGENERATE_SCENE: &str = r#"
[output]
width = 64
height = 48
background = [0.2, 0.3, 0.5]
[camera]
eye = [1.5, 1.5, 4]
target = [0.8, 0.9, 0]
[lighting]
ambient = [0.1, 0.1, 0.1]
two_side = true
[render]
shadows = true
max_depth = 5
[[light]]
type = "point"
position = [2, 4, 3]
[[material]]
name = "floor"
diffuse = [0.7, 0.7, 0.6]
[[material]]
name = "mirror"
diffuse = [0.1, 0.1, 0.1]
specular = [0.5, 0.5, 0.5]
shininess = 30
reflectance = [0.7, 0.7, 0.7]
[[material]]
name = "glass"
diffuse = [0, 0, 0]
specular = [0.5, 0.5, 0.5]
shininess = 80
ior = 1.5
transparent = true
[[material]]
name = "red"
diffuse = [0.8, 0.1, 0.1]
[[object]]
plane = { center = [0, 0, 0], normal = [0, 1, 0], size = [10, 10] }
material = "floor"
[[object]]
mesh = "degenerate.obj"
material = "mirror"
translate = [0, 0, -1]
[[object]]
mesh = "degenerate.obj"
material = "glass"
translate = [2.2, 0, -0.5]
rotate = [0, -30, 0]
[[object]]
sphere = { center = [0.9, 0.4, 1.2], radius = 0.4, segments = 32 }
material = "red"
"#;

/// Two-sided lighting with back materials, traced: a panel turned away from the camera shows its
/// back material ("inside", green), one behind it facing the camera its front ("outside", red),
/// and the floor and a mirror ball reflect both. The traced materials are specialisation
/// constants here (the plan's material_specialisation), so a hit's back material is picked from
/// them by the front's `back` word, as it was from the material buffer: both modes must match the
/// reference.
const BACK_MATERIALS: &str = r#"
[output]
width = 64
height = 48
background = [0.2, 0.3, 0.5]
[camera]
eye = [0.5, 1.5, 4]
target = [0, 0.6, 0]
[lighting]
ambient = [0.1, 0.1, 0.1]
two_side = true
[render]
shadows = true
max_depth = 3
[[light]]
type = "point"
position = [1, 3, 4]
[[material]]
name = "outside"
diffuse = [0.8, 0.1, 0.1]
back = "inside"
[[material]]
name = "inside"
diffuse = [0.1, 0.7, 0.2]
[[material]]
name = "mirror"
diffuse = [0.05, 0.05, 0.05]
reflectance = [0.8, 0.8, 0.8]
[[material]]
name = "floor"
diffuse = [0.6, 0.6, 0.6]
reflectance = [0.3, 0.3, 0.3]
[[object]]
plane = { center = [0, 0, 0], normal = [0, 1, 0], size = [8, 8] }
material = "floor"
[[object]]
plane = { center = [-0.6, 0.7, 0], normal = [0.3, 0, -1], size = [1, 1.2] }
material = "outside"
[[object]]
sphere = { center = [0.8, 0.5, 0.3], radius = 0.5, segments = 32 }
material = "mirror"
[[object]]
plane = { center = [0.3, 0.8, -1.2], normal = [0, 0, 1], size = [1.2, 1.2] }
material = "outside"
"#;

#[test]
fn back_materials_of_two_sided_lighting_trace_like_the_reference() {
    let scene = scenes::scene_file(BACK_MATERIALS, &[]);
    let traced = with_mode(&scene, Mode::Raytrace);
    assert_eq!(common::planned_constant(&traced, "MATERIAL_CONSTANTS"), 4);
    check_both_modes("back materials", &scene);
}

#[test]
fn degenerate_triangles_and_zero_normals_trace_cleanly() {
    let scene = scenes::scene_file(DEGENERATE_SCENE, &[("degenerate.obj", DEGENERATE_OBJ)]);
    // The BVH is built over the zero-area and sliver triangles too.
    let world = lampa::scene::tessellate::build_world(&scene);
    let caps = lampa::plan::DeviceCaps::unlimited();
    let plan = lampa::plan::plan(&with_mode(&scene, Mode::Raytrace), &caps, &world).unwrap();
    assert!(plan.bvh.is_some());
    check_both_modes("degenerate", &scene);
}

/// The shared stage (`common::scenes`) with one red ball, without highlight, on the floor's
/// centre under a key light of 10^6, in `mode`, as scene-file text (the test writes it for the
/// binary too).
fn bright_scene(mode: &'static str) -> String {
    let stage = Stage {
        clip: None,
        mode: Some(mode),
        max_depth: 4,
        glass: None,
        red_highlight: false,
        balls: vec![Ball {
            center: [0.3, 0.6, 0.0],
            radius: 0.6,
            ..Ball::RED
        }
        .segments(32)],
        ..Stage::new(32, 24)
    };
    stage.toml(&stage.key_light(Some(1e6)))
}

/// `lampa render` with validation on; fails unless it succeeds without a message.
fn lampa_render(dir: &std::path::Path, out: &str) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args(["render", "scene.toml", "-o", out, "--quiet"])
        .current_dir(dir)
        .env("LAMPA_VALIDATION", "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{out}: {stderr}");
    assert!(!stderr.contains("validation"), "{out}: {stderr}");
}

#[test]
fn a_light_of_a_million_keeps_its_value_in_exr_and_clamps_in_png() {
    for mode in ["hybrid", "raytrace"] {
        let dir = tempfile::tempdir().unwrap();
        let text = bright_scene(mode);
        std::fs::write(dir.path().join("scene.toml"), &text).unwrap();
        let scene = scenes::scene_file(&text, &[]);
        let want = reference(&scene);
        let peak = want
            .pixels
            .iter()
            .map(|p| p.max_element())
            .fold(0.0, f32::max);
        assert!(peak > 1e5, "{mode}: the reference peaks at {peak}");

        lampa_render(dir.path(), "x.exr");
        let exr = image::open(dir.path().join("x.exr")).unwrap().to_rgb32f();
        let got = Frame::from_pixels(
            exr.width(),
            exr.height(),
            exr.pixels().map(|p| glam::Vec3::from(p.0)).collect(),
        );
        for (i, p) in got.pixels.iter().enumerate() {
            assert!(p.is_finite(), "{mode}: EXR pixel {i} is {p:?}");
        }
        let a = agreement(&got, &want);
        eprintln!("1e6 light {mode}: {a:?}");
        // Relative to the pixel's own brightness (see `error`): f32 keeps 1e6 to 7 digits and
        // the EXR stores the f32 as computed (measured: mean 1e-7 raytrace, 8e-6 hybrid, no
        // pixel off by 1%); check_both_modes's bounds.
        assert_within_bounds(mode, &a);
        let got_peak = got
            .pixels
            .iter()
            .map(|p| p.max_element())
            .fold(0.0, f32::max);
        assert!(
            (got_peak / peak - 1.0).abs() < 1e-3,
            "{mode}: EXR peaks at {got_peak}, the reference at {peak}"
        );

        lampa_render(dir.path(), "x.png");
        let png = image::open(dir.path().join("x.png")).unwrap().to_rgb8();
        let encoded = lampa::capture::encode_rgb8(&want, scene.output.encoding);
        let (mut clamped, mut dark) = (0, 0);
        for (i, (p, w)) in png.pixels().zip(&want.pixels).enumerate() {
            for c in 0..3 {
                if w[c] >= 1.0 {
                    // Above 1 sRGB encodes past the byte: clamped to 255, never wrapped.
                    assert_eq!(p.0[c], 255, "{mode}: linear {} wrote {}", w[c], p.0[c]);
                    clamped += 1;
                } else if w[c] < 0.5 {
                    // Away from the clamp the bytes are the reference's, to lavapipe's 1 LSB
                    // and an edge pixel's coverage.
                    let e = i32::from(encoded[3 * i + c]);
                    assert!(
                        (i32::from(p.0[c]) - e).abs() <= 2 || error(got.pixels[i], *w) > 0.01,
                        "{mode}: linear {} wrote {}, not {e}",
                        w[c],
                        p.0[c]
                    );
                    dark += 1;
                }
            }
        }
        // The light floods the lit surfaces; the sky and the ball's blue and green stay below 1.
        assert!(
            clamped > 0 && dark > 0,
            "{mode}: {clamped} clamped, {dark} dark"
        );
    }
}

/// Two facing mirrors with a lit card between them, over a floor, and a metal plate under exact
/// Fresnel, in raytrace mode: the deeper the trace, the closer to the truth, and no sphere (the
/// segment rungs would only add time).
const REPORT_SCENE: &str = r#"
[output]
width = 16
height = 12
background = [0.1, 0.1, 0.2]
[camera]
eye = [0.4, 1.2, 1.9]
target = [0, 0.8, 0]
fov_y = 60
[render]
mode = "raytrace"
max_depth = 3
[[light]]
type = "point"
position = [0.5, 2.5, 1.5]
[[material]]
name = "floor"
diffuse = [0.6, 0.6, 0.5]
[[material]]
name = "mirror"
diffuse = [0.02, 0.02, 0.02]
reflectance = [0.85, 0.85, 0.85]
[[material]]
name = "card"
diffuse = [0.9, 0.3, 0.1]
[[material]]
name = "gold"
diffuse = [0.1, 0.08, 0.02]
ior = [0.17, 0.35, 1.5]
kappa = [3.1, 2.7, 1.9]
fresnel = "exact"
[[object]]
plane = { center = [0, 0, 0], normal = [0, 1, 0], size = [6, 6] }
material = "floor"
[[object]]
plane = { center = [-1, 1, -3], normal = [1, 0, 0], size = [12, 2] }
material = "mirror"
[[object]]
plane = { center = [1, 1, -3], normal = [-1, 0, 0], size = [12, 2] }
material = "mirror"
[[object]]
plane = { center = [0, 0.9, -0.5], normal = [0, 0, 1], size = [0.5, 0.6] }
material = "card"
[[object]]
plane = { center = [0, 0.01, 0.4], normal = [0, 1, 0], size = [1.4, 1.0] }
material = "gold"
"#;

#[test]
fn the_report_runs_its_traced_rungs_under_validation() {
    let ctx = common::context();
    let scene = scenes::scene_file(REPORT_SCENE, &[]);
    let options = lampa::report::ReportOptions {
        frames: 1,
        time: 0.0,
        truth_samples_per_axis: 2,
    };
    let report = lampa::report::run(&ctx, &scene, &options, |_, _| Ok(())).unwrap();
    common::assert_no_validation_messages(&ctx);
    for r in &report.rows {
        eprintln!(
            "{} {}: RMSE {} max {} FLIP {}",
            r.knob, r.value, r.rmse, r.max_abs, r.flip_mean
        );
        assert!(
            r.rmse.is_finite() && r.max_abs.is_finite() && r.flip_mean.is_finite(),
            "{} {}: {r:?}",
            r.knob,
            r.value
        );
        assert!(
            !r.psnr_db.is_nan() && r.gpu_ms.is_finite() && r.gpu_ms > 0.0,
            "{r:?}"
        );
    }
    let rmse = |knob: &str| -> Vec<(String, f64)> {
        report
            .rows
            .iter()
            .filter(|r| r.knob == knob)
            .map(|r| (r.value.clone(), r.rmse))
            .collect()
    };
    let values = |knob: &str| -> Vec<String> { rmse(knob).into_iter().map(|(v, _)| v).collect() };
    let depths: Vec<String> = (0..=8u32).map(|d| d.to_string()).collect();
    assert_eq!(values("max_depth"), depths);
    assert_eq!(values("fresnel"), ["schlick", "exact"]);
    assert_eq!(values("mode"), ["raster", "hybrid", "raytrace"]);
    assert!(report.not_measured.is_empty(), "{:?}", report.not_measured);

    // Each level of depth adds a bounce between the mirrors that the truth (depth 8) has, and
    // the background is darker than anything a bounce brings: the error never grows with depth
    // (the same one-ray-per-pixel against the truth's 2 x 2 at every depth; 1e-6 is f32 noise).
    let depth = rmse("max_depth");
    for w in depth.windows(2) {
        assert!(w[1].1 <= w[0].1 + 1e-6, "max_depth: {depth:?}");
    }
    assert!(depth[8].1 < 0.5 * depth[0].1, "max_depth: {depth:?}");
    // The truth's Fresnel is exact: the Schlick rung is further off on the gold plate.
    let fresnel = rmse("fresnel");
    assert!(fresnel[1].1 < fresnel[0].1, "fresnel: {fresnel:?}");
    // Raster has no reflections at all.
    let mode = rmse("mode");
    assert!(
        mode[2].1 < mode[0].1 && mode[1].1 < mode[0].1,
        "mode: {mode:?}"
    );
    // The truth is supersampled: eight samples come closer than one.
    let samples = rmse("samples");
    assert!(samples[3].1 < samples[0].1, "samples: {samples:?}");
}

/// A grey room lit by a lamp set into its ceiling and another on its back wall (each light exactly
/// on a surface), with shadows.
const LAMPS_ON_SURFACES: &str = r#"
[output]
width = 48
height = 36
[camera]
eye = [0, 1.5, 4]
target = [0, 1, 0]
fov_y = 60
[render]
shadows = true
[[light]]
type = "point"
position = [0.3, 3, 0.2]
[[light]]
type = "spot"
position = [-1.5, 1.2, -2]
direction = [0.5, -0.3, 1]
cutoff = 60
diffuse = [0.5, 0.5, 0.5]
[[material]]
name = "grey"
diffuse = [0.7, 0.7, 0.7]
[[material]]
name = "mirror"
diffuse = [0.1, 0.1, 0.1]
reflectance = [0.5, 0.5, 0.5]
[[object]]
plane = { center = [0, 0, 0], normal = [0, 1, 0], size = [6, 6] }
material = "mirror"
[[object]]
plane = { center = [0, 3, 0], normal = [0, -1, 0], size = [6, 6] }
material = "grey"
[[object]]
plane = { center = [0, 1.5, -2], normal = [0, 0, 1], size = [6, 3] }
material = "grey"
"#;

/// Issue 9 point 5: a shadow ray toward a light that lies on a surface ended on that surface,
/// and the hit's rounding decided whether it counted: about half the floor and walls were
/// shadowed at random, black speckle on the GPU and in the reference alike.
#[test]
fn a_lamp_on_a_surface_is_not_shadowed_by_it() {
    let scene = scenes::scene_file(LAMPS_ON_SURFACES, &[]);
    // Nothing stands between the lamps and the room: shadows change nothing.
    let mut unshadowed = scene.clone();
    unshadowed.render.shadows = false;
    for mode in [Mode::Hybrid, Mode::Raytrace] {
        let s = with_mode(&scene, mode);
        let got = gpu(&s);
        let want = reference(&s);
        assert_eq!(isolated(&got), [], "{mode:?}: GPU speckle");
        assert_eq!(isolated(&want), [], "{mode:?}: reference speckle");
        let open = reference(&with_mode(&unshadowed, mode));
        for (label, f) in [("GPU", &got), ("reference", &want)] {
            let a = agreement(f, &open);
            // The same image but for the shadow test: f32 noise on the GPU, nothing in f64.
            assert_eq!(a.off, 0, "{mode:?} {label} against no shadows: {a:?}");
        }
    }
}

#[test]
fn lights_shared_out_among_dispatches_sum_to_the_frame_with_the_same_rays() {
    // The fallback past one pixel a lane (PlanOptions::light_groups): each dispatch traces every
    // ray tree, shaded with its share of the lights, and adds to the target. The Trace is linear
    // in the lights, so the groups' sum is the frame to f32 rounding, and each ray is counted
    // once: closest-hit rays by the first group, shadow rays by the group whose light they seek.
    let ctx = common::context();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/scenes/glass.toml");
    let mut glass = lampa::scene::load_scene(std::path::Path::new(path)).unwrap();
    glass.output.width = 48;
    glass.output.height = 32;
    assert_eq!(
        glass.lights.len(),
        2,
        "glass.toml's two lights, one a group"
    );
    // glass.toml is a list in raytrace mode; `--no-plan` (keep_everything) walks a tree. Hybrid
    // with vertex shading too: its primary hits' Gouraud colour is the first group's.
    for (mode, shading, keep_everything) in [
        (Mode::Raytrace, Shading::Pixel, false),
        (Mode::Raytrace, Shading::Pixel, true),
        (Mode::Hybrid, Shading::Pixel, false),
        (Mode::Hybrid, Shading::Vertex, false),
    ] {
        let mut scene = with_mode(&glass, mode);
        scene.render.shading = shading;
        let mode = (mode, shading, keep_everything);
        let render = |groups| {
            let options = lampa::plan::PlanOptions {
                count_rays: true,
                light_groups: groups,
                keep_everything,
                ..Default::default()
            };
            let mut renderer =
                lampa::Renderer::with_options(ctx.clone(), scene.clone(), options).unwrap();
            let frame = renderer.render(0.0).unwrap();
            common::assert_no_validation_messages(&ctx);
            let rays = renderer.timings()[0].rays.clone().expect("counted");
            (frame, rays, renderer.trace_light_groups())
        };
        let (whole, whole_rays, one) = render(None);
        let (summed, summed_rays, two) = render(Some(2));
        assert_eq!((one, two), (Some(1), Some(2)));
        // Each dispatch walks the closest-hit rays again (and counts them once) and casts its
        // own lights' shadow rays: the walks' work counts every walk. (The tests only: how a
        // driver's lanes share the loops' turns may differ between the two dispatches.)
        let tests = |w: lampa::passes::trace::WalkWork| (w.nodes, w.primitives);
        let (nodes, primitives) = tests(whole_rays.walk.closest);
        assert_eq!(
            tests(summed_rays.walk.closest),
            (2 * nodes, 2 * primitives),
            "{mode:?}: the closest-hit walks twice"
        );
        assert_eq!(
            tests(summed_rays.walk.shadow),
            tests(whole_rays.walk.shadow),
            "{mode:?}: the shadow rays' walks once"
        );
        assert_eq!(
            lampa::passes::trace::RayCounts {
                walk: whole_rays.walk,
                ..summed_rays
            },
            whole_rays,
            "{mode:?}: the same rays, level by level"
        );
        // A sum of two f32 colours instead of one running sum: a few ulps of the pixel.
        let worst = whole
            .pixels
            .iter()
            .zip(&summed.pixels)
            .flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs() / a[c].abs().max(1e-3)))
            .fold(0.0f32, f32::max);
        assert!(
            worst < 1e-5,
            "{mode:?}: the groups' sum is off by {worst} relative"
        );
    }
    // No group at all, a plan error naming the option; more than the lights, one light a group.
    let options = |n| lampa::plan::PlanOptions {
        light_groups: Some(n),
        ..Default::default()
    };
    let err = lampa::Renderer::with_options(ctx.clone(), glass.clone(), options(0))
        .err()
        .unwrap();
    assert!(err.to_string().contains("light_groups = 0"), "{err}");
    let three = lampa::Renderer::with_options(ctx, glass, options(3)).unwrap();
    assert_eq!(three.trace_light_groups(), Some(2));
}
