//! `shading = "vertex"` against the real thing: the same world-space triangles, camera and lights
//! drawn by lampa and by Mesa's OpenGL fixed-function pipeline (`glLight`, `glMaterial`,
//! `glLightModel`, `GL_SMOOTH`, on llvmpipe through surfaceless EGL), both read back as 8-bit RGB
//! and held to each other on every pixel away from silhouettes.
//!
//! The scene uses every term of the light model: two attenuated point lights, a spot (cutoff,
//! exponent, direction), a directional light, light ambient, global ambient, emission, specular
//! up to GL's largest shininess (128), saturated highlights (clamping before interpolation), and
//! an open bowl whose inside (back faces) is visible, lit with a back material when two-sided.
//! It runs with the infinite and the local viewer, one- and two-sided, and once more with
//! shininess 0 everywhere (OpenGL's 0^0 = 1) under the lights for which Mesa gets that case right
//! (see `scenes` in the test). Perturbed lampa renders (a light left out, the viewer or the
//! two-sided switch flipped, an attenuation, spot, emission, ambient, shininess or back-material
//! change) must then disagree with GL, so the comparison is shown to see each term.
//!
//! Measured with Mesa 22.3.6 (llvmpipe, LLVM 15): at most 1 step, on 1 to 3 of ~54 000 compared
//! channels, in every configuration; the whole image, silhouettes included, agrees as closely.
//! With Mesa 25.0.7 (bookworm-backports, lavapipe and GL alike, what CI runs): at most 1 step, on
//! 0 to 4 of the 53,844 compared channels.
//!
//! Needs Mesa's EGL and DRI drivers (Debian: libegl1, libegl-mesa0, libgl1-mesa-dri); without
//! them the test fails and says so.

use crate::common;
use crate::gl::{self, scene::gl_frame};

use glam::DVec3;
use lampa::capture::encode_rgb8;
use lampa::scene::{self, Encoding, Geometry, LightKind, Object, Shading, Transform};
use lampa::scene::{mesh::TriangleMesh, tessellate};
use lampa::{reference, Renderer, Scene};
use std::sync::Arc;

/// Largest per-channel difference allowed between lampa and GL, in 8-bit steps. Both light the
/// vertices in f32 but with different instruction sequences (llvmpipe's fixed-function program
/// uses rsq/lit/pow approximations, lampa's shader length/division/pow), both interpolate
/// perspective-correctly, and both round at the 8-bit write; a value that lands next to a
/// rounding boundary moves one step, and pow(N.H, 128) amplifies the f32 differences of N.H by
/// 128. Two steps is that budget; a wrong term (a light, the viewer, a material) costs far more.
const MAX_STEP_DIFFERENCE: u8 = 2;
/// Mean absolute difference over the compared channels, in 8-bit steps. Rounding disagreements
/// are rare (most channels match exactly); a systematic bias of even half a step (a different
/// rounding rule, a colour scaled by 254/255) would push the mean up to about 0.5, and one
/// channel one step off on every pixel to 0.33. 0.05 still allows one channel in twenty to sit
/// on the other side of a rounding boundary.
const MAX_MEAN_DIFFERENCE: f64 = 0.05;
/// A perturbed lampa render (one term changed) must differ from GL by at least this much
/// somewhere, on at least `MIN_PERTURBED_PIXELS` pixels: well beyond the tolerance, so the
/// comparison demonstrably sees that term.
const MIN_PERTURBED_DIFFERENCE: u8 = 4 * MAX_STEP_DIFFERENCE;
const MIN_PERTURBED_PIXELS: usize = 20;

const SCENE: &str = r#"
    [output]
    width = 160
    height = 120
    samples = 1
    encoding = "linear"
    background = [0.0, 0.0, 0.0]
    [camera]
    eye = [0.5, 3.2, 5.5]
    target = [0, 0.3, 0]
    fov_y = 50
    near = 0.5
    far = 30
    [render]
    mode = "raster"
    shading = "vertex"
    [lighting]
    ambient = [0.2, 0.2, 0.25]
    [[light]]
    type = "point"
    position = [2.5, 3, 2]
    ambient = [0.05, 0.05, 0.05]
    diffuse = [0.9, 0.8, 0.7]
    specular = [1, 1, 1]
    attenuation = [1, 0.1, 0.02]
    [[light]]
    type = "point"
    position = [-2.5, 1.5, 2.5]
    diffuse = [0.3, 0.4, 0.8]
    specular = [0.6, 0.6, 0.6]
    attenuation = [0.5, 0, 0.1]
    [[light]]
    type = "spot"
    position = [0.3, 3.5, 1.5]
    aim_at = [0.0, 0, 0.8]
    ambient = [0.05, 0.04, 0.0]
    diffuse = [0.9, 0.9, 0.6]
    specular = [0.8, 0.8, 0.8]
    attenuation = [1, 0.05, 0.01]
    cutoff = 28
    exponent = 12
    [[light]]
    type = "directional"
    direction = [0.3, -1, -0.4]
    diffuse = [0.25, 0.25, 0.2]
    specular = [0.3, 0.3, 0.3]
    [[material]]
    name = "shiny"
    ambient = [0.2, 0.1, 0.1]
    diffuse = [0.7, 0.2, 0.2]
    specular = [0.9, 0.9, 0.9]
    shininess = 40
    [[material]]
    name = "glossy"
    ambient = [0.1, 0.15, 0.2]
    diffuse = [0.2, 0.4, 0.7]
    specular = [1, 1, 1]
    shininess = 128
    [[material]]
    name = "glow"
    ambient = [0.2, 0.2, 0.1]
    diffuse = [0.5, 0.5, 0.2]
    specular = [0.3, 0.3, 0.3]
    shininess = 8
    emission = [0.35, 0.2, 0.05]
    [[material]]
    name = "floor"
    diffuse = [0.6, 0.6, 0.55]
    specular = [0.3, 0.3, 0.3]
    shininess = 16
    [[material]]
    name = "outside"
    diffuse = [0.3, 0.7, 0.3]
    specular = [0.5, 0.5, 0.5]
    shininess = 20
    back = "inside"
    [[material]]
    name = "inside"
    ambient = [0.3, 0.2, 0.1]
    diffuse = [0.9, 0.6, 0.2]
    specular = [0.6, 0.6, 0.6]
    shininess = 64
    emission = [0.02, 0, 0.05]
    [[object]]
    sphere = { center = [1.3, 0.72, 0], radius = 0.7, segments = 40 }
    material = "shiny"
    [[object]]
    sphere = { center = [-1.5, 0.52, 0.9], radius = 0.5, segments = 32 }
    material = "glossy"
    [[object]]
    sphere = { center = [0, 0, 0], radius = 1, segments = 24 }
    material = "glow"
    scale = [0.6, 0.35, 0.4]
    rotate = [0, 30, 15]
    translate = [0.2, 0.4, 1.7]
"#;

/// The scene: the TOML above plus a tessellated floor (so Gouraud has vertices to light inside
/// the spot's cone) and an open bowl, whose inside is its back faces.
fn base_scene() -> Scene {
    let mut scene = scene::parse_scene(SCENE, "gl.toml".as_ref(), &scene::obj::load_with_options)
        .expect("the test scene parses");
    let material = |name: &str| scene.materials.iter().position(|m| m.name == name);
    let floor = material("floor");
    let bowl = material("outside");
    scene.objects.push(triangles(floor_grid(4.0, 16), floor));
    let mut bowl = triangles(open_bowl(DVec3::ZERO, 0.9, 40), bowl);
    // Tipped toward the camera, so much of its inside shows.
    bowl.transform = Transform {
        translate: DVec3::new(-0.2, 1.0, -0.7),
        rotate: DVec3::new(35.0, 0.0, 0.0),
        scale: DVec3::ONE,
    };
    scene.objects.push(bowl);
    scene
}

fn triangles(mesh: TriangleMesh, material: Option<usize>) -> Object {
    assert!(material.is_some(), "the material is in the scene");
    Object {
        geometry: Geometry::Triangles(Arc::new(mesh)),
        material,
        transform: Transform::default(),
    }
}

/// The square y = 0, |x|, |z| <= half, in `n` x `n` cells, facing +y.
fn floor_grid(half: f64, n: u32) -> TriangleMesh {
    let point = |i: u32, j: u32| {
        let t = |k: u32| -half + 2.0 * half * f64::from(k) / f64::from(n);
        DVec3::new(t(i), 0.0, t(j))
    };
    let index = |i: u32, j: u32| i * (n + 1) + j;
    let mut mesh = TriangleMesh::default();
    for i in 0..=n {
        for j in 0..=n {
            mesh.positions.push(point(i, j));
            mesh.normals.push(DVec3::Y);
        }
    }
    for i in 0..n {
        for j in 0..n {
            // (x, z), (x, z + 1), (x + 1, z): counter-clockwise seen from +y.
            mesh.triangles
                .push([index(i, j), index(i, j + 1), index(i + 1, j)]);
            mesh.triangles
                .push([index(i + 1, j), index(i, j + 1), index(i + 1, j + 1)]);
        }
    }
    mesh
}

/// The lower half of a tessellated sphere, open at the top: outward normals, so from above its
/// inside shows its back faces.
fn open_bowl(center: DVec3, radius: f64, segments: u32) -> TriangleMesh {
    let mut mesh = tessellate::sphere(center, radius, segments);
    let positions = mesh.positions.clone();
    // segments / 2 stacks, an even count: the equator is a ring of vertices at exactly center.y
    // up to rounding, which 1e-9 allows for.
    mesh.triangles.retain(|t| {
        t.iter()
            .all(|&i| positions[i as usize].y <= center.y + 1e-9)
    });
    mesh
}

/// Differences between two 8-bit RGB images over the pixels the mask keeps.
#[derive(Debug, Default)]
struct Difference {
    pixels: usize,
    max: u8,
    sum: u64,
    /// Channels differing by 0, 1, 2 and more steps.
    histogram: [usize; 4],
    /// Pixels with a channel beyond MAX_STEP_DIFFERENCE, and the first of them.
    beyond: usize,
    first_beyond: Option<(u32, u32, [u8; 3], [u8; 3])>,
}

impl Difference {
    fn mean(&self) -> f64 {
        self.sum as f64 / (3 * self.pixels.max(1)) as f64
    }
}

fn compare(lampa: &[u8], gl: &[u8], width: u32, mask: &[bool]) -> Difference {
    let mut d = Difference::default();
    for (i, keep) in mask.iter().enumerate() {
        if !keep {
            continue;
        }
        let a: [u8; 3] = lampa[3 * i..3 * i + 3].try_into().unwrap();
        let b: [u8; 3] = gl[3 * i..3 * i + 3].try_into().unwrap();
        d.pixels += 1;
        let mut worst = 0;
        for c in 0..3 {
            let diff = a[c].abs_diff(b[c]);
            worst = worst.max(diff);
            d.sum += u64::from(diff);
            d.histogram[usize::from(diff.min(3))] += 1;
        }
        d.max = d.max.max(worst);
        if worst > MAX_STEP_DIFFERENCE {
            d.beyond += 1;
            let (x, y) = (i as u32 % width, i as u32 / width);
            d.first_beyond.get_or_insert((x, y, a, b));
        }
    }
    d
}

struct Rendered {
    scene: Scene,
    lampa: Vec<u8>,
    gl: Vec<u8>,
    /// Pixels away from silhouettes: the reference's centre ray and all eight neighbours' see
    /// one surface plane (or all miss).
    mask: Vec<bool>,
    /// How many of those show a surface.
    surface_pixels: usize,
}

fn lampa_rgb8(ctx: &Arc<lampa::gpu::Context>, scene: &Scene) -> Vec<u8> {
    let mut renderer = Renderer::new(ctx.clone(), scene.clone()).expect("lampa renderer");
    let frame = renderer.render(0.0).expect("lampa frame");
    encode_rgb8(&frame, Encoding::Linear)
}

fn render_both(ctx: &Arc<lampa::gpu::Context>, gl: &gl::Gl, scene: Scene) -> Rendered {
    let world = tessellate::build_world(&scene);
    let lights: Vec<_> = scene
        .lights
        .iter()
        .map(|l| scene::animation::pose(l, 0.0))
        .collect();
    let gl_image = gl
        .render(&gl_frame(&scene, &world, &lights), 1)
        .unwrap_or_else(|e| panic!("OpenGL frame: {e}"));
    let lampa = lampa_rgb8(ctx, &scene);
    let reference = reference::render(&scene, &world, &lights, Shading::Vertex);
    let mask: Vec<bool> = reference.coverage.iter().map(|c| !c.near_edge).collect();
    let surface_pixels = reference
        .coverage
        .iter()
        .filter(|c| !c.near_edge && c.hit.is_some())
        .count();
    Rendered {
        scene,
        lampa,
        gl: gl_image,
        mask,
        surface_pixels,
    }
}

#[test]
fn vertex_shading_matches_mesa_fixed_function_opengl() {
    // Mesa's surfaceless platform would take a hardware driver where a render node exists; the
    // comparison is meant against llvmpipe, the same on every machine. Set before EGL loads
    // (this is the binary's only test, so no other thread reads the environment meanwhile).
    std::env::set_var("LIBGL_ALWAYS_SOFTWARE", "1");
    let gl = gl::Gl::new().unwrap_or_else(|e| {
        panic!(
            "cannot open Mesa's desktop OpenGL through surfaceless EGL: {e}\n\
             (Debian packages: libegl1 libegl-mesa0 libgl1-mesa-dri)"
        )
    });
    let (renderer, version) = gl.renderer();
    eprintln!("OpenGL: {renderer}, {version}");
    assert!(
        renderer.contains("llvmpipe"),
        "expected Mesa's llvmpipe, got {renderer:?}"
    );
    let ctx = common::context();

    let mut scenes = Vec::new();
    for (local_viewer, two_side) in [(false, false), (true, false), (false, true), (true, true)] {
        let mut scene = base_scene();
        scene.lighting.local_viewer = local_viewer;
        scene.lighting.two_side = two_side;
        scenes.push((
            format!("local_viewer = {local_viewer}, two_side = {two_side}"),
            scene,
        ));
    }
    // Shininess 0 (specular = ks * S wherever N.L > 0, SPEC's 0^0 = 1) only under lights that Mesa
    // neither attenuates nor cones: for those its fixed-function program (ffvertex_prog.c,
    // build_lighting) feeds LIT with N.L in every lane, so the specular comes out as
    // (N.L)^(N.L) instead of 1, a Mesa bug (up to 55 steps darker), not a GL rule.
    let mut scene = base_scene();
    scene.lights.retain(|l| l.kind != LightKind::Spot);
    for light in &mut scene.lights {
        light.attenuation = DVec3::new(1.0, 0.0, 0.0);
    }
    for material in &mut scene.materials {
        material.shininess = 0.0;
    }
    scene.lighting.two_side = true;
    scenes.push((
        "shininess 0, unattenuated lights, two_side = true".into(),
        scene,
    ));

    let mut configurations = Vec::new();
    for (name, scene) in scenes {
        let r = render_both(&ctx, &gl, scene);
        // For a failing comparison: LAMPA_GL_DUMP=<folder> writes both images of each configuration.
        if let Ok(dir) = std::env::var("LAMPA_GL_DUMP") {
            let n = configurations.len();
            let (w, h) = (r.scene.output.width, r.scene.output.height);
            for (tag, img) in [("lampa", &r.lampa), ("gl", &r.gl)] {
                image::save_buffer(
                    format!("{dir}/{n}_{tag}.png"),
                    img,
                    w,
                    h,
                    image::ExtendedColorType::Rgb8,
                )
                .expect("writing a dump image");
            }
        }
        let total = r.mask.len();
        // Most of the image is surface away from edges; if not, the comparison proves little.
        assert!(
            r.surface_pixels > total / 2,
            "{name}: only {} of {total} pixels compared on a surface",
            r.surface_pixels
        );
        let d = compare(&r.lampa, &r.gl, r.scene.output.width, &r.mask);
        eprintln!(
            "{name}: {} pixels ({} on a surface), max {} steps, mean {:.4}, channels off by 0/1/2/3+: {:?}",
            d.pixels,
            r.surface_pixels,
            d.max,
            d.mean(),
            d.histogram
        );
        assert!(
            d.max <= MAX_STEP_DIFFERENCE,
            "{name}: {} pixels differ by more than {MAX_STEP_DIFFERENCE} steps (max {}); first \
             (x, y, lampa, GL): {:?}",
            d.beyond,
            d.max,
            d.first_beyond
        );
        assert!(
            d.mean() <= MAX_MEAN_DIFFERENCE,
            "{name}: mean difference {:.4} steps",
            d.mean()
        );
        configurations.push((name, r));
    }

    // The comparison has teeth: lampa with one term changed disagrees with GL's unchanged frame.
    let (_, plain) = &configurations[0];
    let two_sided = &configurations[2].1;
    let mut perturbed: Vec<(String, Scene, &Rendered)> = Vec::new();
    for i in 0..plain.scene.lights.len() {
        let mut s = plain.scene.clone();
        let light = s.lights.remove(i);
        perturbed.push((format!("without light {i} ({:?})", light.kind), s, plain));
    }
    let mut s = plain.scene.clone();
    s.lighting.local_viewer = true;
    perturbed.push(("local viewer on".into(), s, plain));
    let mut s = plain.scene.clone();
    s.lighting.two_side = true;
    perturbed.push(("two-sided on".into(), s, plain));
    let mut s = plain.scene.clone();
    s.lighting.ambient = DVec3::ZERO;
    perturbed.push(("no global ambient".into(), s, plain));
    let material = |s: &Scene, name: &str| s.materials.iter().position(|m| m.name == name).unwrap();
    let mut s = plain.scene.clone();
    let glow = material(&s, "glow");
    s.materials[glow].emission = DVec3::ZERO;
    perturbed.push(("no emission".into(), s, plain));
    let mut s = plain.scene.clone();
    let glossy = material(&s, "glossy");
    s.materials[glossy].shininess = 96.0;
    perturbed.push(("shininess 128 -> 96".into(), s, plain));
    let mut s = plain.scene.clone();
    s.lights[0].attenuation = DVec3::new(1.0, 0.0, 0.0);
    perturbed.push(("light 0 unattenuated".into(), s, plain));
    let mut s = plain.scene.clone();
    s.lights[2].exponent = 6.0;
    perturbed.push(("spot exponent 12 -> 6".into(), s, plain));
    let mut s = plain.scene.clone();
    s.lights[2].cutoff = 24.0;
    perturbed.push(("spot cutoff 28 -> 24".into(), s, plain));
    let mut s = two_sided.scene.clone();
    let outside = material(&s, "outside");
    s.materials[outside].back = None;
    perturbed.push(("two-sided, no back material".into(), s, two_sided));
    let zero = &configurations[4].1;
    let mut s = zero.scene.clone();
    let shiny = material(&s, "shiny");
    s.materials[shiny].shininess = 1.0;
    perturbed.push(("shininess 0 -> 1".into(), s, zero));
    for (name, scene, base) in perturbed {
        let lampa = lampa_rgb8(&ctx, &scene);
        let d = compare(&lampa, &base.gl, scene.output.width, &base.mask);
        eprintln!(
            "perturbed, {name}: max {} steps on {} pixels beyond tolerance",
            d.max, d.beyond
        );
        assert!(
            d.max >= MIN_PERTURBED_DIFFERENCE && d.beyond >= MIN_PERTURBED_PIXELS,
            "{name}: lampa still matches GL (max {} steps, {} pixels beyond {MAX_STEP_DIFFERENCE})",
            d.max,
            d.beyond
        );
    }

    // The display-list replay the side-by-side benchmark times (tests/bench/versus_opengl.rs)
    // draws what the immediate-mode frames above draw: with one sample the frame lampa matched,
    // with 4x MSAA (resolved by a blit) GL's own immediate-mode 4x frame. lampa's float 4x frame
    // is no yardstick here: GL clamps each sample to 8 bits before the resolve averages them,
    // the float target averages the samples' unclamped values, and a sample outside its triangle
    // takes the colour extrapolated to the pixel centre, which can leave [0, 1] under a
    // highlight. The 8-bit target a PNG gets (issue 10) clamps each sample as GL does: its 4x
    // frame is held to GL's mean tolerance, and to be no further from GL's than the float one.
    let world = tessellate::build_world(&plain.scene);
    let lights: Vec<_> = plain
        .scene
        .lights
        .iter()
        .map(|l| scene::animation::pose(l, 0.0))
        .collect();
    let frame = gl_frame(&plain.scene, &world, &lights);
    for samples in [1, 4] {
        let expected = if samples == 1 {
            plain.gl.clone()
        } else {
            gl.render(&frame, samples).expect("a 4x OpenGL frame")
        };
        let replay = gl.replay(&frame, samples).expect("a display list");
        let mut rgba = vec![0u8; (frame.width * frame.height * 4) as usize];
        replay.frame(&mut rgba).expect("a replayed frame");
        let replayed = gl::top_down_rgb(&rgba, frame.width);
        if samples > 1 {
            let mut scene = plain.scene.clone();
            scene.output.samples = samples;
            let png = lampa::plan::PlanOptions {
                output: lampa::plan::FrameOutput::Png,
                ..Default::default()
            };
            let mut renderer = Renderer::with_options(ctx.clone(), scene, png).unwrap();
            assert!(renderer.plan().target.format.is_8bit());
            let eight = renderer.render(0.0).unwrap();
            let d = compare(
                &eight.encoded_rgb8(Encoding::Linear),
                &expected,
                frame.width,
                &plain.mask,
            );
            let mut float_scene = plain.scene.clone();
            float_scene.output.samples = samples;
            let float = lampa_rgb8(&ctx, &float_scene);
            let f = compare(&float, &expected, frame.width, &plain.mask);
            eprintln!(
                "{samples} samples against GL's: 8-bit target max {} steps, mean {:.4}; float \
                 target max {} steps, mean {:.4}",
                d.max,
                d.mean(),
                f.max,
                f.mean()
            );
            // Both differ from GL where a pixel's samples fall on different triangles inside the
            // surface (the mask leaves out only silhouettes; GL's and lavapipe's sample
            // positions and coverage rules need not agree there), by the same amounts; where the
            // float frame also averages unclamped samples, the 8-bit one is closer.
            assert!(
                d.max <= f.max && d.mean() <= f.mean() && d.mean() <= MAX_MEAN_DIFFERENCE,
                "lampa's 8-bit {samples}x frame is further from GL's (max {}, mean {:.4}) than \
                 its float frame (max {}, mean {:.4})",
                d.max,
                d.mean(),
                f.max,
                f.mean()
            );
        }
        let d = compare(&replayed, &expected, frame.width, &plain.mask);
        eprintln!(
            "display-list replay, {samples} sample(s): max {} steps, mean {:.4}",
            d.max,
            d.mean()
        );
        assert!(
            d.max <= MAX_STEP_DIFFERENCE && d.mean() <= MAX_MEAN_DIFFERENCE,
            "replay with {samples} sample(s): max {} steps, mean {:.4}",
            d.max,
            d.mean()
        );
    }
    common::assert_no_validation_messages(&ctx);
}
