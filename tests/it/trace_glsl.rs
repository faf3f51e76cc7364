//! `shaders/include/trace.glsl` (with fresnel.glsl and the renderer's material conversion), run
//! over a brute-force scene of triangles and exact spheres in `shaders/test/trace_cases.comp`,
//! against the double-precision reference tracer `lampa::reference::trace`: mirrors, metals with
//! exact Fresnel, Schlick and exact glass, total internal reflection, shadows, a camera inside
//! glass, and the stability set; and the shader's spawning against self-intersection.

use crate::common;

use crate::common::rng::{Draw, SplitMix as Rng};
use ash::vk;
use glam::{DVec3, UVec4, Vec4};
use gpu_allocator::MemoryLocation;
use lampa::gpu::commands::Commands;
use lampa::gpu::compute::{Binding, ComputeDesc, ComputePipeline};
use lampa::gpu::pipeline::SpecConstants;
use lampa::gpu::types::{GpuFrame, GpuLight, GpuMaterial};
use lampa::gpu::{Buffer, Context};
use lampa::reference::RayTracer;
use lampa::scene::mesh::TriangleMesh;
use lampa::scene::{
    Animation, Camera, Encoding, Fresnel, Geometry, Light, LightKind, LightModel, Material, Mode,
    Object, Output, RenderSettings, Scene, Shading, Transform,
};
use std::sync::Arc;

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct GpuPrimitive {
    p0: Vec4,
    p1: Vec4,
    p2: Vec4,
    n0: Vec4,
    n1: Vec4,
    n2: Vec4,
    info: UVec4,
}

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct GpuRay {
    origin: Vec4,
    dir: Vec4,
    second: Vec4,
}

/// Every value rounded to f32 first, so the reference sees exactly the geometry the GPU sees and
/// the comparison measures the arithmetic alone.
fn r32(v: DVec3) -> DVec3 {
    v.as_vec3().as_dvec3()
}

/// A test scene: a lampa Scene for the reference, and the same primitives for the shader.
struct TestScene {
    scene: Scene,
    primitives: Vec<GpuPrimitive>,
}

impl TestScene {
    fn new(eye: DVec3, materials: Vec<Material>) -> TestScene {
        let eye = r32(eye);
        let scene = Scene {
            source: None,
            output: Output {
                width: 16,
                height: 16,
                samples: 1,
                encoding: Encoding::Linear,
                background: DVec3::ZERO,
            },
            camera: Camera {
                eye,
                target: eye + DVec3::NEG_Z,
                up: DVec3::Y,
                fov_y: 45.0,
                near: 0.1,
                far: 100.0,
            },
            lighting: LightModel {
                ambient: DVec3::splat(0.1),
                local_viewer: false,
                two_side: false,
            },
            render: RenderSettings {
                mode: Mode::Raytrace,
                shading: Shading::Pixel,
                shadows: false,
                max_depth: 5,
                min_weight: 0.001,
            },
            animation: Animation {
                duration: 1.0,
                fps: 25.0,
            },
            lights: Vec::new(),
            materials,
            objects: Vec::new(),
        };
        TestScene {
            scene,
            primitives: Vec::new(),
        }
    }

    fn relative(&self, p: DVec3) -> Vec4 {
        (p - self.scene.camera.eye).as_vec3().extend(0.0)
    }

    /// A triangle with vertex normals (zero: flat). Positions in world coordinates that are
    /// f32-exact relative to the eye.
    fn triangle(&mut self, p: [DVec3; 3], n: [DVec3; 3], material: usize) {
        let eye = self.scene.camera.eye;
        let p = p.map(|p| r32(p - eye) + eye);
        let n = n.map(|n| r32(n.normalize_or_zero()));
        self.primitives.push(GpuPrimitive {
            p0: self.relative(p[0]),
            p1: self.relative(p[1]),
            p2: self.relative(p[2]),
            n0: n[0].as_vec3().extend(0.0),
            n1: n[1].as_vec3().extend(0.0),
            n2: n[2].as_vec3().extend(0.0),
            info: UVec4::new(0, material as u32, 0, 0),
        });
        self.scene.objects.push(Object {
            geometry: Geometry::Triangles(Arc::new(TriangleMesh {
                positions: p.to_vec(),
                normals: n.to_vec(),
                triangles: vec![[0, 1, 2]],
                materials: Vec::new(),
            })),
            material: Some(material),
            transform: Transform::default(),
        });
    }

    /// Vertex normals all the face normal (the world mesh has no "missing" normal to fall back
    /// from: tessellation gives every vertex one).
    fn flat_triangle(&mut self, p: [DVec3; 3], material: usize) {
        let n = (p[1] - p[0]).cross(p[2] - p[0]);
        self.triangle(p, [n; 3], material);
    }

    /// Two flat triangles a, b, c and a, c, d.
    fn quad(&mut self, p: [DVec3; 4], material: usize) {
        self.flat_triangle([p[0], p[1], p[2]], material);
        self.flat_triangle([p[0], p[2], p[3]], material);
    }

    fn sphere(&mut self, center: DVec3, radius: f64, material: usize) {
        let eye = self.scene.camera.eye;
        let center = r32(center - eye) + eye;
        let radius = radius as f32 as f64;
        self.primitives.push(GpuPrimitive {
            p0: self.relative(center).truncate().extend(radius as f32),
            info: UVec4::new(1, material as u32, 0, 0),
            ..GpuPrimitive::default()
        });
        self.scene.objects.push(Object {
            geometry: Geometry::Sphere {
                center,
                radius,
                segments: 16,
            },
            material: Some(material),
            transform: Transform::default(),
        });
    }

    fn light(&mut self, kind: LightKind, position: DVec3, direction: DVec3, diffuse: f64) {
        self.scene.lights.push(Light {
            kind,
            position: r32(position),
            direction: r32(direction.normalize()),
            ambient: DVec3::splat(0.05),
            diffuse: DVec3::splat(diffuse),
            specular: DVec3::splat(diffuse),
            attenuation: DVec3::new(1.0, 0.0, 0.02),
            cutoff: 40.0,
            exponent: 2.0,
            aim_at: None,
            motion: None,
        });
    }
}

/// Material values rounded to f32, as the GPU receives them.
fn rounded(mut m: Material) -> Material {
    for c in [
        &mut m.ambient,
        &mut m.diffuse,
        &mut m.specular,
        &mut m.emission,
        &mut m.transmittance,
    ] {
        *c = r32(*c);
    }
    m.shininess = m.shininess as f32 as f64;
    m.reflectance = m.reflectance.map(r32);
    m.ior = m.ior.map(r32);
    m.kappa = m.kappa.map(r32);
    m
}

struct Ray {
    origin: DVec3,
    dir: DVec3,
    second: DVec3,
}

/// Runs trace_cases.comp in `mode` over `rays`; each result as its four floats.
fn run_on_gpu(ctx: &Arc<Context>, t: &TestScene, rays: &[Ray], mode: u32) -> Vec<[f64; 4]> {
    let s = &t.scene;
    let eye = s.camera.eye;
    let lights: Vec<GpuLight> = s
        .lights
        .iter()
        .map(|l| lampa::renderer::gpu_light(&lampa::scene::animation::pose(l, 0.0), eye))
        .collect();
    let lights = if lights.is_empty() {
        vec![GpuLight::default()]
    } else {
        lights
    };
    // The renderer's own conversion; without two-sided lighting a material is its own back.
    let materials: Vec<GpuMaterial> = s
        .materials
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let back = m.back.filter(|_| s.lighting.two_side).unwrap_or(i);
            lampa::renderer::gpu_material(m, back as u32)
        })
        .collect();
    let gpu_rays: Vec<GpuRay> = rays
        .iter()
        .map(|r| GpuRay {
            origin: (r.origin - eye).as_vec3().extend(0.0),
            dir: r.dir.as_vec3().extend(0.0),
            second: r.second.as_vec3().extend(0.0),
        })
        .collect();
    let frame = GpuFrame {
        global_ambient: s.lighting.ambient.as_vec3().extend(0.0),
        ..GpuFrame::default()
    };
    let storage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let buffers = [
        Buffer::with_data(ctx, "lights", bytemuck::cast_slice(&lights), storage).unwrap(),
        Buffer::with_data(ctx, "materials", bytemuck::cast_slice(&materials), storage).unwrap(),
        Buffer::with_data(
            ctx,
            "primitives",
            bytemuck::cast_slice(&t.primitives),
            storage,
        )
        .unwrap(),
        Buffer::with_data(ctx, "rays", bytemuck::cast_slice(&gpu_rays), storage).unwrap(),
        Buffer::new(
            ctx,
            "results",
            (rays.len() * 16) as u64,
            storage,
            MemoryLocation::GpuToCpu,
        )
        .unwrap(),
    ];
    use lampa::shaders::{binding, spec_id};
    let has = |k: LightKind| s.lights.iter().any(|l| l.kind == k);
    let bg = s.output.background.as_vec3();
    // Float constants travel as their bits (a specialisation constant is 4 bytes either way).
    let spec = SpecConstants::default()
        .u32(spec_id::LIGHT_COUNT, "LIGHT_COUNT", s.lights.len() as u32)
        .bool(
            spec_id::HAS_DIRECTIONAL,
            "HAS_DIRECTIONAL",
            has(LightKind::Directional),
        )
        .bool(spec_id::HAS_POINT, "HAS_POINT", has(LightKind::Point))
        .bool(spec_id::HAS_SPOT, "HAS_SPOT", has(LightKind::Spot))
        .bool(spec_id::LOCAL_VIEWER, "LOCAL_VIEWER", false)
        .bool(spec_id::TWO_SIDE, "TWO_SIDE", s.lighting.two_side)
        .u32(spec_id::MAX_DEPTH, "MAX_DEPTH", s.render.max_depth)
        .u32(
            spec_id::MIN_WEIGHT,
            "MIN_WEIGHT",
            (s.render.min_weight as f32).to_bits(),
        )
        .bool(spec_id::SHADOWS, "SHADOWS", s.render.shadows)
        .u32(spec_id::BACKGROUND_R, "BACKGROUND_R", bg.x.to_bits())
        .u32(spec_id::BACKGROUND_G, "BACKGROUND_G", bg.y.to_bits())
        .u32(spec_id::BACKGROUND_B, "BACKGROUND_B", bg.z.to_bits())
        .u32(spec_id::TRACE_TEST_MODE, "TRACE_TEST_MODE", mode);
    let mut compute = ComputePipeline::new(
        ctx,
        &ComputeDesc {
            name: "trace cases",
            code: lampa::shaders::TEST_TRACE_CASES_COMP,
            spec: &spec,
            bindings: &[Binding::StorageBuffer; 5],
            push_constant_bytes: std::mem::size_of::<GpuFrame>() as u32,
            sets: 1,
            full_subgroups: false,
        },
    )
    .unwrap();
    for (b, buffer) in [
        binding::LIGHTS,
        binding::MATERIALS,
        binding::TEST_PRIMITIVES,
        binding::TEST_RAYS,
        binding::TEST_RESULTS,
    ]
    .into_iter()
    .zip(&buffers)
    {
        compute.bind_buffer(0, b, buffer);
    }

    let mut commands = Commands::new(ctx, 1).unwrap();
    let mut rec = commands.begin(0).unwrap();
    let groups = (rays.len() as u32).div_ceil(64);
    compute.dispatch(&mut rec, 0, bytemuck::bytes_of(&frame), [groups, 1, 1]);
    let to_host = [vk::MemoryBarrier2::default()
        .src_stage_mask(vk::PipelineStageFlags2::COMPUTE_SHADER)
        .src_access_mask(vk::AccessFlags2::SHADER_STORAGE_WRITE)
        .dst_stage_mask(vk::PipelineStageFlags2::HOST)
        .dst_access_mask(vk::AccessFlags2::HOST_READ)];
    rec.barrier(&vk::DependencyInfo::default().memory_barriers(&to_host));
    commands.submit(rec).unwrap();
    commands.wait(0, "the trace cases").unwrap();
    let results: Vec<Vec4> = bytemuck::cast_slice(buffers[4].read().unwrap()).to_vec();
    results
        .iter()
        .take(rays.len())
        .map(|r| r.to_array().map(f64::from))
        .collect()
}

/// `count` rays from random points within `from_radius` of `from` toward random points within
/// `to_radius` of `to`, every value f32-exact.
fn rays_between(
    rng: &mut Rng,
    count: usize,
    eye: DVec3,
    (from, from_radius): (DVec3, f64),
    (to, to_radius): (DVec3, f64),
) -> Vec<Ray> {
    (0..count)
        .map(|_| {
            let o = from + rng.unit() * from_radius * rng.next().cbrt();
            let target = to + rng.unit() * to_radius * rng.next().cbrt();
            Ray {
                origin: r32(o - eye) + eye,
                dir: r32((target - o).normalize()),
                second: DVec3::ZERO,
            }
        })
        .collect()
}

/// Holds the shader's trace_ray to the reference's on every ray.
///
/// Thresholds: f32 rounds each input and operation by ~6e-8 relative; a traced colour is a sum
/// of a few local colours (each within ~1e-5 relative of the reference, as the light model test
/// finds) whose hit points move by the f32 error of the ray directions, magnified at each curved
/// bounce, so a smooth ray path agrees to ~1e-4 relative. A ray that passes within f32 rounding of
/// a discontinuity (a silhouette, a shadow's edge, the critical angle, an edge between triangles)
/// may take another path on one side than on the other: such rays are a small fraction, and they
/// may differ by anything, so they are counted, not bounded: at most `outlier_fraction` of the
/// rays may differ by more than 1e-3 relative (or 1e-3 absolute for dark colours).
fn compare(label: &str, t: &TestScene, rays: &[Ray], outlier_fraction: f64) {
    let ctx = common::context();
    let gpu = run_on_gpu(&ctx, t, rays, 0);
    let tracer = RayTracer::new(&t.scene, 0.0);
    let mut errors = Vec::with_capacity(rays.len());
    let mut outliers = Vec::new();
    for (i, (ray, got)) in rays.iter().zip(&gpu).enumerate() {
        let got = DVec3::new(got[0], got[1], got[2]);
        let want = tracer.trace(ray.origin, ray.dir);
        assert!(got.is_finite(), "{label} ray {i}: GPU gave {got}");
        assert!(
            want.is_finite(),
            "{label} ray {i}: the reference gave {want}"
        );
        let err = (got - want).abs().max_element() / want.abs().max_element().max(1.0);
        errors.push(err);
        if err > 1e-3 {
            outliers.push((i, got, want));
        }
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    let p99 = errors[errors.len() * 99 / 100];
    eprintln!(
        "{label}: {} rays, median relative error {median:.2e}, 99th percentile {p99:.2e}, \
         {} above 1e-3",
        rays.len(),
        outliers.len()
    );
    assert!(
        (outliers.len() as f64) <= outlier_fraction * rays.len() as f64,
        "{label}: {} of {} rays differ by more than 1e-3, the first: {:?}",
        outliers.len(),
        rays.len(),
        &outliers[..outliers.len().min(5)]
    );
    // The median ray is a smooth path of a few bounces: its local colours' 1e-5 relative, as the
    // light-model test allows a single one (lavapipe measures ~1e-7 here).
    assert!(
        median <= 1e-5,
        "{label}: median relative error {median:.2e}"
    );
    common::assert_no_validation_messages(&ctx);
}

fn lit(kd: f64) -> Material {
    Material {
        ambient: DVec3::splat(0.2),
        diffuse: DVec3::new(kd, kd * 0.8, kd * 0.6),
        specular: DVec3::splat(0.4),
        shininess: 30.0,
        ..Material::opengl_default("lit")
    }
}

fn mirror(kr: f64) -> Material {
    Material {
        reflectance: Some(DVec3::new(kr, kr, kr * 0.9)),
        ..lit(0.1)
    }
}

fn glass(n: f64, fresnel: Fresnel) -> Material {
    Material {
        ambient: DVec3::ZERO,
        diffuse: DVec3::ZERO,
        specular: DVec3::splat(0.5),
        shininess: 80.0,
        ior: Some(DVec3::splat(n)),
        transparent: true,
        transmittance: DVec3::new(0.95, 0.9, 0.85),
        fresnel,
        ..Material::opengl_default("glass")
    }
}

fn gold() -> Material {
    Material {
        ior: Some(DVec3::new(0.17, 0.35, 1.5)),
        kappa: Some(DVec3::new(3.1, 2.7, 1.9)),
        fresnel: Fresnel::Exact,
        ..lit(0.05)
    }
}

/// The showcase: a floor, a mirror wall, mirror, metal and glass balls, point, spot and
/// directional lights, shadows.
fn showcase(eye: DVec3, materials: Vec<Material>) -> TestScene {
    let mut t = TestScene::new(eye, materials.into_iter().map(rounded).collect());
    let y = -1.0;
    t.quad(
        [
            DVec3::new(-6.0, y, -6.0),
            DVec3::new(-6.0, y, 6.0),
            DVec3::new(6.0, y, 6.0),
            DVec3::new(6.0, y, -6.0),
        ],
        0,
    );
    t.quad(
        [
            DVec3::new(-4.0, -1.0, -3.0),
            DVec3::new(4.0, -1.0, -3.0),
            DVec3::new(4.0, 3.0, -3.5),
            DVec3::new(-4.0, 3.0, -3.5),
        ],
        1,
    );
    // A smooth-shaded triangle: shading normals differ from the geometric one.
    t.triangle(
        [
            DVec3::new(2.5, -1.0, -1.0),
            DVec3::new(3.5, -1.0, 0.5),
            DVec3::new(3.0, 1.0, -0.2),
        ],
        [
            DVec3::new(-0.3, 0.2, 1.0),
            DVec3::new(0.1, 0.3, 1.0),
            DVec3::new(0.0, 0.6, 1.0),
        ],
        0,
    );
    t.sphere(DVec3::new(-1.8, 0.0, -0.5), 1.0, 1);
    t.sphere(DVec3::new(0.6, -0.2, 0.4), 0.8, 2);
    t.sphere(DVec3::new(2.0, -0.5, 1.6), 0.5, 3);
    t.sphere(DVec3::new(-0.4, -0.6, 2.0), 0.4, 4);
    t.light(
        LightKind::Point,
        DVec3::new(2.0, 4.0, 3.0),
        DVec3::NEG_Y,
        1.0,
    );
    t.light(
        LightKind::Directional,
        DVec3::ZERO,
        DVec3::new(-0.3, -1.0, -0.4),
        0.4,
    );
    t.light(
        LightKind::Spot,
        DVec3::new(-2.0, 3.0, 2.0),
        DVec3::new(0.3, -1.0, -0.5),
        0.8,
    );
    t.scene.output.background = DVec3::new(0.1, 0.2, 0.3);
    t.scene.render.shadows = true;
    t.scene.render.max_depth = 6;
    t
}

#[test]
fn mirrors_metal_and_glass_agree_with_the_reference() {
    let eye = DVec3::new(0.5, 1.5, 7.0);
    for fresnel in [Fresnel::Schlick, Fresnel::Exact] {
        let t = showcase(
            eye,
            vec![
                lit(0.7),
                mirror(0.8),
                glass(1.5, fresnel),
                gold(),
                glass(1.33, fresnel),
            ],
        );
        let mut rng = Rng(1);
        let rays = rays_between(&mut rng, 4096, eye, (eye, 0.5), (DVec3::ZERO, 3.0));
        compare(&format!("showcase {fresnel:?}"), &t, &rays, 0.01);
    }
}

#[test]
fn two_sided_lighting_and_far_from_the_origin() {
    // The same scene 1e4 away from the origin, camera with it: the GPU sees the same
    // camera-relative numbers, the reference traces it in world coordinates.
    let shift = DVec3::new(1e4, -1e4, 1e4);
    let eye = DVec3::new(0.5, 1.5, 7.0);
    let mut t = TestScene::new(
        eye + shift,
        vec![
            lit(0.7),
            mirror(0.8),
            glass(1.5, Fresnel::Schlick),
            gold(),
            glass(1.33, Fresnel::Exact),
        ],
    );
    // Rebuild the showcase relative to the shifted eye.
    let base = showcase(eye, t.scene.materials.clone());
    for (object, primitive) in base.scene.objects.iter().zip(&base.primitives) {
        match &object.geometry {
            Geometry::Sphere { center, radius, .. } => {
                t.sphere(*center + shift, *radius, object.material.unwrap_or(0));
            }
            Geometry::Triangles(mesh) => {
                let p = [0, 1, 2].map(|k| mesh.positions[k] + shift);
                let n = [primitive.n0, primitive.n1, primitive.n2].map(|n| n.truncate().as_dvec3());
                t.triangle(p, n, object.material.unwrap_or(0));
            }
            _ => unreachable!("the showcase has spheres and triangles only"),
        }
    }
    for l in &base.scene.lights {
        t.scene.lights.push(Light {
            position: l.position + shift,
            ..l.clone()
        });
    }
    t.scene.output.background = base.scene.output.background;
    t.scene.render = base.scene.render.clone();
    t.scene.lighting.two_side = true;
    let mut rng = Rng(2);
    let rays = rays_between(
        &mut rng,
        4096,
        eye + shift,
        (eye + shift, 0.5),
        (shift, 3.0),
    );
    compare("shifted, two-sided", &t, &rays, 0.01);
}

/// A camera inside glass (every ray starts by leaving it, many totally internally reflected),
/// nested glass, and the stability indices 1, 1.0001, 10 and 0.5.
#[test]
fn inside_glass_tir_and_extreme_indices() {
    for n in [1.5, 1.0, 1.0001, 10.0, 0.5] {
        for fresnel in [Fresnel::Schlick, Fresnel::Exact] {
            let eye = DVec3::new(0.1, 0.2, 0.3);
            let mut t = TestScene::new(
                eye,
                vec![
                    lit(0.7),
                    glass(n, fresnel),
                    glass(1.2 * n, fresnel),
                    mirror(0.9),
                ],
            );
            t.quad(
                [
                    DVec3::new(-6.0, -3.0, -6.0),
                    DVec3::new(-6.0, -3.0, 6.0),
                    DVec3::new(6.0, -3.0, 6.0),
                    DVec3::new(6.0, -3.0, -6.0),
                ],
                0,
            );
            t.sphere(DVec3::ZERO, 2.0, 1);
            t.sphere(DVec3::new(0.8, -0.5, 0.0), 0.6, 2);
            t.sphere(DVec3::new(3.0, -2.0, 0.0), 1.0, 3);
            t.light(
                LightKind::Point,
                DVec3::new(1.0, 4.0, 1.0),
                DVec3::NEG_Y,
                1.0,
            );
            t.scene.render.shadows = true;
            t.scene.render.max_depth = 12;
            // Rays that leave carry their path weight to the background: it must show.
            t.scene.output.background = DVec3::new(0.3, 0.5, 0.7);
            let mut rng = Rng(3);
            let mut rays = rays_between(&mut rng, 2048, eye, (eye, 0.2), (DVec3::ZERO, 4.0));
            // From outside, grazing the outer sphere: cos_i from 1e-2 down to ~1e-5.
            for k in 0..256 {
                let miss = 2.0 * (1.0 - 1e-4 * f64::from(k) / 256.0);
                rays.push(Ray {
                    origin: r32(DVec3::new(-5.0, 0.0, miss)),
                    dir: DVec3::X,
                    second: DVec3::ZERO,
                });
            }
            // Inside glass, most rays meet the critical angle's discontinuity at least once and
            // some branch through dozens of paths, each of which can flip: a looser count.
            compare(&format!("inside glass n={n} {fresnel:?}"), &t, &rays, 0.03);
        }
    }
}

/// Two facing mirrors at max_depth 64 (min_weight ends the chains), grazing rays along the floor,
/// and a light of intensity 1e6: finite and as the reference.
#[test]
fn facing_mirrors_grazing_rays_and_a_bright_light() {
    let eye = DVec3::new(0.0, 0.0, 0.0);
    let mut t = TestScene::new(eye, vec![lit(0.7), mirror(0.95)]);
    t.quad(
        [
            DVec3::new(-20.0, -20.0, -2.0),
            DVec3::new(20.0, -20.0, -2.0),
            DVec3::new(20.0, 20.0, -2.0),
            DVec3::new(-20.0, 20.0, -2.0),
        ],
        1,
    );
    t.quad(
        [
            DVec3::new(-20.0, -20.0, 2.0),
            DVec3::new(-20.0, 20.0, 2.0),
            DVec3::new(20.0, 20.0, 2.0),
            DVec3::new(20.0, -20.0, 2.0),
        ],
        1,
    );
    t.quad(
        [
            DVec3::new(-20.0, -1.0, -2.0),
            DVec3::new(-20.0, -1.0, 2.0),
            DVec3::new(20.0, -1.0, 2.0),
            DVec3::new(20.0, -1.0, -2.0),
        ],
        0,
    );
    t.sphere(DVec3::new(1.0, -0.5, 0.5), 0.5, 1);
    t.light(
        LightKind::Point,
        DVec3::new(0.5, 1.5, 0.0),
        DVec3::NEG_Y,
        1e6,
    );
    t.scene.render.shadows = true;
    t.scene.render.max_depth = 64;
    t.scene.render.min_weight = 0.001;
    let mut rng = Rng(4);
    let mut rays = rays_between(
        &mut rng,
        2048,
        eye,
        (eye, 0.3),
        (DVec3::new(0.0, 0.0, -2.0), 1.0),
    );
    // Grazing the floor: origins just above it, directions nearly parallel to it.
    for k in 0..256 {
        let a = k as f64 * 0.1;
        rays.push(Ray {
            origin: r32(DVec3::new(-3.0, -1.0 + 1e-3, 0.0)),
            dir: r32(DVec3::new(a.cos(), -1e-4 * (k % 3) as f64, a.sin()).normalize()),
            second: DVec3::ZERO,
        });
    }
    compare("facing mirrors", &t, &rays, 0.02);
}

/// The shader's offset_ray_origin with its own intersection tests: rays spawned from random
/// triangles and spheres (sizes 1e-3 to 1e3, 1 to 100 sizes from the camera) never hit their own
/// surface: a triangle never again, a sphere never again outward, and inward only on its far side.
#[test]
fn spawned_rays_never_hit_their_own_surface_on_the_gpu() {
    let ctx = common::context();
    let mut rng = Rng(5);
    let mut t = TestScene::new(DVec3::ZERO, vec![lit(0.5)]);
    let mut targets = Vec::new();
    let count = 256;
    for k in 0..count {
        let scale = 10f64.powf(rng.range(-3.0, 3.0));
        // Apart from each other: primitive k lives in its own direction, at its own distance.
        let centre = rng.unit() * scale * 10f64.powf(rng.range(0.3, 2.0));
        if k % 2 == 0 {
            let p = [0, 1, 2].map(|_| centre + rng.unit() * scale * rng.range(0.3, 1.0));
            t.flat_triangle(p, 0);
        } else {
            t.sphere(centre, scale, 0);
        }
        targets.push((centre, scale));
    }
    let mut rays = Vec::new();
    let mut owner = Vec::new();
    for (k, &(centre, scale)) in targets.iter().enumerate() {
        for _ in 0..32 {
            let target = if k % 2 == 0 {
                let p = &t.primitives[k];
                let (u, v) = (rng.next(), rng.next());
                let (u, v) = if u + v > 1.0 {
                    (1.0 - u, 1.0 - v)
                } else {
                    (u, v)
                };
                let [a, b, c] = [p.p0, p.p1, p.p2].map(|q| q.truncate().as_dvec3());
                a + (b - a) * u + (c - a) * v
            } else {
                centre + rng.unit() * scale
            };
            let from = target + rng.unit() * scale * 0.5;
            rays.push(Ray {
                origin: r32(from),
                dir: r32((target - from).normalize()),
                second: r32(rng.unit()),
            });
            owner.push(k);
        }
    }
    let results = run_on_gpu(&ctx, &t, &rays, 1);
    let mut checked = 0;
    for (i, (r, ray)) in results.iter().zip(&rays).enumerate() {
        let [first, second, t2, cos] = *r;
        if first < 0.0 || first as usize != owner[i] {
            // Missed, or met a neighbour first: nothing to check.
            continue;
        }
        checked += 1;
        let k = first as usize;
        if second as usize != k || second < 0.0 {
            continue;
        }
        if k % 2 == 0 {
            panic!(
                "ray {i}: spawned along {} it hit its own triangle {k} at {t2}",
                ray.second
            );
        }
        assert!(
            cos < 0.0,
            "ray {i}: spawned outward (cos {cos}) it hit its own sphere {k} at {t2}"
        );
        // Inward: the far side, a chord away (never the near side, at ~0).
        let (_, radius) = targets[k];
        let chord = 2.0 * radius * -cos;
        if chord > 1e-2 * radius {
            assert!(
                t2 > 0.5 * chord,
                "ray {i}: spawned inward into sphere {k} it met the near side at {t2} (chord {chord})"
            );
        }
    }
    eprintln!("spawning: {checked} spawned rays checked");
    assert!(
        checked > rays.len() / 2,
        "only {checked} rays reached their own primitive"
    );
    common::assert_no_validation_messages(&ctx);
}

/// fresnel.glsl against src/reference/fresnel.rs over random and extreme cases: cosines from
/// grazing to normal, indices 0.05 to 10 (and 1, 1.0001, 10, 0.5), kappa 0 to 8, both ways.
///
/// Threshold: 1e-5 absolute (F is in [0, 1]) where the f32 complex arithmetic is well
/// conditioned; near the critical angle cos_t = sqrt(1 - sin2_t) turns the f32 rounding of
/// sin2_t (~6e-8) into ~sqrt(6e-8) = 2.4e-4 in cos_t, and F follows it there, so a case
/// within 1e-3 of the critical angle's cos_t = 0 gets 1e-3.
#[test]
fn fresnel_agrees_with_the_reference() {
    use lampa::reference::fresnel;
    let ctx = common::context();
    let mut rng = Rng(6);
    let pick = |rng: &mut Rng, specials: &[f64], lo: f64, hi: f64| {
        let k = (rng.next() * (specials.len() + 2) as f64) as usize;
        specials
            .get(k)
            .copied()
            .unwrap_or_else(|| rng.range(lo, hi))
    };
    let mut rays = Vec::new();
    for _ in 0..8192 {
        let cos = r32(DVec3::splat(pick(&mut rng, &[0.0, 1e-6, 1.0], 0.0, 1.0))).x;
        let inverse = rng.next() < 0.5;
        let n = r32(DVec3::new(
            pick(&mut rng, &[1.0, 1.0001, 10.0, 0.5], 0.05, 10.0),
            pick(&mut rng, &[1.5], 0.05, 10.0),
            pick(&mut rng, &[0.17], 0.05, 10.0),
        ));
        let kappa = r32(DVec3::new(
            pick(&mut rng, &[0.0], 0.0, 8.0),
            pick(&mut rng, &[0.0, 3.1], 0.0, 8.0),
            0.0,
        ));
        rays.push(Ray {
            origin: DVec3::new(cos, if inverse { 1.0 } else { 0.0 }, 0.0),
            dir: n,
            second: kappa,
        });
    }
    let t = TestScene::new(DVec3::ZERO, vec![lit(0.5)]);
    let exact = run_on_gpu(&ctx, &t, &rays, 2);
    let schlick = run_on_gpu(&ctx, &t, &rays, 3);
    let mut worst = [0.0f64; 2];
    for (i, ray) in rays.iter().enumerate() {
        let (cos, inverse) = (ray.origin.x, ray.origin.y > 0.5);
        let want_exact = fresnel::exact3(cos, ray.dir, ray.second, inverse);
        let want_schlick = fresnel::schlick(fresnel::f0(ray.dir, ray.second), cos);
        for c in 0..3 {
            // Distance from the critical angle: 1 - sin2_t for a real index.
            let eta = if inverse {
                1.0 / ray.dir[c]
            } else {
                ray.dir[c]
            };
            let near_critical =
                ray.second[c] == 0.0 && ((1.0 - (1.0 - cos * cos) / (eta * eta)).abs() < 1e-3);
            let tolerance = if near_critical { 1e-3 } else { 1e-5 };
            let got = [exact[i][c], schlick[i][c]];
            let want = [want_exact[c], want_schlick[c]];
            for k in 0..2 {
                let err = (got[k] - want[k]).abs();
                assert!(
                    err <= tolerance,
                    "case {i} channel {c} ({}): GPU {} reference {} (cos {cos}, n {}, kappa {}, \
                     inverse {inverse})",
                    ["exact", "schlick"][k],
                    got[k],
                    want[k],
                    ray.dir[c],
                    ray.second[c]
                );
                if !near_critical {
                    worst[k] = worst[k].max(err);
                }
            }
        }
    }
    eprintln!(
        "fresnel: {} cases, worst error exact {:.2e}, schlick {:.2e}",
        rays.len(),
        worst[0],
        worst[1]
    );
    common::assert_no_validation_messages(&ctx);
}

/// Glass without pruning (min_weight 0): every hit inside branches in two down to max_depth, the
/// deepest tree the loop's stack (MAX_DEPTH + 1 entries) must hold. Were it too small, the rays
/// it could not hold would return the background and differ from the reference.
#[test]
fn unpruned_glass_trees_fit_the_stack() {
    let eye = DVec3::new(0.0, 0.0, 4.0);
    let mut t = TestScene::new(
        eye,
        vec![
            lit(0.7),
            // A constant kr = kt = 0.5: the deep paths of the tree keep their weight.
            Material {
                reflectance: Some(DVec3::splat(0.5)),
                transmittance: DVec3::ONE,
                ..glass(1.5, Fresnel::Exact)
            },
            Material {
                reflectance: Some(DVec3::splat(0.5)),
                transmittance: DVec3::ONE,
                ..glass(1.8, Fresnel::Schlick)
            },
        ],
    );
    t.quad(
        [
            DVec3::new(-6.0, -2.0, -6.0),
            DVec3::new(-6.0, -2.0, 6.0),
            DVec3::new(6.0, -2.0, 6.0),
            DVec3::new(6.0, -2.0, -6.0),
        ],
        0,
    );
    t.sphere(DVec3::ZERO, 1.2, 1);
    t.sphere(DVec3::new(0.2, 0.1, 0.0), 0.5, 2);
    t.light(
        LightKind::Point,
        DVec3::new(1.0, 4.0, 1.0),
        DVec3::NEG_Y,
        1.0,
    );
    t.scene.output.background = DVec3::new(0.3, 0.5, 0.7);
    t.scene.render.min_weight = 0.0;
    t.scene.render.max_depth = 10;
    let mut rng = Rng(7);
    let rays = rays_between(&mut rng, 512, eye, (eye, 0.1), (DVec3::ZERO, 1.0));
    compare("unpruned glass", &t, &rays, 0.02);
}
