//! `shaders/include/lighting.glsl`, run in a compute shader over many random and extreme cases,
//! against the double-precision reference `lampa::reference::light`: the two statements of the
//! light model must agree.

use crate::common;

use crate::common::rng::{Draw, XorShift as Rng};
use ash::vk;
use glam::{DVec3, Vec4};
use gpu_allocator::MemoryLocation;
use lampa::gpu::commands::Commands;
use lampa::gpu::compute::{Binding, ComputeDesc, ComputePipeline};
use lampa::gpu::pipeline::SpecConstants;
use lampa::gpu::types::{GpuFrame, GpuLight, GpuMaterial};
use lampa::gpu::{Buffer, Context};
use lampa::reference::light::{light_contribution, saturate};
use lampa::scene::{LightKind, Material, PosedLight};
use std::sync::Arc;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct GpuCase {
    x: Vec4,
    n: Vec4,
    v: Vec4,
    global_ambient: Vec4,
}

#[derive(Clone)]
struct Case {
    material: Material,
    light: PosedLight,
    x: DVec3,
    n: DVec3,
    v: DVec3,
    global_ambient: DVec3,
}

/// Rounds every input to f32 first, so the reference sees exactly what the GPU sees and the
/// comparison measures arithmetic alone.
fn f32_round(v: DVec3) -> DVec3 {
    v.as_vec3().as_dvec3()
}

impl Case {
    fn rounded(mut self) -> Self {
        let m = &mut self.material;
        for c in [
            &mut m.ambient,
            &mut m.diffuse,
            &mut m.specular,
            &mut m.emission,
        ] {
            *c = f32_round(*c);
        }
        m.shininess = m.shininess as f32 as f64;
        let l = &mut self.light;
        for c in [
            &mut l.position,
            &mut l.direction,
            &mut l.ambient,
            &mut l.diffuse,
            &mut l.specular,
            &mut l.attenuation,
        ] {
            *c = f32_round(*c);
        }
        l.exponent = l.exponent as f32 as f64;
        self.x = f32_round(self.x);
        self.n = f32_round(self.n);
        self.v = f32_round(self.v);
        self.global_ambient = f32_round(self.global_ambient);
        self
    }

    fn reference(&self) -> DVec3 {
        let m = &self.material;
        saturate(
            saturate(m.emission + saturate(m.ambient * self.global_ambient))
                + light_contribution(m, &self.light, self.x, self.n, self.v),
        )
    }
}

fn run_on_gpu(ctx: &Arc<Context>, cases: &[Case]) -> Vec<DVec3> {
    // The renderer's own conversions, so the test covers what frames upload.
    let lights: Vec<GpuLight> = cases
        .iter()
        .map(|c| lampa::renderer::gpu_light(&c.light, DVec3::ZERO))
        .collect();
    let materials: Vec<GpuMaterial> = cases
        .iter()
        .map(|c| lampa::renderer::gpu_material(&c.material, 0))
        .collect();
    let gpu_cases: Vec<GpuCase> = cases
        .iter()
        .map(|c| GpuCase {
            x: c.x.as_vec3().extend(0.0),
            n: c.n.as_vec3().extend(0.0),
            v: c.v.as_vec3().extend(0.0),
            global_ambient: c.global_ambient.as_vec3().extend(0.0),
        })
        .collect();
    let storage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let buffers = [
        Buffer::with_data(ctx, "lights", bytemuck::cast_slice(&lights), storage).unwrap(),
        Buffer::with_data(ctx, "materials", bytemuck::cast_slice(&materials), storage).unwrap(),
        Buffer::with_data(ctx, "cases", bytemuck::cast_slice(&gpu_cases), storage).unwrap(),
        Buffer::new(
            ctx,
            "results",
            (cases.len() * 16) as u64,
            storage,
            MemoryLocation::GpuToCpu,
        )
        .unwrap(),
    ];
    use lampa::shaders::{binding, spec_id};
    let spec = SpecConstants::default()
        .u32(spec_id::LIGHT_COUNT, "LIGHT_COUNT", 1)
        .bool(spec_id::HAS_DIRECTIONAL, "HAS_DIRECTIONAL", true)
        .bool(spec_id::HAS_POINT, "HAS_POINT", true)
        .bool(spec_id::HAS_SPOT, "HAS_SPOT", true);
    let mut compute = ComputePipeline::new(
        ctx,
        &ComputeDesc {
            name: "light-model cases",
            code: lampa::shaders::TEST_LIGHTING_CASES_COMP,
            spec: &spec,
            bindings: &[Binding::StorageBuffer; 4],
            push_constant_bytes: std::mem::size_of::<GpuFrame>() as u32,
            sets: 1,
            full_subgroups: false,
        },
    )
    .unwrap();
    for (b, buffer) in [
        binding::LIGHTS,
        binding::MATERIALS,
        binding::CASES,
        binding::RESULTS,
    ]
    .into_iter()
    .zip(&buffers)
    {
        compute.bind_buffer(0, b, buffer);
    }

    let mut commands = Commands::new(ctx, 1).unwrap();
    let mut rec = commands.begin(0).unwrap();
    let groups = (cases.len() as u32).div_ceil(64);
    let frame = GpuFrame::default();
    compute.dispatch(&mut rec, 0, bytemuck::bytes_of(&frame), [groups, 1, 1]);
    let to_host = [vk::MemoryBarrier2::default()
        .src_stage_mask(vk::PipelineStageFlags2::COMPUTE_SHADER)
        .src_access_mask(vk::AccessFlags2::SHADER_STORAGE_WRITE)
        .dst_stage_mask(vk::PipelineStageFlags2::HOST)
        .dst_access_mask(vk::AccessFlags2::HOST_READ)];
    rec.barrier(&vk::DependencyInfo::default().memory_barriers(&to_host));
    commands.submit(rec).unwrap();
    commands.wait(0, "the light-model cases").unwrap();
    let results: Vec<Vec4> = bytemuck::cast_slice(buffers[3].read().unwrap()).to_vec();
    results
        .iter()
        .take(cases.len())
        .map(|r| r.truncate().as_dvec3())
        .collect()
}

fn random_case(rng: &mut Rng) -> Case {
    let kind = match (rng.next() * 3.0) as u32 {
        0 => LightKind::Directional,
        1 => LightKind::Point,
        _ => LightKind::Spot,
    };
    let n = rng.unit();
    Case {
        material: Material {
            ambient: rng.colour(),
            diffuse: rng.colour(),
            specular: rng.colour(),
            shininess: if rng.next() < 0.1 {
                0.0
            } else {
                rng.range(1.0, 200.0)
            },
            emission: rng.colour() * 0.2,
            ..Material::opengl_default("random")
        },
        light: PosedLight {
            kind,
            position: DVec3::new(
                rng.range(-5.0, 5.0),
                rng.range(-5.0, 5.0),
                rng.range(-5.0, 5.0),
            ),
            direction: rng.unit(),
            ambient: rng.colour() * 0.3,
            diffuse: rng.colour(),
            specular: rng.colour(),
            attenuation: DVec3::new(
                rng.range(0.2, 1.0),
                rng.range(0.0, 0.5),
                rng.range(0.0, 0.2),
            ),
            cutoff: rng.range(5.0, 90.0),
            exponent: rng.range(0.0, 64.0),
        },
        x: DVec3::new(
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
        ),
        n,
        v: rng.unit(),
        global_ambient: rng.colour() * 0.3,
    }
}

/// The tolerance for one case. f32 rounds each input and operation by ~6e-8 relative; sums of a
/// few products stay within 1e-5 relative. `pow(N.H, s)` multiplies the relative error of N.H by
/// `s` (its condition number), so the specular term gets `s` times 1e-7 on top; and the spot
/// factor likewise with its exponent.
fn tolerance(case: &Case, reference: DVec3) -> f64 {
    let amplification = 1.0 + case.material.shininess + case.light.exponent;
    1e-5 * reference.abs().max_element().max(1e-3)
        + 2e-7 * amplification * reference.abs().max_element()
}

fn compare(cases: &[Case], label: &str) {
    let ctx = common::context();
    let cases: Vec<Case> = cases.iter().cloned().map(Case::rounded).collect();
    let gpu = run_on_gpu(&ctx, &cases);
    let mut worst_relative = 0.0f64;
    for (i, (case, got)) in cases.iter().zip(&gpu).enumerate() {
        let want = case.reference();
        assert!(got.is_finite(), "{label} case {i}: GPU gave {got:?}");
        let err = (*got - want).abs().max_element();
        let tol = tolerance(case, want);
        assert!(
            err <= tol,
            "{label} case {i}: GPU {got:?}, reference {want:?}, error {err:.3e} > {tol:.3e}\n{:?} {:?} x={:?} n={:?} v={:?}",
            case.material, case.light, case.x, case.n, case.v
        );
        worst_relative = worst_relative.max(err / want.abs().max_element().max(1e-3));
    }
    eprintln!(
        "{label}: {} cases, worst relative error {worst_relative:.2e}",
        cases.len()
    );
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn random_cases_agree_with_the_reference() {
    let mut rng = Rng(0x5eed_1a3b_a000_0001);
    let cases: Vec<Case> = (0..20_000).map(|_| random_case(&mut rng)).collect();
    compare(&cases, "random");
}

#[test]
fn extreme_cases_are_finite_and_agree_with_the_reference() {
    let mut rng = Rng(42);
    let base = random_case(&mut rng);
    let point = |mut c: Case| {
        c.light.kind = LightKind::Point;
        c
    };
    let spot = |mut c: Case| {
        c.light.kind = LightKind::Spot;
        c
    };
    let mut cases = Vec::new();
    let up = DVec3::Y;
    // H of opposite L and V: a directional light from straight below the viewer's line.
    let mut c = base.clone();
    c.light.kind = LightKind::Directional;
    c.light.direction = DVec3::new(0.0, 0.0, 1.0);
    c.v = DVec3::new(0.0, 0.0, 1.0);
    c.n = DVec3::new(0.6, 0.0, -0.8).normalize();
    for s in [0.0, 1.0, 10000.0] {
        c.material.shininess = s;
        cases.push(c.clone());
    }
    // A light exactly at the surface point, with and without constant attenuation.
    for k0 in [0.0, 1.0] {
        let mut c = point(base.clone());
        c.light.position = c.x;
        c.light.attenuation = DVec3::new(k0, 0.0, 1.0);
        cases.push(c.clone());
        cases.push(spot(c));
    }
    // Shininess 0 and 10000, head-on and grazing.
    for s in [0.0, 10000.0] {
        for n in [up, DVec3::new(1.0, 1e-4, 0.0).normalize()] {
            let mut c = point(base.clone());
            c.x = DVec3::ZERO;
            c.n = n;
            c.light.position = DVec3::new(0.3, 2.0, 0.1);
            c.v = DVec3::new(-0.2, 1.0, 0.3).normalize();
            c.material.shininess = s;
            cases.push(c);
        }
    }
    // Cutoff 0 (off axis: unlit) and 90 (a hemisphere), exponent 0 and 128.
    for (cutoff, exponent) in [
        (0.0, 0.0),
        (0.0, 128.0),
        (90.0, 0.0),
        (90.0, 128.0),
        (45.0, 128.0),
    ] {
        let mut c = spot(base.clone());
        c.x = DVec3::ZERO;
        c.n = up;
        c.light.position = DVec3::new(0.5, 3.0, 0.0);
        c.light.direction = DVec3::new(0.0, -1.0, 0.0);
        c.light.cutoff = cutoff;
        c.light.exponent = exponent;
        cases.push(c);
    }
    // Issue 15: the largest colours saturate (they gave NaN and infinity), and a light beyond
    // 1.8e19, whose squared distance overflows f32, still lights.
    for kind in [LightKind::Directional, LightKind::Point, LightKind::Spot] {
        for attenuation in [DVec3::X, DVec3::new(0.0, 0.0, 1e-30)] {
            let mut c = base.clone();
            c.light.kind = kind;
            c.light.attenuation = attenuation;
            c.light.cutoff = 90.0;
            let big = DVec3::splat(1e30);
            (c.light.ambient, c.light.diffuse, c.light.specular) = (big, big, big);
            let m = &mut c.material;
            (m.ambient, m.diffuse, m.specular, m.emission) = (big, big, big, big);
            c.global_ambient = big;
            cases.push(c);
        }
    }
    for d in [3.5e19, 1e37] {
        let mut c = point(base.clone());
        c.x = DVec3::ZERO;
        c.n = up;
        c.light.attenuation = DVec3::X;
        c.light.position = DVec3::new(0.3, 1.0, 0.2).normalize() * d;
        cases.push(c.clone());
        cases.push(spot(c));
    }
    // A zero normal: emission and ambient terms only.
    for kind in [LightKind::Directional, LightKind::Point, LightKind::Spot] {
        let mut c = base.clone();
        c.light.kind = kind;
        c.n = DVec3::ZERO;
        cases.push(c);
    }
    compare(&cases, "extreme");
}
