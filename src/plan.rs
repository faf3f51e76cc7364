//! Scene -> Plan: which passes run, which pipelines with which specialisation constants, which
//! buffers of what size, and what was left out and why. Knows nothing of Vulkan: the device's
//! capabilities come in as plain numbers, so plans are tested without a device.

use crate::scene::tessellate::WorldMesh;
use crate::scene::{LightKind, Mode, Scene, Shading};
use serde::Serialize;

/// What the planner needs to know of the device.
#[derive(Clone, Debug)]
pub struct DeviceCaps {
    pub name: String,
    pub max_image_dimension: u32,
    /// Sample counts usable for both colour and depth attachments.
    pub sample_counts: Vec<u32>,
    pub max_storage_buffer_range: u64,
    /// Device-local memory, all heaps together.
    pub device_memory_bytes: u64,
    /// The largest single allocation (maxMemoryAllocationSize).
    pub max_allocation_bytes: u64,
}

impl DeviceCaps {
    /// A device that can do everything the scene format allows, for planning without a device.
    pub fn unlimited() -> Self {
        DeviceCaps {
            name: "(any device)".into(),
            max_image_dimension: 65536,
            sample_counts: vec![1, 2, 4, 8],
            max_storage_buffer_range: u64::from(u32::MAX),
            device_memory_bytes: u64::MAX,
            max_allocation_bytes: u64::MAX,
        }
    }
}

/// One specialisation constant: the shader's `constant_id`, its name there, and its value.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SpecConstant {
    pub name: String,
    pub id: u32,
    pub value: u32,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PassPlan {
    pub name: String,
    pub pipeline: String,
    pub specialisation: Vec<SpecConstant>,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct BufferPlan {
    pub name: String,
    pub bytes: u64,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct LeftOut {
    pub what: String,
    pub reason: String,
}

/// How the requested anti-aliasing is reached: hardware MSAA with `msaa` samples, repeated over
/// `jitter_passes` sub-pixel-shifted renders that are averaged (for counts the device lacks).
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq)]
pub struct Sampling {
    pub requested: u32,
    pub msaa: u32,
    pub jitter_passes: u32,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Plan {
    pub device: String,
    pub mode: String,
    pub shading: String,
    pub width: u32,
    pub height: u32,
    pub sampling: Sampling,
    pub passes: Vec<PassPlan>,
    /// Indices into `Scene::lights` of the lights kept.
    pub lights: Vec<usize>,
    /// Indices into `Scene::materials` of the materials uploaded: those some triangle uses, and
    /// their back materials with two-sided lighting. The GPU's material `i` is `materials[i]`.
    pub materials: Vec<usize>,
    pub left_out: Vec<LeftOut>,
    pub buffers: Vec<BufferPlan>,
    pub triangles: u64,
    pub vertices: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The scene asks for what this device cannot do at all (an input error).
    #[error("{0}")]
    Unsupported(String),
    /// The scene needs more device memory than the device has: found before allocating anything.
    #[error(
        "not enough device memory for {what}: {needed_mib:.1} MiB needed, {available_mib:.1} MiB \
         available on {device}; use fewer --samples or a smaller --width/--height"
    )]
    OutOfMemory {
        what: String,
        needed_mib: f64,
        available_mib: f64,
        device: String,
    },
}

impl PlanError {
    /// 2 for a scene the device can never render, 1 for running out of memory.
    pub fn exit_code(&self) -> i32 {
        match self {
            PlanError::Unsupported(_) => 2,
            PlanError::OutOfMemory { .. } => 1,
        }
    }
}

/// Specialisation constant ids, as `shaders/include/lighting.glsl` and the raster shaders declare.
pub mod spec_id {
    pub const LIGHT_COUNT: u32 = 0;
    pub const HAS_DIRECTIONAL: u32 = 1;
    pub const HAS_POINT: u32 = 2;
    pub const HAS_SPOT: u32 = 3;
    pub const LOCAL_VIEWER: u32 = 4;
    pub const TWO_SIDE: u32 = 5;
    pub const VERTEX_SHADING: u32 = 6;
}

/// A light whose ambient, diffuse and specular colours are all zero adds nothing anywhere.
fn contributes(light: &crate::scene::Light) -> bool {
    light.ambient.max_element() > 0.0
        || light.diffuse.max_element() > 0.0
        || light.specular.max_element() > 0.0
}

/// Byte sizes of what the raster pass uploads, per unit.
pub const VERTEX_BYTES: u64 = 28;
pub const INDEX_BYTES: u64 = 4;
pub const LIGHT_BYTES: u64 = 112;
pub const MATERIAL_BYTES: u64 = 80;
/// Frames in flight: the light buffer and the readback buffer exist once per slot.
pub const FRAME_SLOTS: u64 = 2;

pub fn plan(scene: &Scene, caps: &DeviceCaps, world: &WorldMesh) -> Result<Plan, PlanError> {
    let triangles = world.triangles.len() as u64;
    let vertices = world.positions.len() as u64;
    // Indices are 32-bit, and a vertex shared by triangles of different materials is duplicated
    // (at most three per triangle).
    if triangles.saturating_mul(3) > u64::from(u32::MAX) {
        return Err(PlanError::Unsupported(format!(
            "the scene has {triangles} triangles; lampa draws at most {} (32-bit indices)",
            u32::MAX / 3
        )));
    }
    let out = &scene.output;
    if out.width > caps.max_image_dimension || out.height > caps.max_image_dimension {
        return Err(PlanError::Unsupported(format!(
            "{}x{} is larger than this device's largest image ({} pixels a side, {})",
            out.width, out.height, caps.max_image_dimension, caps.name
        )));
    }
    let traced = scene.materials.iter().any(|m| m.is_traced()) || scene.render.shadows;
    let mode = match scene.render.mode {
        Mode::Auto | Mode::Raster => Mode::Raster,
        other => other,
    };
    if mode != Mode::Raster {
        return Err(PlanError::Unsupported(format!(
            "mode `{}` needs the ray-tracing compute pass, which this version of lampa does not \
             have yet; use mode = \"raster\" (or \"auto\")",
            if mode == Mode::Hybrid {
                "hybrid"
            } else {
                "raytrace"
            }
        )));
    }
    let mut left_out = vec![LeftOut {
        what: "trace pass, BVH, G-buffer".into(),
        reason: if traced {
            "mode is raster: mirrors, refraction and shadows are not traced".into()
        } else {
            "nothing in the scene reflects, refracts or casts shadow rays".into()
        },
    }];

    let mut lights = Vec::new();
    for (i, light) in scene.lights.iter().enumerate() {
        if contributes(light) {
            lights.push(i);
        } else {
            left_out.push(LeftOut {
                what: format!("light[{i}]"),
                reason: "its ambient, diffuse and specular colours are all zero".into(),
            });
        }
    }
    let materials = used_materials(scene, world);
    for (i, m) in scene.materials.iter().enumerate() {
        if !materials.contains(&i) {
            left_out.push(LeftOut {
                what: format!("material `{}`", m.name),
                reason: "no triangle uses it".into(),
            });
        }
    }
    let has = |kind: LightKind| lights.iter().any(|&i| scene.lights[i].kind == kind);
    let vertex_shading = scene.render.shading == Shading::Vertex;
    let spec = [
        ("LIGHT_COUNT", spec_id::LIGHT_COUNT, lights.len() as u32),
        (
            "HAS_DIRECTIONAL",
            spec_id::HAS_DIRECTIONAL,
            has(LightKind::Directional) as u32,
        ),
        (
            "HAS_POINT",
            spec_id::HAS_POINT,
            has(LightKind::Point) as u32,
        ),
        ("HAS_SPOT", spec_id::HAS_SPOT, has(LightKind::Spot) as u32),
        (
            "LOCAL_VIEWER",
            spec_id::LOCAL_VIEWER,
            scene.lighting.local_viewer as u32,
        ),
        (
            "TWO_SIDE",
            spec_id::TWO_SIDE,
            scene.lighting.two_side as u32,
        ),
        (
            "VERTEX_SHADING",
            spec_id::VERTEX_SHADING,
            vertex_shading as u32,
        ),
    ]
    .into_iter()
    .map(|(name, id, value)| SpecConstant {
        name: name.to_string(),
        id,
        value,
    })
    .collect();
    for (kind, name) in [
        (LightKind::Directional, "directional"),
        (LightKind::Point, "point"),
        (LightKind::Spot, "spot"),
    ] {
        if !has(kind) {
            left_out.push(LeftOut {
                what: format!("{name}-light code"),
                reason: format!("no {name} light is kept (specialised away)"),
            });
        }
    }

    let sampling = sampling(out.samples, &caps.sample_counts);
    if sampling.jitter_passes > 1 {
        left_out.push(LeftOut {
            what: format!("{}x hardware MSAA", out.samples),
            reason: format!(
                "the device offers {:?} samples; {} jittered renders of {}x MSAA are averaged",
                caps.sample_counts, sampling.jitter_passes, sampling.msaa
            ),
        });
    }

    let pixels = u64::from(out.width) * u64::from(out.height);
    let mut buffers = vec![
        BufferPlan {
            name: "vertices".into(),
            bytes: vertices * VERTEX_BYTES,
        },
        BufferPlan {
            name: "indices".into(),
            bytes: triangles * 3 * INDEX_BYTES,
        },
        BufferPlan {
            name: "materials".into(),
            bytes: materials.len().max(1) as u64 * MATERIAL_BYTES,
        },
        BufferPlan {
            name: format!("lights (x{FRAME_SLOTS} frames in flight)"),
            bytes: FRAME_SLOTS * lights.len().max(1) as u64 * LIGHT_BYTES,
        },
        BufferPlan {
            name: format!("readback (x{FRAME_SLOTS} frames in flight)"),
            bytes: FRAME_SLOTS * pixels * 16,
        },
        BufferPlan {
            name: "colour target (RGBA32F)".into(),
            bytes: pixels * 16 * u64::from(sampling.msaa),
        },
        BufferPlan {
            name: "depth target (D32F, reversed Z)".into(),
            bytes: pixels * 4 * u64::from(sampling.msaa),
        },
    ];
    if sampling.msaa > 1 {
        buffers.push(BufferPlan {
            name: "resolved colour (RGBA32F)".into(),
            bytes: pixels * 16,
        });
    }
    // Storage buffers must fit the device's range for the shaders to see them whole.
    for b in buffers
        .iter()
        .filter(|b| b.name.starts_with("lights") || b.name == "materials")
    {
        let per_copy = if b.name.starts_with("lights") {
            b.bytes / FRAME_SLOTS
        } else {
            b.bytes
        };
        if per_copy > caps.max_storage_buffer_range {
            return Err(PlanError::Unsupported(format!(
                "{} need {per_copy} bytes; this device's storage buffers hold at most {}",
                b.name, caps.max_storage_buffer_range
            )));
        }
    }
    // Checked before allocating anything: one resource past the device's largest allocation, or
    // all together past its memory, would fail half-way through the upload.
    let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
    for b in &buffers {
        let one = if b.name.contains("frames in flight") {
            b.bytes / FRAME_SLOTS
        } else {
            b.bytes
        };
        if one > caps.max_allocation_bytes {
            return Err(PlanError::OutOfMemory {
                what: format!("one {}", b.name),
                needed_mib: mib(one),
                available_mib: mib(caps.max_allocation_bytes),
                device: format!("{} as its largest single allocation", caps.name),
            });
        }
    }
    let total: u64 = buffers.iter().map(|b| b.bytes).sum();
    if total > caps.device_memory_bytes {
        return Err(PlanError::OutOfMemory {
            what: "the scene's buffers and targets together".into(),
            needed_mib: mib(total),
            available_mib: mib(caps.device_memory_bytes),
            device: caps.name.clone(),
        });
    }

    Ok(Plan {
        device: caps.name.clone(),
        mode: "raster".into(),
        shading: if vertex_shading { "vertex" } else { "pixel" }.into(),
        width: out.width,
        height: out.height,
        sampling,
        passes: vec![PassPlan {
            name: "raster".into(),
            pipeline: "raster/mesh.vert + raster/mesh.frag".into(),
            specialisation: spec,
        }],
        lights,
        materials,
        left_out,
        buffers,
        triangles,
        vertices,
    })
}

/// The materials some triangle uses, and with two-sided lighting their back materials, in
/// ascending order.
fn used_materials(scene: &Scene, world: &WorldMesh) -> Vec<usize> {
    let mut used = vec![false; scene.materials.len()];
    for &m in &world.triangle_material {
        let m = m as usize;
        if m < used.len() {
            used[m] = true;
            if scene.lighting.two_side {
                if let Some(b) = scene.materials[m].back.filter(|&b| b < used.len()) {
                    used[b] = true;
                }
            }
        }
    }
    (0..used.len()).filter(|&i| used[i]).collect()
}

/// The largest supported MSAA count that divides the request, and as many jittered passes as make
/// up the rest.
fn sampling(requested: u32, supported: &[u32]) -> Sampling {
    let msaa = supported
        .iter()
        .copied()
        .filter(|&n| n <= requested && requested % n == 0)
        .max()
        .unwrap_or(1);
    Sampling {
        requested,
        msaa,
        jitter_passes: requested / msaa,
    }
}

impl Plan {
    /// The bytes of device memory the plan needs.
    pub fn memory_bytes(&self) -> u64 {
        self.buffers.iter().map(|b| b.bytes).sum()
    }

    /// The plan as `render --explain` and `check` print it.
    pub fn describe(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "device: {}", self.device);
        let _ = writeln!(
            s,
            "mode: {}, shading: {}, {}x{}, {} sample(s) = {}x MSAA x {} pass(es)",
            self.mode,
            self.shading,
            self.width,
            self.height,
            self.sampling.requested,
            self.sampling.msaa,
            self.sampling.jitter_passes
        );
        let _ = writeln!(
            s,
            "geometry: {} triangles, {} vertices",
            self.triangles, self.vertices
        );
        let _ = writeln!(s, "passes:");
        for pass in &self.passes {
            let spec: Vec<String> = pass
                .specialisation
                .iter()
                .map(|c| format!("{}={}", c.name, c.value))
                .collect();
            let _ = writeln!(
                s,
                "  {}: {} [{}]",
                pass.name,
                pass.pipeline,
                spec.join(", ")
            );
        }
        let _ = writeln!(s, "lights kept: {:?}", self.lights);
        let _ = writeln!(s, "buffers:");
        for b in &self.buffers {
            let _ = writeln!(s, "  {}: {} bytes", b.name, b.bytes);
        }
        let _ = writeln!(s, "  total: {} bytes", self.memory_bytes());
        let _ = writeln!(s, "left out:");
        for l in &self.left_out {
            let _ = writeln!(s, "  {}: {}", l.what, l.reason);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(text: &str) -> Scene {
        crate::scene::parse_scene(
            text,
            "plan.toml".as_ref(),
            &crate::scene::obj::load_with_options,
        )
        .unwrap()
    }

    const SCENE: &str = r#"
        [camera]
        eye = [0, 0, 5]
        target = [0, 0, 0]
        [[light]]
        type = "point"
        position = [1, 1, 1]
        [[light]]
        type = "spot"
        position = [1, 1, 1]
        direction = [0, -1, 0]
        ambient = [0, 0, 0]
        diffuse = [0, 0, 0]
        specular = [0, 0, 0]
        [[material]]
        name = "used"
        back = "inside"
        [[material]]
        name = "inside"
        [[material]]
        name = "unused"
        [[object]]
        sphere = { radius = 1 }
        material = "used"
    "#;

    #[test]
    fn a_raster_scene_leaves_out_the_tracer_dark_lights_and_unused_materials() {
        let s = scene(SCENE);
        let world = crate::scene::tessellate::build_world(&s);
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        assert_eq!(p.passes.len(), 1);
        assert_eq!(p.passes[0].name, "raster");
        assert_eq!(p.lights, vec![0], "the all-black spot is dropped");
        let spec: std::collections::HashMap<_, _> = p.passes[0]
            .specialisation
            .iter()
            .map(|c| (c.name.as_str(), c.value))
            .collect();
        assert_eq!(spec["LIGHT_COUNT"], 1);
        assert_eq!(
            spec["HAS_SPOT"], 0,
            "no spot left: its code is specialised away"
        );
        assert_eq!(spec["HAS_POINT"], 1);
        // One-sided: the back material is not needed either.
        assert_eq!(p.materials, vec![0]);
        let left: Vec<&str> = p.left_out.iter().map(|l| l.what.as_str()).collect();
        assert!(left.iter().any(|w| w.contains("trace pass")));
        assert!(left.contains(&"light[1]"));
        assert!(left.contains(&"material `unused`"));
    }

    #[test]
    fn two_sided_lighting_uploads_the_back_material() {
        let mut s = scene(SCENE);
        s.lighting.two_side = true;
        let world = crate::scene::tessellate::build_world(&s);
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        assert_eq!(p.materials, vec![0, 1]);
    }

    #[test]
    fn memory_is_checked_against_the_device() {
        let mut s = scene(SCENE);
        s.output.width = 4096;
        s.output.height = 4096;
        let world = crate::scene::tessellate::build_world(&s);
        let mut caps = DeviceCaps::unlimited();
        caps.max_allocation_bytes = 1 << 27;
        let err = plan(&s, &caps, &world).unwrap_err();
        assert!(matches!(err, PlanError::OutOfMemory { .. }), "{err}");
        assert_eq!(err.exit_code(), 1);
        caps.max_image_dimension = 2048;
        let err = plan(&s, &caps, &world).unwrap_err();
        assert_eq!(err.exit_code(), 2, "{err}");
    }

    #[test]
    fn sampling_uses_hardware_msaa_where_it_can() {
        let lavapipe = [1, 4];
        assert_eq!(
            sampling(1, &lavapipe),
            Sampling {
                requested: 1,
                msaa: 1,
                jitter_passes: 1
            }
        );
        assert_eq!(
            sampling(2, &lavapipe),
            Sampling {
                requested: 2,
                msaa: 1,
                jitter_passes: 2
            }
        );
        assert_eq!(
            sampling(4, &lavapipe),
            Sampling {
                requested: 4,
                msaa: 4,
                jitter_passes: 1
            }
        );
        assert_eq!(
            sampling(8, &lavapipe),
            Sampling {
                requested: 8,
                msaa: 4,
                jitter_passes: 2
            }
        );
        assert_eq!(sampling(8, &[1, 2, 4, 8]).jitter_passes, 1);
    }
}
