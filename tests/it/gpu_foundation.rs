//! The Vulkan backbone on a real device (lavapipe in CI), validation on throughout: readback at odd
//! sizes, teardown without leaks, and a rendered scene held to the double-precision reference.

use crate::common;

use ash::vk;
use glam::{DVec3, Vec3};
use lampa::gpu::commands::Commands;
use lampa::gpu::memory::subresource_range;
use lampa::gpu::{readback, Buffer, Context, ContextOptions, Image};
use lampa::scene::{self, Shading};
use lampa::Renderer;
use std::sync::Arc;

/// Uploads a pattern whose every texel is distinct into an OPTIMAL image, reads it back through
/// the renderer's readback path and compares exactly: a row-pitch, layout or barrier bug shows.
fn readback_round_trip(ctx: &Arc<Context>, width: u32, height: u32) {
    let extent = vk::Extent2D { width, height };
    let pattern: Vec<[f32; 4]> = (0..height)
        .flat_map(|y| (0..width).map(move |x| [x as f32, y as f32, (x * 7 + y * 13) as f32, 1.0]))
        .collect();
    let upload = Buffer::with_data(
        ctx,
        "pattern",
        bytemuck::cast_slice(&pattern),
        vk::BufferUsageFlags::TRANSFER_SRC,
    )
    .unwrap();
    let image = Image::new(
        ctx,
        "pattern image",
        extent,
        vk::Format::R32G32B32A32_SFLOAT,
        vk::SampleCountFlags::TYPE_1,
        vk::ImageUsageFlags::TRANSFER_DST | vk::ImageUsageFlags::TRANSFER_SRC,
        vk::ImageAspectFlags::COLOR,
    )
    .unwrap();
    let target = readback::buffer(ctx, extent).unwrap();
    let mut commands = Commands::new(ctx, 1).unwrap();
    let mut rec = commands.begin(0).unwrap();
    let cmd = rec.raw();
    let range = subresource_range(vk::ImageAspectFlags::COLOR);
    let to_dst = [vk::ImageMemoryBarrier2::default()
        .dst_stage_mask(vk::PipelineStageFlags2::COPY)
        .dst_access_mask(vk::AccessFlags2::TRANSFER_WRITE)
        .old_layout(vk::ImageLayout::UNDEFINED)
        .new_layout(vk::ImageLayout::TRANSFER_DST_OPTIMAL)
        .image(image.raw)
        .subresource_range(range)];
    let to_src = [vk::ImageMemoryBarrier2::default()
        .src_stage_mask(vk::PipelineStageFlags2::COPY)
        .src_access_mask(vk::AccessFlags2::TRANSFER_WRITE)
        .dst_stage_mask(vk::PipelineStageFlags2::COPY)
        .dst_access_mask(vk::AccessFlags2::TRANSFER_READ)
        .old_layout(vk::ImageLayout::TRANSFER_DST_OPTIMAL)
        .new_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
        .image(image.raw)
        .subresource_range(range)];
    let region = vk::BufferImageCopy {
        buffer_offset: 0,
        buffer_row_length: 0,
        buffer_image_height: 0,
        image_subresource: vk::ImageSubresourceLayers {
            aspect_mask: vk::ImageAspectFlags::COLOR,
            mip_level: 0,
            base_array_layer: 0,
            layer_count: 1,
        },
        image_offset: vk::Offset3D::default(),
        image_extent: vk::Extent3D {
            width,
            height,
            depth: 1,
        },
    };
    // SAFETY: `cmd` is recording; the image and buffers live until the wait below.
    unsafe {
        ctx.device().cmd_pipeline_barrier2(
            cmd,
            &vk::DependencyInfo::default().image_memory_barriers(&to_dst),
        );
        ctx.device().cmd_copy_buffer_to_image(
            cmd,
            upload.raw,
            image.raw,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            &[region],
        );
        ctx.device().cmd_pipeline_barrier2(
            cmd,
            &vk::DependencyInfo::default().image_memory_barriers(&to_src),
        );
    }
    readback::record_copy(&mut rec, &image, &target);
    let to_host = [vk::MemoryBarrier2::default()
        .src_stage_mask(vk::PipelineStageFlags2::COPY)
        .src_access_mask(vk::AccessFlags2::TRANSFER_WRITE)
        .dst_stage_mask(vk::PipelineStageFlags2::HOST)
        .dst_access_mask(vk::AccessFlags2::HOST_READ)];
    rec.barrier(&vk::DependencyInfo::default().memory_barriers(&to_host));
    commands.submit(rec).unwrap();
    commands.wait(0, "the readback test").unwrap();
    let mut out = vec![Vec3::ZERO; (width * height) as usize];
    readback::read_rgb(&target, extent, &mut out).unwrap();
    for (i, (got, want)) in out.iter().zip(&pattern).enumerate() {
        let want = Vec3::new(want[0], want[1], want[2]);
        assert_eq!(*got, want, "texel {} of {width}x{height}", i);
    }
}

#[test]
fn readback_is_exact_at_odd_sizes() {
    let ctx = common::context();
    // 317 x 211: neither a multiple of the 16-texel row padding nor of any tile size.
    for (w, h) in [(317, 211), (1, 1), (16, 3), (17, 2)] {
        readback_round_trip(&ctx, w, h);
    }
    common::assert_no_validation_messages(&ctx);
}

/// A context of its own, so its teardown (allocator, device, messenger, instance) runs inside
/// the test; the layer reports leaked objects at vkDestroyDevice, into the log we keep. In a
/// process of its own (common::in_a_process_of_its_own says why).
#[test]
fn teardown_leaks_nothing() {
    if !common::in_a_process_of_its_own("gpu_foundation::teardown_leaks_nothing") {
        return;
    }
    let options = ContextOptions {
        validation: true,
        device: None,
        ..Default::default()
    };
    let ctx = Arc::new(Context::new(&options).unwrap());
    let log = ctx.validation_log().expect("validation is on");
    let mut scene = small_scene();
    scene.output.samples = 4;
    {
        let mut renderer = Renderer::new(ctx.clone(), scene).unwrap();
        renderer.render(0.0).unwrap();
    }
    drop(ctx);
    let messages = log.messages();
    assert!(messages.is_empty(), "{}", messages.join("\n"));
}

/// Spheres on a plane under a point, a spot and a directional light: every term of the light
/// model shows somewhere in the image.
fn small_scene() -> lampa::Scene {
    let text = r#"
        [output]
        width = 96
        height = 72
        encoding = "linear"
        background = [0.1, 0.2, 0.3]
        [camera]
        eye = [0, 2, 6]
        target = [0, 0.5, 0]
        fov_y = 45
        [lighting]
        ambient = [0.1, 0.1, 0.1]
        [[light]]
        type = "point"
        position = [2, 3, 2]
        diffuse = [0.9, 0.8, 0.7]
        specular = [1, 1, 1]
        attenuation = [1, 0.1, 0.02]
        [[light]]
        type = "spot"
        position = [-1.5, 3, 1]
        aim_at = [-0.8, 0, 0]
        diffuse = [0.3, 0.5, 0.9]
        specular = [0.5, 0.5, 0.5]
        cutoff = 35
        exponent = 8
        [[light]]
        type = "directional"
        direction = [0.3, -1, -0.2]
        diffuse = [0.2, 0.2, 0.2]
        [[material]]
        name = "shiny"
        ambient = [0.2, 0.1, 0.1]
        diffuse = [0.7, 0.2, 0.2]
        specular = [0.8, 0.8, 0.8]
        shininess = 40
        [[material]]
        name = "matte"
        diffuse = [0.5, 0.6, 0.5]
        [[object]]
        sphere = { center = [0.8, 0.7, 0], radius = 0.7, segments = 48 }
        material = "shiny"
        [[object]]
        sphere = { center = [-0.9, 0.5, 0.3], radius = 0.5, segments = 32 }
        material = "matte"
        [[object]]
        plane = { center = [0, 0, 0], normal = [0, 1, 0], size = [8, 8] }
        material = "matte"
    "#;
    scene::parse_scene(text, "small.toml".as_ref(), &scene::obj::load_with_options).unwrap()
}

/// The GPU image against the f64 reference at every pixel whose 3x3 neighbourhood sees the same
/// triangle set (no silhouette, no depth edge), in both shadings.
#[test]
fn rendered_scene_matches_the_reference() {
    let ctx = common::context();
    for shading in [Shading::Pixel, Shading::Vertex] {
        let mut scene = small_scene();
        scene.render.shading = shading;
        let (frame, expected) = common::render_with_reference(&ctx, scene, 0.0);
        let (mut compared, mut worst) = (0, 0.0f64);
        for (x, y, got, want) in common::interior_pixels(&frame, &expected) {
            // f32 against f64: interpolated normals and pow(N.H, 40) in single precision
            // differ by ~1e-5; a tessellated sphere's facets and a vertex-lit value
            // interpolated across them stay within 1e-3 of the exact hit. 2e-3 in linear
            // radiance is half an 8-bit step.
            let err = (got - want).abs().max_element();
            worst = worst.max(err);
            assert!(
                err < 2e-3,
                "{shading:?} pixel ({x}, {y}): GPU {got:?}, reference {want:?}"
            );
            compared += 1;
        }
        // The comparison must cover most of the image, or it proves little.
        assert!(
            compared > (frame.width * frame.height) as usize * 3 / 5,
            "{compared} pixels"
        );
        eprintln!("{shading:?}: {compared} pixels, worst error {worst:.2e}");
    }
    common::assert_no_validation_messages(&ctx);
}

/// The GPU image against the reference on non-edge pixels, returning the worst error.
fn worst_interior_error(ctx: &Arc<Context>, scene: lampa::Scene, t: f64) -> f64 {
    let (frame, expected) = common::render_with_reference(ctx, scene, t);
    common::interior_pixels(&frame, &expected)
        .map(|(_, _, got, want)| (got - want).abs().max_element())
        .fold(0.0, f64::max)
}

/// Two-sided lighting with a back material, seen on back faces (a plane from below and an open
/// mesh), and the local viewer, in both shadings.
#[test]
fn two_sided_lighting_and_local_viewer_match_the_reference() {
    let ctx = common::context();
    for shading in [Shading::Pixel, Shading::Vertex] {
        for (two_side, local_viewer) in [(true, false), (true, true), (false, true)] {
            let mut s = small_scene();
            // Below the floor, looking up at its back face and at the spheres through it.
            s.camera.eye = DVec3::new(0.5, -2.5, 4.0);
            s.camera.target = DVec3::new(0.0, 0.0, 0.0);
            s.lights[0].position = DVec3::new(1.0, -2.0, 2.0);
            s.lighting.two_side = two_side;
            s.lighting.local_viewer = local_viewer;
            let mut back = s.materials[0].clone();
            back.name = "back".into();
            back.diffuse = DVec3::new(0.1, 0.2, 0.9);
            s.materials.push(back);
            let back_index = s.materials.len() - 1;
            s.materials[1].back = Some(back_index);
            s.render.shading = shading;
            let worst = worst_interior_error(&ctx, s, 0.0);
            // As in rendered_scene_matches_the_reference.
            assert!(
                worst < 2e-3,
                "{shading:?} two_side={two_side} local_viewer={local_viewer}: {worst:.3e}"
            );
        }
    }
    common::assert_no_validation_messages(&ctx);
}

/// 300 lights: past OpenGL's 8, past any fixed array; the storage buffer holds them all.
#[test]
fn three_hundred_lights_match_the_reference() {
    let ctx = common::context();
    let mut s = small_scene();
    let template = s.lights[0].clone();
    s.lights = (0..300)
        .map(|i| {
            let a = i as f64 * 0.37;
            let mut l = template.clone();
            l.position = DVec3::new(3.0 * a.cos(), 1.0 + (i % 7) as f64 * 0.4, 3.0 * a.sin());
            l.diffuse = DVec3::splat(0.004);
            l.specular = DVec3::splat(0.003);
            l
        })
        .collect();
    s.render.shading = Shading::Pixel;
    let worst = worst_interior_error(&ctx, s, 0.0);
    // 300 f32 terms summed: rounding grows with the count, still far below an 8-bit step.
    assert!(worst < 2e-3, "{worst:.3e}");
    common::assert_no_validation_messages(&ctx);
}

/// Every sample count the scene format allows renders cleanly, including those lavapipe lacks as
/// MSAA (2 and 8, made of jittered passes); anti-aliasing moves interior pixels only slightly.
#[test]
fn every_sample_count_renders() {
    let ctx = common::context();
    let mut one = small_scene();
    one.output.samples = 1;
    let reference = Renderer::new(ctx.clone(), one)
        .unwrap()
        .render(0.0)
        .unwrap();
    for samples in [2, 4, 8] {
        let mut s = small_scene();
        s.output.samples = samples;
        let mut renderer = Renderer::new(ctx.clone(), s).unwrap();
        let frame = renderer.render(0.0).unwrap();
        let differing = frame
            .pixels
            .iter()
            .zip(&reference.pixels)
            .filter(|(a, b)| (**a - **b).abs().max_element() > 0.02)
            .count();
        // Edges change (that is the point), the interior hardly: at most the pixels along
        // silhouettes, well under a fifth of this image.
        assert!(
            differing < frame.pixels.len() / 5,
            "{samples} samples: {differing} pixels moved by more than 0.02"
        );
        assert!(
            differing > 0,
            "{samples} samples changed no edge: no anti-aliasing"
        );
        assert!(frame.pixels.iter().all(|p| p.is_finite()));
    }
    common::assert_no_validation_messages(&ctx);
}

/// The scene moved by `offset` and scaled by `s` about the origin, attenuation rescaled so the
/// lighting is unchanged: the image must not change.
fn moved(mut scene: lampa::Scene, offset: DVec3, s: f64) -> lampa::Scene {
    use lampa::scene::Geometry;
    let map = |p: DVec3| p * s + offset;
    scene.camera.eye = map(scene.camera.eye);
    scene.camera.target = map(scene.camera.target);
    scene.camera.near *= s;
    scene.camera.far *= s;
    for l in &mut scene.lights {
        l.position = map(l.position);
        l.aim_at = l.aim_at.map(map);
        l.attenuation = DVec3::new(
            l.attenuation.x,
            l.attenuation.y / s,
            l.attenuation.z / (s * s),
        );
    }
    for o in &mut scene.objects {
        match &mut o.geometry {
            Geometry::Sphere { center, radius, .. } => {
                *center = map(*center);
                *radius *= s;
            }
            Geometry::Plane { center, size, .. } => {
                *center = map(*center);
                *size = [size[0] * s, size[1] * s];
            }
            _ => unreachable!("the small scene has spheres and a plane"),
        }
    }
    scene
}

/// Far from the origin, tiny and huge: camera-relative vertices and lights keep f32 precise, so
/// the image is the same (SPEC section 3 asks this of the traced modes; the raster pass meets it).
#[test]
fn scenes_far_from_the_origin_tiny_or_huge_render_the_same() {
    let ctx = common::context();
    let render = |scene: lampa::Scene| {
        Renderer::new(ctx.clone(), scene)
            .unwrap()
            .render(0.0)
            .unwrap()
    };
    let base = small_scene();
    let expected = common::reference_image(&base, 0.0);
    let original = render(base.clone());
    for (offset, s) in [
        (DVec3::new(1e5, -2e5, 1e5), 1.0),
        (DVec3::ZERO, 1e-3),
        (DVec3::ZERO, 1e3),
        (DVec3::new(3e5, 0.0, 0.0), 1e-3),
    ] {
        let frame = render(moved(base.clone(), offset, s));
        let mut worst = 0.0f64;
        for (x, y, got, _) in common::interior_pixels(&frame, &expected) {
            assert!(
                got.is_finite(),
                "offset {offset} scale {s}: ({x}, {y}) is {got:?}"
            );
            worst = worst.max((got - original.get(x, y).as_dvec3()).abs().max_element());
        }
        // Vertices are rounded to f32 after the eye is subtracted in f64, so only the f32
        // rounding of camera-relative coordinates differs: well under an 8-bit step (0.004).
        assert!(worst < 1e-3, "offset {offset} scale {s}: worst {worst:.2e}");
    }
    common::assert_no_validation_messages(&ctx);
}

/// The stiff corners of the light model in a rendered image: shininess 0 and 10000, a light on
/// the surface itself, a plane seen at grazing angles. Every pixel finite, and equal to the
/// reference away from silhouettes (no black or white speckle the reference does not have).
#[test]
fn stiff_cases_render_like_the_reference() {
    let ctx = common::context();
    let text = r#"
        [output]
        width = 96
        height = 64
        encoding = "linear"
        [camera]
        eye = [0, 0.35, 6]
        target = [0, 0.3, 0]
        fov_y = 40
        [[light]]
        type = "point"
        position = [-1.2, 0.5, 0.0]   # on the left sphere, at its rightmost point
        attenuation = [0, 0, 1]       # k0 = 0: infinite at the light, capped by the model
        [[light]]
        type = "spot"
        position = [0, 3, 1]
        direction = [0, -1, 0]
        cutoff = 90
        exponent = 128
        [[material]]
        name = "mirror-like"
        specular = [1, 1, 1]
        shininess = 10000
        [[material]]
        name = "flat-spec"
        specular = [0.5, 0.5, 0.5]
        shininess = 0
        [[object]]
        sphere = { center = [-1.7, 0.5, 0], radius = 0.5, segments = 64 }
        material = "flat-spec"
        [[object]]
        sphere = { center = [0.6, 0.6, 0], radius = 0.6, segments = 64 }
        material = "mirror-like"
        [[object]]
        plane = { center = [0, 0, 0], normal = [0, 1, 0], size = [40, 40] }
        material = "flat-spec"
    "#;
    for shading in [Shading::Pixel, Shading::Vertex] {
        let mut s = scene::parse_scene(text, "stiff.toml".as_ref(), &scene::obj::load_with_options)
            .unwrap();
        s.render.shading = shading;
        let (frame, expected) = common::render_with_reference(&ctx, s, 0.0);
        for (x, y, got, want) in common::interior_pixels(&frame, &expected) {
            // pow(N.H, 10000) has condition number 10000: f32's ~1e-7 rounding of N.H becomes
            // ~1e-3 relative; the light on the surface (attenuation up to 1e12, clamped to 1 in
            // vertex shading) makes values large, so the bound is relative.
            let tol = 2e-3 * want.abs().max_element().max(1.0);
            let err = (got - want).abs().max_element();
            assert!(
                err <= tol,
                "{shading:?} ({x}, {y}): GPU {got:?}, reference {want:?}"
            );
        }
    }
    common::assert_no_validation_messages(&ctx);
}

/// Degenerate triangles given in code (the OBJ loader drops zero-area ones; a library user need
/// not): zero-area, collinear and sliver triangles, zero and opposed vertex normals. Every pixel
/// finite, and like the reference away from edges.
#[test]
fn degenerate_triangles_render_finite_and_like_the_reference() {
    use lampa::scene::mesh::TriangleMesh;
    use lampa::scene::{Geometry, Object, Transform};
    let ctx = common::context();
    let v = |x: f64, y: f64| DVec3::new(x, y, 0.0);
    let mesh = TriangleMesh {
        positions: vec![
            // A quad whose two triangles have opposed vertex normals at one corner...
            v(-1.5, -1.0),
            v(0.0, -1.0),
            v(0.0, 1.0),
            v(-1.5, 1.0),
            // ...a zero-area triangle, a collinear one, and a sliver, all with zero normals.
            v(0.5, 0.0),
            v(1.0, 0.5),
            v(1.5, 1.0),
            v(0.5, -1.0),
            v(1.5, -1.0),
            v(1.5, -0.999_999),
        ],
        normals: vec![
            DVec3::Z,
            DVec3::Z,
            DVec3::NEG_Z,
            DVec3::Z,
            DVec3::ZERO,
            DVec3::ZERO,
            DVec3::ZERO,
            DVec3::ZERO,
            DVec3::ZERO,
            DVec3::ZERO,
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3], [4, 4, 4], [4, 5, 6], [7, 8, 9]],
        materials: Vec::new(),
    };
    for shading in [Shading::Pixel, Shading::Vertex] {
        let mut s = small_scene();
        s.camera.eye = DVec3::new(0.0, 0.0, 4.0);
        s.camera.target = DVec3::ZERO;
        s.objects = vec![Object {
            geometry: Geometry::Triangles(Arc::new(mesh.clone())),
            material: Some(0),
            transform: Transform::default(),
        }];
        s.render.shading = shading;
        let (frame, expected) = common::render_with_reference(&ctx, s, 0.0);
        for (x, y, got, want) in common::interior_pixels(&frame, &expected) {
            // As in rendered_scene_matches_the_reference.
            let err = (got - want).abs().max_element();
            assert!(
                err < 2e-3,
                "{shading:?} ({x}, {y}): GPU {got:?}, reference {want:?}"
            );
        }
    }
    common::assert_no_validation_messages(&ctx);
}

/// More materials than one uniform buffer holds (65,536 bytes, 409 of them, on lavapipe): the
/// plan has vertex shading read them from the storage buffer instead (bindings.glsl's
/// MATERIALS_UNIFORM), pixel shading reads them as texels whatever their number, and every tile
/// still shows its own colour, as the reference does, in both shadings and two-sided, under
/// validation. (On lavapipe a uniform read past the bound range is
/// not bounds-checked and finds the right bytes anyway, so this cannot catch a shader that ignored
/// MATERIALS_UNIFORM; the plan's unit test holds the choice.)
#[test]
fn more_materials_than_a_uniform_buffer_holds_come_from_storage_or_texels() {
    let ctx = common::context();
    let range = u64::from(ctx.limits().max_uniform_buffer_range);
    let per_material = std::mem::size_of::<lampa::gpu::types::GpuMaterial>() as u64;
    // One past what the uniform buffer holds, on a square grid of tiles facing the camera.
    let count = (range / per_material + 1) as usize;
    let side = (count as f64).sqrt().ceil() as usize;
    let mut text = format!(
        r#"
        [output]
        width = {w}
        height = {w}
        [camera]
        eye = [0, 0, 10]
        target = [0, 0, 0]
        fov_y = 60
        [lighting]
        two_side = true
        [[light]]
        type = "directional"
        direction = [0.3, -0.2, -1]
        diffuse = [1, 1, 1]
        "#,
        w = 4 * side
    );
    let extent = 2.0 * 10.0 * (30f64.to_radians()).tan();
    let tile = extent / side as f64;
    for i in 0..count {
        let (col, row) = (i % side, i / side);
        // Distinct colours, so a tile shaded with its neighbour's material fails.
        let c = [
            (i % 7) as f64 / 7.0,
            (i % 11) as f64 / 11.0,
            (i % 13) as f64 / 13.0,
        ];
        text += &format!(
            "[[material]]\nname = \"m{i}\"\ndiffuse = [{}, {}, {}]\n\
             [[object]]\nplane = {{ center = [{}, {}, 0], normal = [0, 0, 1], size = [{t}, {t}] }}\n\
             material = \"m{i}\"\n",
            c[0],
            c[1],
            c[2],
            (col as f64 + 0.5) * tile - extent / 2.0,
            extent / 2.0 - (row as f64 + 0.5) * tile,
            t = tile * 0.9,
        );
    }
    for shading in [Shading::Pixel, Shading::Vertex] {
        let mut s =
            scene::parse_scene(&text, "tiles.toml".as_ref(), &scene::obj::load_with_options)
                .unwrap();
        s.render.shading = shading;
        let renderer = Renderer::new(ctx.clone(), s.clone()).unwrap();
        let spec = &renderer.plan().passes[0].specialisation;
        let value = |name: &str| spec.iter().find(|c| c.name == name).map(|c| c.value);
        let uniform = value("MATERIALS_UNIFORM");
        match shading {
            Shading::Vertex => assert_eq!(uniform, Some(0), "{count} materials"),
            Shading::Pixel => assert_eq!(uniform, None, "texels: no uniform block"),
        }
        drop(renderer);
        let (frame, expected) = common::render_with_reference(&ctx, s, 0.0);
        let mut compared = 0;
        for (x, y, got, want) in common::interior_pixels(&frame, &expected) {
            // Flat tiles under a directional light: Lambert in f32 against f64, ~1e-6; the
            // bound of rendered_scene_matches_the_reference.
            let err = (got - want).abs().max_element();
            assert!(
                err < 2e-3,
                "{shading:?} ({x}, {y}): GPU {got:?}, reference {want:?}"
            );
            compared += 1;
        }
        assert!(compared > count, "{compared} pixels compared");
    }
    common::assert_no_validation_messages(&ctx);
}
