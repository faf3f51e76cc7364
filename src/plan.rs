//! Scene -> Plan: which passes run, which pipelines with which specialisation constants, which
//! buffers of what size, and what was left out and why. Knows nothing of Vulkan: the device's
//! capabilities come in as plain numbers, so plans are tested without a device.

use crate::gpu::types::{GpuLight, GpuMaterial, GpuVertex};
use crate::scene::tessellate::WorldMesh;
use crate::scene::{Geometry, LightKind, Mode, Scene, Shading};
use serde::Serialize;

/// What the planner needs to know of the device.
#[derive(Clone, Debug)]
pub struct DeviceCaps {
    /// The device's name, for the plan's report and error messages.
    pub name: String,
    /// The widest or tallest image the device renders, in pixels.
    pub max_image_dimension: u32,
    /// Sample counts usable for both colour and depth attachments.
    pub sample_counts: Vec<u32>,
    /// The largest storage buffer one binding may see, in bytes: caps the vertex and BVH buffers.
    pub max_storage_buffer_range: u64,
    /// The largest uniform buffer a shader sees whole (maxUniformBufferRange): the lights'.
    pub max_uniform_buffer_range: u64,
    /// Device-local memory, all heaps together.
    pub device_memory_bytes: u64,
    /// The largest single allocation (maxMemoryAllocationSize).
    pub max_allocation_bytes: u64,
    /// Whether the trace kernels take their work from a counter (trace.glsl's
    /// `TRACE_SHARED_WORK`): where the driver shares a dispatch's workgroups out among its CPU
    /// threads before any of them runs and counts no loop turns (lavapipe on Mesa 25, not 22.3:
    /// `gpu::DeviceInfo::loop_limiter`), and its subgroups fit a workgroup whole
    /// (`renderer::device_caps`).
    pub trace_shared_work: bool,
    /// Whether the trace kernels keep their pixels' colours until their loop is done and store
    /// them after it, rather than each as its items are done (trace.glsl's
    /// `TRACE_STORE_PER_ITEM`): where an image store inside the Trace loop costs every turn
    /// (lavapipe on Mesa 22.3, and an llvmpipe lampa has not measured:
    /// `gpu::DeviceInfo::loop_limiter`).
    pub trace_stores_after_loop: bool,
}

impl DeviceCaps {
    /// A device that can do everything the scene format allows, for planning without a device.
    pub fn unlimited() -> Self {
        DeviceCaps {
            name: "(any device)".into(),
            max_image_dimension: 65536,
            sample_counts: vec![1, 2, 4, 8],
            max_storage_buffer_range: u64::from(u32::MAX),
            max_uniform_buffer_range: u64::from(u32::MAX),
            device_memory_bytes: u64::MAX,
            max_allocation_bytes: u64::MAX,
            trace_shared_work: false,
            trace_stores_after_loop: false,
        }
    }
}

/// One specialisation constant: the shader's `constant_id`, its name there, and its value.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SpecConstant {
    /// The constant's name in the shader, as reports print it.
    pub name: String,
    /// The shader's `constant_id`.
    pub id: u32,
    /// The value the pipeline is specialised with (booleans as 0 or 1).
    pub value: u32,
}

/// Every resource a plan can allocate. Passes name what they use by these ids, never by display
/// names; a new buffer is a new variant here and one entry in [`plan`]'s list.
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum ResourceId {
    /// The raster pass's vertex buffer ([`GpuVertex`]).
    Vertices,
    /// The raster pass's index buffer (`u32`).
    Indices,
    /// The uploaded materials ([`GpuMaterial`]).
    Materials,
    /// Per frame slot, the lights ([`GpuLight`]): the one buffer written every frame.
    Lights,
    /// Per frame slot, the host-visible buffer the final image is copied into.
    Readback,
    /// Per frame slot, the timestamps of each timed pass.
    Timestamps,
    /// The colour target the passes render into (multisampled with MSAA).
    Colour,
    /// With MSAA only: the single-sample colour image the colour target resolves into, and the one
    /// read back.
    Resolve,
    /// The raster pass's depth attachment (reversed Z: 1 is near, so the clear value is 0).
    Depth,
    /// The traced world's BVH (src/bvh): CWBVH8 nodes, primitives in leaf order, their normals.
    BvhNodes,
    /// The BVH's primitives ([`crate::bvh::GpuPrimitive`]), in leaf order.
    BvhPrimitives,
    /// The BVH's triangle normals ([`crate::bvh::GpuNormals`]), one entry per primitive.
    BvhNormals,
    /// The BVH root's box ([`crate::bvh::GpuRootBox`]), a uniform block every walk tests first.
    BvhRoot,
    /// The trace kernel's camera: basis, image size and sub-pixel sample offsets.
    TraceCamera,
    /// Per frame slot, the rays the trace pass cast, by kind.
    RayCounts,
    /// Per frame slot, the units of work each of the trace pass's dispatches has handed out
    /// (trace.glsl's `TRACE_SHARED_WORK`; bound, and zeroed, whether or not the kernel takes
    /// its work so, as the kernel's code names it either way).
    TraceWork,
    /// Hybrid mode's G-buffer: the primary hit's camera-relative position and material, and its
    /// shading and geometric normals (see shaders/include/gbuffer.glsl).
    GBufferHit,
    /// The G-buffer's shading and geometric normals of the primary hit.
    GBufferNormals,
}

/// How a pass, the upload or the host touches a resource. `passes::access` maps each one to its
/// Vulkan pipeline stage, access mask, image layout and the usage flag it needs, in one table; the
/// renderer derives every barrier and every usage from these.
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq, Hash)]
#[serde(rename_all = "snake_case")]
pub enum Access {
    /// Read by the vertex input stage as vertices.
    VertexInput,
    /// Read by the vertex input stage as indices.
    IndexInput,
    /// Read as a storage buffer by the vertex and fragment shaders.
    GraphicsStorageRead,
    /// Read as a uniform buffer by the vertex and fragment shaders.
    GraphicsUniformRead,
    /// Read by the vertex and fragment shaders as a storage texel buffer (`imageLoad` on a
    /// `readonly uimageBuffer`).
    GraphicsTexelRead,
    /// Written as a colour attachment (cleared, rendered, resolved).
    ColourAttachmentWrite,
    /// Written as the depth attachment (and tested against).
    DepthAttachmentWrite,
    /// Read as a storage buffer or image by a compute shader.
    ComputeStorageRead,
    /// Written as a storage buffer or image by a compute shader.
    ComputeStorageWrite,
    /// Read and written as a storage buffer or image by a compute shader.
    ComputeStorageReadWrite,
    /// Sampled by a compute shader (`texelFetch` through a sampler).
    ComputeSampledRead,
    /// Read by a compute shader as a storage texel buffer (`imageLoad` on a `readonly
    /// uimageBuffer`).
    ComputeTexelRead,
    /// Read as a uniform buffer by a compute shader.
    ComputeUniformRead,
    /// The source of a copy.
    TransferRead,
    /// The destination of a copy (an upload from a staging buffer).
    TransferWrite,
    /// Read by the host once the frame slot's fence has signalled.
    HostRead,
    /// Written by the host through a mapping (uploads, the per-frame lights).
    HostWrite,
}

/// One resource a pass uses, and how.
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq)]
pub struct Use {
    /// The resource used.
    pub resource: ResourceId,
    /// How the pass uses it.
    pub access: Access,
}

/// Which implementation under `src/passes` records a pass.
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PassKind {
    /// Rasterises and shades the scene (raster mode).
    Raster,
    /// The raster pass writing hybrid mode's G-buffer (and the Gouraud colour with vertex shading).
    GBuffer,
    /// Ray-traces every pixel from the camera (trace mode).
    Trace,
    /// Hybrid mode's compute pass: from the G-buffer's primary hits.
    HybridTrace,
    /// Copies the final image to the host-visible readback buffer.
    Readback,
}

/// One pass the renderer records every frame, in order.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PassPlan {
    /// The pass's name in reports and timings.
    pub name: String,
    /// Which implementation records it.
    pub kind: PassKind,
    /// Its shaders, as paths under `shaders/` (a description of the copy for a readback pass).
    pub pipeline: String,
    /// The macros its shader is compiled with (a variant build.rs made: `// lampa-variants:`),
    /// in the order the shader lists them: code the scene cannot reach, left out of the SPIR-V.
    pub defines: Vec<String>,
    /// The specialisation constants its pipeline is built with.
    pub specialisation: Vec<SpecConstant>,
    /// What the pass reads and writes, in the order it does: the barriers before it follow.
    pub uses: Vec<Use>,
}

impl PassPlan {
    /// The value of the specialisation constant `id` (`crate::shaders::spec_id`), if the pass
    /// sets it.
    pub fn constant(&self, id: u32) -> Option<u32> {
        self.specialisation
            .iter()
            .find(|c| c.id == id)
            .map(|c| c.value)
    }
}

/// Where a buffer lives.
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Memory {
    /// Filled once by the batched upload, read by the GPU only.
    DeviceLocal,
    /// Written by the host every frame.
    HostToDevice,
    /// Written by the GPU, read by the host after the frame's fence.
    DeviceToHost,
}

/// One buffer (or one per frame slot), as the renderer allocates it.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct BufferPlan {
    /// Which resource this is.
    pub id: ResourceId,
    /// Its name in reports and validation messages.
    pub name: String,
    /// All copies together.
    pub bytes: u64,
    /// Bytes of one copy.
    pub bytes_each: u64,
    /// 1, or [`FRAME_SLOTS`] for a buffer each frame in flight has its own of.
    pub copies: u32,
    /// Which memory it lives in.
    pub memory: Memory,
    /// Every access any pass, the upload or the host makes; the usage flags follow from these.
    pub accesses: Vec<Access>,
}

/// The texel format of a planned image, without Vulkan's names (see `passes::access::vk_format`).
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// Four 32-bit floats: colour targets in linear radiance.
    Rgba32Float,
    /// Four 8-bit unsigned normalised channels: a colour target that holds what an 8-bit linear
    /// PNG or GIF stores (the store clamps to [0, 1] and rounds, as the f64 rule does).
    Rgba8Unorm,
    /// Four 8-bit channels sRGB-encoded by the store: what an 8-bit sRGB PNG or GIF stores.
    Rgba8Srgb,
    /// One 32-bit float depth.
    D32Float,
    /// Four 32-bit unsigned integers: G-buffer hit data.
    Rgba32Uint,
    /// Two 32-bit unsigned integers: packed G-buffer normals.
    Rg32Uint,
}

impl Format {
    /// Bytes per texel (per sample, for multisampled images).
    pub fn texel_bytes(self) -> u64 {
        match self {
            Format::Rgba32Float | Format::Rgba32Uint => 16,
            Format::D32Float | Format::Rgba8Unorm | Format::Rgba8Srgb => 4,
            Format::Rg32Uint => 8,
        }
    }

    /// Whether this is a depth format (aspect DEPTH rather than COLOR).
    pub fn is_depth(self) -> bool {
        matches!(self, Format::D32Float)
    }

    /// Whether texels hold 8-bit encoded colour rather than linear floats.
    pub fn is_8bit(self) -> bool {
        matches!(self, Format::Rgba8Unorm | Format::Rgba8Srgb)
    }
}

/// What consumes the renderer's frames: it decides the colour target's format ([`TargetPlan`]).
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum FrameOutput {
    /// Frames in full float precision: the library's default, and what EXR files, `report`,
    /// `compare` and golden tests read.
    #[default]
    Float,
    /// An 8-bit PNG, encoded per `output.encoding`.
    Png,
    /// An 8-bit GIF animation, encoded per `output.encoding`.
    Gif,
    /// A linear 32-bit float EXR.
    Exr,
}

impl FrameOutput {
    /// Whether the consumer stores 8 bits per channel.
    pub fn is_8bit(self) -> bool {
        matches!(self, FrameOutput::Png | FrameOutput::Gif)
    }
}

impl From<crate::capture::OutputKind> for FrameOutput {
    fn from(kind: crate::capture::OutputKind) -> Self {
        match kind {
            crate::capture::OutputKind::Png => FrameOutput::Png,
            crate::capture::OutputKind::Gif => FrameOutput::Gif,
            crate::capture::OutputKind::Exr => FrameOutput::Exr,
        }
    }
}

/// The colour target's format, what the host reads back, and why: `check` and `--explain` print
/// it.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TargetPlan {
    /// The colour target's (and the MSAA resolve's) format.
    pub format: Format,
    /// What the frame loop hands on: `"rgb8"` (8-bit RGB packed straight from the readback, no
    /// float round trip) or `"float"` (linear f32 radiance).
    pub readback: String,
    /// The output the plan was made for.
    pub output: FrameOutput,
    /// Why this format.
    pub reason: String,
}

/// One render target, as the renderer allocates it.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ImagePlan {
    /// Which resource this is.
    pub id: ResourceId,
    /// Its name in reports and validation messages.
    pub name: String,
    /// Its texel format.
    pub format: Format,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Samples per pixel (1 unless MSAA).
    pub samples: u32,
    /// Bytes of texel data, all samples together.
    pub bytes: u64,
    /// Every access any pass makes; the usage flags follow from these.
    pub accesses: Vec<Access>,
}

/// Something the scene has that the plan does not render or upload, and why: `lampa check` prints
/// these.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct LeftOut {
    /// What was left out (a light, a material, a pass).
    pub what: String,
    /// Why it changes nothing in the image (or why the device cannot do it).
    pub reason: String,
}

/// How the requested anti-aliasing is reached: hardware MSAA with `msaa` samples, repeated over
/// `jitter_passes` sub-pixel-shifted renders that are averaged (for counts the device lacks).
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq)]
pub struct Sampling {
    /// Samples per pixel the scene asks for (`output.samples`).
    pub requested: u32,
    /// Hardware MSAA samples per render (1 for none).
    pub msaa: u32,
    /// Renders averaged per frame, each shifted by a sub-pixel offset (1 for no jitter).
    pub jitter_passes: u32,
}

/// Everything the renderer builds for a scene on a device, decided before any Vulkan object exists:
/// what `lampa check` prints and what plan tests hold.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Plan {
    /// The device planned for.
    pub device: String,
    /// The render mode (`raster`, `trace` or `hybrid`).
    pub mode: String,
    /// The shading (`vertex` or `pixel`).
    pub shading: String,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// How the requested samples are reached.
    pub sampling: Sampling,
    /// The colour target's format and why.
    pub target: TargetPlan,
    /// The passes recorded each frame, in order.
    pub passes: Vec<PassPlan>,
    /// Indices into `Scene::lights` of the lights kept, in the order of the GPU's light buffer:
    /// grouped by kind (directional, point, spot; each in scene order), so that the shaders know
    /// every light's kind from the specialisation constants `*_COUNT`.
    pub lights: Vec<usize>,
    /// Indices into `Scene::materials` of the materials uploaded: those some triangle uses, and
    /// their back materials with two-sided lighting. The GPU's material `i` is `materials[i]`.
    pub materials: Vec<usize>,
    /// Indices into `Scene::objects` of the objects whose back faces the raster pass culls:
    /// closed surfaces wholly beyond the near plane, whose back faces their front faces always
    /// hide ([`hidden_back_faces`]). Empty without a raster pass and with `--no-plan`.
    pub culled_objects: Vec<usize>,
    /// What the scene has that is not rendered, and why.
    pub left_out: Vec<LeftOut>,
    /// The buffers to allocate.
    pub buffers: Vec<BufferPlan>,
    /// The images to allocate.
    pub images: Vec<ImagePlan>,
    /// Triangles of the scene's world mesh.
    pub triangles: u64,
    /// Triangles in the raster pass's index buffer: all but the back faces of
    /// [`Plan::culled_objects`] that face away from the eye beyond doubt ([`drawn_triangles`]);
    /// 0 without a raster pass.
    pub raster_triangles: u64,
    /// Vertices uploaded to the raster pass.
    pub vertices: u64,
    /// The BVH the trace pass uploads, built while planning (its sizes are the plan's); `None`
    /// when nothing is traced.
    #[serde(skip)]
    pub bvh: Option<std::sync::Arc<crate::bvh::Bvh>>,
    /// Wall time of that build, from primitives to GPU layout.
    pub bvh_build_ms: Option<f64>,
    /// Whether the trace pass counts its rays ([`PlanOptions::count_rays`], where there is one).
    pub count_rays: bool,
}

/// Why a scene cannot be planned for a device.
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
        /// What did not fit.
        what: String,
        /// Device memory the plan needs, in MiB.
        needed_mib: f64,
        /// Device memory there is, in MiB.
        available_mib: f64,
        /// The device's name.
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

/// Specialisation constant ids, generated by build.rs from the shaders' `constant_id` declarations.
pub use crate::shaders::spec_id;

/// A light whose ambient, diffuse and specular colours are all zero adds nothing anywhere.
fn contributes(light: &crate::scene::Light) -> bool {
    light.ambient.max_element() > 0.0
        || light.diffuse.max_element() > 0.0
        || light.specular.max_element() > 0.0
}

/// The objects whose back faces can never show, so the raster pass may cull them: spheres (lampa
/// tessellates a sphere as a closed surface, and a transform, whose scale is non-zero, keeps it
/// closed with its fronts outward: `build_world` keeps fronts counter-clockwise under mirroring)
/// whose every vertex lies beyond the near plane. The eye is then outside the sphere and the near
/// plane cuts no hole in it, so a ray from the eye leaves the closed surface through a back face
/// only after entering it through a front face, nearer: the depth test would reject every back
/// face's fragment anyway. (The far plane cannot uncover one either: it clips the farther of
/// the two first.) Culling them spares the rasteriser their setup, about half a sphere's
/// triangles. Open meshes and planes are never culled: their back faces may be what the eye
/// sees; a closed OBJ mesh is not detected, as a mesh's winding alone does not prove that.
///
/// The margin covers the single-precision camera-relative positions the GPU clips: a thousandth
/// of the near distance, plus 1e-5 of the farthest vertex's distance (f32 keeps 6e-8 of it).
pub fn hidden_back_faces(scene: &Scene, world: &WorldMesh) -> Vec<usize> {
    let camera = &scene.camera;
    let forward = (camera.target - camera.eye).normalize_or_zero();
    if forward == glam::DVec3::ZERO {
        return Vec::new();
    }
    let spheres: Vec<bool> = scene
        .objects
        .iter()
        .map(|o| matches!(o.geometry, Geometry::Sphere { .. }))
        .collect();
    // Per object: the nearest vertex depth along the view and the farthest vertex distance.
    let mut nearest = vec![f64::INFINITY; scene.objects.len()];
    let mut farthest = vec![0.0f64; scene.objects.len()];
    for (triangle, &object) in world.triangles.iter().zip(&world.object) {
        let o = object as usize;
        if !spheres.get(o).copied().unwrap_or(false) {
            continue;
        }
        for &v in triangle {
            let Some(&p) = world.positions.get(v as usize) else {
                continue;
            };
            let offset = p - camera.eye;
            nearest[o] = nearest[o].min(offset.dot(forward));
            farthest[o] = farthest[o].max(offset.length());
        }
    }
    (0..scene.objects.len())
        .filter(|&o| {
            let margin = 1e-3 * camera.near + 1e-5 * farthest[o];
            spheres[o] && nearest[o].is_finite() && nearest[o] > camera.near + margin
        })
        .collect()
}

/// Whether the raster pass draws each triangle of `world`: all but the triangles of
/// `culled_objects` (whose back faces never show, [`hidden_back_faces`]) that face away from
/// `eye`. Those are left out of the index buffer, not only culled on the GPU, so a vertex that
/// only back faces use is not lit either: about half a sphere's vertices. The test is the f64
/// sign of the face normal against the eye; a triangle within a margin of edge-on (its plane
/// within about 0.06 degrees of the eye) is kept for the GPU's own culling to decide in its
/// precision, so no front face is ever left out. A triangle whose vertices are not in `world`
/// is kept.
pub fn drawn_triangles(world: &WorldMesh, culled_objects: &[usize], eye: glam::DVec3) -> Vec<bool> {
    let culled = triangle_of(world, culled_objects);
    world
        .triangles
        .iter()
        .enumerate()
        .map(|(t, triangle)| {
            if !culled(t) {
                return true;
            }
            let corner = |i: usize| world.positions.get(triangle[i] as usize).copied();
            let (Some(a), Some(b), Some(c)) = (corner(0), corner(1), corner(2)) else {
                return true;
            };
            // Counter-clockwise fronts: the normal (b - a) x (c - a) points out of the front.
            let normal = (b - a).cross(c - a);
            let to_eye = eye - a;
            normal.dot(to_eye) >= -1e-3 * normal.length() * to_eye.length()
        })
        .collect()
}

/// Whether triangle `t` of `world` belongs to one of `objects`.
fn triangle_of<'a>(world: &'a WorldMesh, objects: &[usize]) -> impl Fn(usize) -> bool + 'a {
    let mut member = Vec::new();
    for &o in objects {
        if member.len() <= o {
            member.resize(o + 1, false);
        }
        member[o] = true;
    }
    move |t| {
        let object = world.object.get(t).map_or(usize::MAX, |&o| o as usize);
        member.get(object).copied().unwrap_or(false)
    }
}

/// Why a static point or spot light lights nothing, if it does not: its attenuation at the nearest
/// point of the scene's bounding box, times its brightest colour and the brightest material
/// colour, is below single precision's smallest normal number, so every term it adds is flushed
/// to zero (issue 15: `check` listed such a light as kept). Moving lights are kept.
fn too_far_to_light(
    scene: &Scene,
    materials: &[usize],
    world: &WorldMesh,
    light: &crate::scene::Light,
) -> Option<String> {
    if light.kind == LightKind::Directional || light.motion.is_some() {
        return None;
    }
    let lo = world.positions.iter().copied().reduce(glam::DVec3::min)?;
    let hi = world.positions.iter().copied().reduce(glam::DVec3::max)?;
    let nearest = light.position.clamp(lo, hi);
    let d = (light.position - nearest).length();
    let att = crate::reference::attenuation(light.attenuation, d);
    let light_max = light
        .ambient
        .max(light.diffuse)
        .max(light.specular)
        .max_element();
    let material_max = materials
        .iter()
        .filter_map(|&m| scene.materials.get(m))
        .map(|m| m.ambient.max(m.diffuse).max(m.specular).max_element())
        .fold(0.0, f64::max);
    let most = att * light_max * material_max;
    (most < f64::from(f32::MIN_POSITIVE)).then(|| {
        format!(
            "it is {d:.3e} from the nearest geometry, where its attenuation ({att:.3e}) times its \
             colours leaves at most {most:.3e}, below single precision's smallest normal number"
        )
    })
}

/// The raster pass's shaders for each shading, as the plan names them.
pub const RASTER_VERTEX_SHADING: &str = "raster/gouraud.vert + raster/gouraud.frag";
/// The raster pass's shaders with per-pixel (Phong) shading.
pub const RASTER_PIXEL_SHADING: &str = "raster/mesh.vert + raster/mesh.frag";
/// Hybrid's G-buffer pass: the primary hit, and with vertex shading the Gouraud colour too.
pub const RASTER_GBUFFER_VERTEX_SHADING: &str =
    "raster/gbuffer_gouraud.vert + raster/gbuffer_gouraud.frag";
/// Hybrid's G-buffer pass with per-pixel shading.
pub const RASTER_GBUFFER_PIXEL_SHADING: &str = "raster/mesh.vert + raster/gbuffer.frag";

/// Frames in flight: the light, readback and timestamp buffers exist once per slot.
pub const FRAME_SLOTS: u64 = 2;

fn bytes_of<T>(count: u64) -> u64 {
    count * std::mem::size_of::<T>() as u64
}

/// The specialisation constant `NAME` with `value` as its word. Each constant is named once: the
/// GLSL declaration gives build.rs its id (`spec_id`), this its value.
macro_rules! spec {
    ($name:ident = $value:expr) => {
        SpecConstant {
            name: stringify!($name).to_string(),
            id: spec_id::$name,
            value: $value as u32,
        }
    };
}

/// How much the planner may leave out.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlanOptions {
    /// `--no-plan`, for debugging and for measuring what the leave-outs save: `auto` builds
    /// hybrid's trace pass, BVH and G-buffer whatever the scene traces, every light and material
    /// is uploaded, and every light type and the refraction and exact-Fresnel code stay compiled
    /// in. The image is the same; only the cost differs.
    pub keep_everything: bool,
    /// What consumes the frames, which decides the colour target's format: the default,
    /// [`FrameOutput::Float`], keeps frames in full precision; an 8-bit output lets the plan
    /// choose an 8-bit target where nothing averages (see [`colour_target`]).
    pub output: FrameOutput,
    /// Count the rays the trace pass casts, per kind and level of the ray tree
    /// ([`crate::FrameTiming::rays`]; `bench` counts them in a run of its own, `lampa view` for
    /// its title). Off by default: counting cost 8% of a Whitted frame on lavapipe (trace.glsl's
    /// `COUNT_RAYS`), and nothing is traced differently either way.
    pub count_rays: bool,
    /// The pixels each invocation of a trace kernel takes, 1 to [`MAX_TRACE_ITEMS_PER_LANE`],
    /// instead of the plan's choice ([`trace_items_per_lane`]): for measuring that choice, and
    /// for testing the loop limiter's check. The image is the same; only the cost differs, and
    /// on lavapipe whether a batch's ray trees fit its loop limit (the README's Limits).
    pub trace_items_per_lane: Option<u32>,
    /// The dispatches the trace pass shares a frame's lights out among, 1 (the default) to the
    /// plan's light count (more are taken as one light a dispatch; 0 is a plan error): each
    /// traces every pixel's whole ray tree, shaded with its share of the lights, and adds its
    /// colour to a float target (trace.glsl's `LIGHT_GROUPS`). For lavapipe's loop limit, which
    /// a batch's shadow walks reach first (the README's Limits): the renderer falls back on it
    /// past one pixel per invocation. The image is the same to rounding (the sum's order); the
    /// closest-hit rays are walked once per group. No effect on a plan without a trace pass.
    pub light_groups: Option<u32>,
    /// Each trace workgroup takes its own pixels even where the device would have the kernels
    /// take their work from a counter ([`DeviceCaps::trace_shared_work`]): for measuring that
    /// choice and for testing it. The image and the rays are the same; only the cost differs.
    pub trace_work_per_group: bool,
    /// The trace kernels keep their pixels' colours and store them after their loop even where
    /// the device would have each stored as its items are done
    /// ([`DeviceCaps::trace_stores_after_loop`]): for measuring that choice and for testing it.
    /// The image and the rays are the same; only the cost differs.
    pub trace_store_after_loop: bool,
}

/// Plans `scene` for a device with `caps`, over the scene's world mesh, leaving out what changes
/// nothing in the image (see [`PlanOptions`]).
pub fn plan(scene: &Scene, caps: &DeviceCaps, world: &WorldMesh) -> Result<Plan, PlanError> {
    plan_with(scene, caps, world, PlanOptions::default())
}

/// As [`plan`], with the planner's options (`--no-plan`'s `keep_everything`).
pub fn plan_with(
    scene: &Scene,
    caps: &DeviceCaps,
    world: &WorldMesh,
    options: PlanOptions,
) -> Result<Plan, PlanError> {
    plan_over(scene, caps, world, None, options)
}

/// The mode a plan renders `scene` in: SPEC 4's `auto` is raster when nothing is traced, else
/// hybrid (and always hybrid with `--no-plan`, `keep`).
fn planned_mode(scene: &Scene, keep: bool) -> Mode {
    match scene.render.mode {
        Mode::Auto if traces(scene, keep) => Mode::Hybrid,
        Mode::Auto => Mode::Raster,
        other => other,
    }
}

/// Whether `scene` has anything to trace (a traced material, or shadows), or `--no-plan`
/// (`keep`) builds the traced machinery anyway.
fn traces(scene: &Scene, keep: bool) -> bool {
    keep || scene.materials.iter().any(|m| m.is_traced()) || scene.render.shadows
}

/// The BVH a plan of `scene` traces over `world`, `None` where nothing is traced: the part of
/// planning that no device limit decides (and the longest for a large mesh), so that
/// [`Prepared`] can build it before a device is open.
fn traced_bvh(
    scene: &Scene,
    world: &WorldMesh,
    options: PlanOptions,
) -> Result<Option<std::sync::Arc<crate::bvh::Bvh>>, PlanError> {
    let keep = options.keep_everything;
    let mode = planned_mode(scene, keep);
    if !matches!(mode, Mode::Raytrace | Mode::Hybrid) {
        return Ok(None);
    }
    let materials = if keep {
        (0..scene.materials.len()).collect()
    } else {
        used_materials(scene, world)
    };
    let gpu_index = gpu_material_index(scene.materials.len(), &materials);
    let hybrid = mode == Mode::Hybrid;
    let prims = crate::bvh::primitives_with(scene, world, !hybrid);
    let bvh = if (1..=crate::bvh::LIST_LIMIT).contains(&prims.len()) && !keep {
        crate::bvh::build_list(&prims, scene.camera.eye, &gpu_index)
    } else if keep {
        crate::bvh::build(
            &prims,
            scene.camera.eye,
            &gpu_index,
            crate::bvh::preset_for(prims.len()),
        )
    } else {
        // Most rays meet a floor or a wall: tested first, from registers, they spare those rays
        // a leaf's fetches (the README's tracer notes).
        crate::bvh::build_with_list_beside(
            &prims,
            scene.camera.eye,
            &gpu_index,
            crate::bvh::preset_for(prims.len()),
            if hybrid {
                HYBRID_BESIDE_LIMIT
            } else {
                crate::bvh::BESIDE_LIMIT
            },
        )
    }
    .map_err(|e| PlanError::Unsupported(e.to_string()))?;
    Ok(Some(std::sync::Arc::new(bvh)))
}

/// The most rectangles hybrid mode tests in a list beside a tree of triangles
/// ([`crate::bvh::build_with_list_beside`]; raytrace mode takes up to
/// [`crate::bvh::BESIDE_LIMIT`]). Hybrid mode's traced rays are mostly shadow rays leaving a
/// surface, and every listed rectangle costs each of them a test, where in the tree a rectangle's
/// pair costs only the rays that pass by it. Measured, not derived: the kernel's instructions for
/// a three-frame bench (`jit-instructions.sh SCENE --mode hybrid`, M), triangle pairs against the
/// list, on the bunny over its floor (`bunny.toml`) with planes added around it, and on the room:
///
/// | scene | rectangles | pairs | list |
/// |---|---:|---:|---:|
/// | the bunny over its floor | 1 | 2,519.3 | 2,412.2 (-4.3%) |
/// | the same, a second light | 1 | 3,634.8 | 3,460.8 (-4.8%) |
/// | and a back wall | 2 | 2,890.5 | 2,608.4 (-9.8%) |
/// | and a side wall | 3 | 2,935.6 | 2,686.5 (-8.5%) |
/// | and the other side wall | 4 | 2,891.3 | 2,720.7 (-5.9%) |
/// | and a ceiling | 5 | 2,926.1 | 2,731.0 (-6.7%) |
/// | the same, a second light | 5 | 4,645.2 | 4,236.0 (-8.8%) |
/// | `room.toml` without its mirror | 5 | 13,138.7 | 13,489.8 (+2.7%) |
/// | `room.toml` | 6 | 13,769.7 | 13,984.3 (+1.6%) |
/// | `whitted.toml` (spheres as triangles) | 1 | 5,148.9 | 4,982.0 (-3.2%) |
/// | `glass.toml` | 2 | 26,670.6 | 24,115.0 (-9.6%) |
/// | `mirrors.toml` | 3 | 8,589.3 | 7,362.6 (-14.3%) |
///
/// Every scene of up to four gained; at five the open scene gained and the room lost, so the
/// limit is four, where nothing measured got slower. (A profile of the room without its mirror
/// in both builds: with the list, the walk's start, where the list is tested, grew from 2.0% to
/// 4.9% of the samples, and the two walks' node loops shrank only from 37.8% to 36.4%: its walls
/// cost its tree little. A rule from the SAH costs of the two trees might tell such scenes
/// apart; it is not built.) The PNGs of the bunny's scenes of one, two and four rectangles, and
/// of the three shipped ones, are byte-identical either way.
const HYBRID_BESIDE_LIMIT: usize = 4;

/// A scene made ready for planning without a device: validated, flattened into its world mesh,
/// and its BVH built where it traces rays. The command line prepares the scene while the device
/// opens on another thread (the Vulkan loader and drivers take 35-55 ms to start on lavapipe, a
/// 59k-triangle OBJ about as long to parse and its BVH longer to build);
/// [`crate::Renderer::from_prepared`] plans and builds from it.
#[derive(Debug)]
pub struct Prepared {
    pub(crate) scene: Scene,
    pub(crate) world: WorldMesh,
    pub(crate) bvh: Option<std::sync::Arc<crate::bvh::Bvh>>,
    pub(crate) options: PlanOptions,
    /// Wall time of the preparation, in milliseconds.
    pub(crate) ms: f64,
}

impl Prepared {
    /// Validates `scene` ([`Scene::validate`]), flattens it and builds its BVH for `options`.
    pub fn new(scene: Scene, options: PlanOptions) -> Result<Prepared, crate::Error> {
        scene.validate()?;
        let started = std::time::Instant::now();
        let world = crate::scene::tessellate::build_world(&scene);
        let bvh = traced_bvh(&scene, &world, options)?;
        Ok(Prepared {
            scene,
            world,
            bvh,
            options,
            ms: started.elapsed().as_secs_f64() * 1e3,
        })
    }

    /// The scene prepared.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Plans the prepared scene for a device with `caps`.
    pub fn plan(&self, caps: &DeviceCaps) -> Result<Plan, PlanError> {
        plan_over(
            &self.scene,
            caps,
            &self.world,
            Some(self.bvh.clone()),
            self.options,
        )
    }
}

/// [`plan_with`], over the result of [`traced_bvh`] for the same scene, world and options where
/// `bvh` is `Some` (its `None` inside: nothing traced); with `None` it calls it.
fn plan_over(
    scene: &Scene,
    caps: &DeviceCaps,
    world: &WorldMesh,
    bvh: Option<Option<std::sync::Arc<crate::bvh::Bvh>>>,
    options: PlanOptions,
) -> Result<Plan, PlanError> {
    let keep = options.keep_everything;
    let triangles = world.triangles.len() as u64;
    // Indices are 32-bit.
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
    let traced = traces(scene, keep);
    let mode = planned_mode(scene, keep);
    let raytrace = mode == Mode::Raytrace;
    let hybrid = mode == Mode::Hybrid;
    let vertex_shading = scene.render.shading == Shading::Vertex;
    let mut left_out = match mode {
        Mode::Raytrace => vec![LeftOut {
            what: "raster pass, depth target, G-buffer, vertex and index buffers".into(),
            reason: "mode is raytrace: the compute pass casts the primary rays".into(),
        }],
        Mode::Hybrid => vec![LeftOut {
            what: "primary rays, trace camera".into(),
            reason: "mode is hybrid: the G-buffer pass gives the primary hits".into(),
        }],
        _ => vec![LeftOut {
            what: "trace pass, BVH, G-buffer".into(),
            reason: if traced {
                "mode is raster: mirrors, refraction and shadows are not traced".into()
            } else {
                "nothing in the scene reflects, refracts or casts shadow rays".into()
            },
        }],
    };
    if hybrid && !vertex_shading {
        left_out.push(LeftOut {
            what: "the raster pass's colour output".into(),
            reason: "pixel shading: the compute pass lights each primary hit itself (with its \
                     shadow rays), so the G-buffer pass writes only what it reads"
                .into(),
        });
    }
    if hybrid && vertex_shading && scene.render.shadows {
        left_out.push(LeftOut {
            what: "shadow rays from the primary surface".into(),
            reason: "vertex shading: the primary surface keeps OpenGL's Gouraud colour, which \
                     has no per-light terms to shadow; secondary hits are shadowed"
                .into(),
        });
    }
    if (raytrace || hybrid) && !scene.render.shadows {
        left_out.push(LeftOut {
            what: "shadow rays".into(),
            reason: "render.shadows is off (SHADOWS = 0)".into(),
        });
    }

    let materials = if keep {
        (0..scene.materials.len()).collect()
    } else {
        used_materials(scene, world)
    };
    let mut lights = Vec::new();
    for (i, light) in scene.lights.iter().enumerate() {
        if keep {
            lights.push(i);
        } else if !contributes(light) {
            left_out.push(LeftOut {
                what: format!("light[{i}]"),
                reason: "its ambient, diffuse and specular colours are all zero".into(),
            });
        } else if let Some(reason) = too_far_to_light(scene, &materials, world, light) {
            left_out.push(LeftOut {
                what: format!("light[{i}]"),
                reason,
            });
        } else {
            lights.push(i);
        }
    }
    for (i, m) in scene.materials.iter().enumerate() {
        if !materials.contains(&i) {
            left_out.push(LeftOut {
                what: format!("material `{}`", m.name),
                reason: "no triangle uses it".into(),
            });
        }
    }
    let kind_order = |kind: LightKind| match kind {
        LightKind::Directional => 0,
        LightKind::Point => 1,
        LightKind::Spot => 2,
    };
    lights.sort_by_key(|&i| kind_order(scene.lights[i].kind));
    // With --no-plan (keep) the counts stay 0, so shade() is built with its general per-light
    // loop: every code path.
    let count = |kind: LightKind| {
        if keep {
            0
        } else {
            lights
                .iter()
                .filter(|&&i| scene.lights[i].kind == kind)
                .count()
        }
    };
    let has = |kind: LightKind| keep || lights.iter().any(|&i| scene.lights[i].kind == kind);
    let spec = vec![
        spec!(LIGHT_COUNT = lights.len()),
        spec!(HAS_DIRECTIONAL = has(LightKind::Directional)),
        spec!(HAS_POINT = has(LightKind::Point)),
        spec!(HAS_SPOT = has(LightKind::Spot)),
        spec!(DIRECTIONAL_COUNT = count(LightKind::Directional)),
        spec!(POINT_COUNT = count(LightKind::Point)),
        spec!(SPOT_COUNT = count(LightKind::Spot)),
        spec!(LIGHT_CAPACITY = lights.len().max(1)),
        spec!(LOCAL_VIEWER = scene.lighting.local_viewer),
        spec!(TWO_SIDE = scene.lighting.two_side),
    ];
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

    // The trace kernel averages all of a pixel's samples itself, at the same sub-pixel positions.
    // Hybrid's G-buffer is single-sampled (a resolve would average hits): its samples are
    // jittered passes, each traced and averaged.
    let sampling = if raytrace {
        Sampling {
            requested: out.samples,
            msaa: 1,
            jitter_passes: 1,
        }
    } else if hybrid {
        sampling(out.samples, &[1])
    } else {
        sampling(out.samples, &caps.sample_counts)
    };
    if sampling.jitter_passes > 1 {
        left_out.push(LeftOut {
            what: format!("{}x hardware MSAA", out.samples),
            reason: format!(
                "the device offers {:?} samples; {} jittered renders of {}x MSAA are averaged",
                caps.sample_counts, sampling.jitter_passes, sampling.msaa
            ),
        });
    }

    let culled_objects = if raytrace || keep {
        Vec::new()
    } else {
        hidden_back_faces(scene, world)
    };
    let raster_triangles = if raytrace {
        0
    } else {
        drawn_triangles(world, &culled_objects, scene.camera.eye)
            .iter()
            .filter(|&&d| d)
            .count() as u64
    };
    if !culled_objects.is_empty() {
        left_out.push(LeftOut {
            what: format!("back faces of object(s) {culled_objects:?} (culled in the raster pass)"),
            reason: format!(
                "closed spheres wholly beyond the near plane: their front faces hide every back \
                 face ({} of the world's {triangles} triangles face away from the eye and are \
                 not drawn; the GPU culls those near edge-on)",
                triangles - raster_triangles
            ),
        });
    }

    // More groups than lights are one light a group: a renderer that fell back on groups keeps
    // them through a re-plan (a reloaded scene in `lampa view`) that may bring fewer lights.
    let light_groups = match options.light_groups {
        None => 1,
        Some(0) => {
            return Err(PlanError::Unsupported(
                "light_groups = 0: the trace pass shares the lights out among at least one \
                 dispatch"
                    .into(),
            ))
        }
        Some(n) => n.min(lights.len().max(1) as u32),
    };
    let target = colour_target(
        options.output,
        scene.output.encoding,
        mode,
        sampling,
        light_groups > 1,
    );
    let vertices = world.positions.len() as u64;
    let bvh = match bvh {
        Some(prepared) => prepared,
        None => traced_bvh(scene, world, options)?,
    };
    if bvh.is_some() && !keep {
        left_out.extend(traced_code_left_out(scene));
    }
    if let Some([triangles, spheres, rectangles]) = bvh.as_ref().and_then(|b| b.list) {
        left_out.push(LeftOut {
            what: "BVH tree".into(),
            reason: format!(
                "{} traced primitives (at most {}): each ray tests them all in turn, \
                 {triangles} triangle(s), {spheres} sphere(s), {rectangles} rectangle(s)",
                triangles + spheres + rectangles,
                crate::bvh::LIST_LIMIT
            ),
        });
    }
    // The traced kernels read the lights from a uniform buffer where they fit one.
    let lights_uniform =
        bytes_of::<GpuLight>(lights.len().max(1) as u64) <= caps.max_uniform_buffer_range;
    // The raster passes read the materials from one where they all fit (bindings.glsl's
    // MATERIALS_UNIFORM), else from the storage buffer.
    let materials_uniform =
        bytes_of::<GpuMaterial>(materials.len().max(1) as u64) <= caps.max_uniform_buffer_range;
    let raster_materials = vec![
        spec!(
            MATERIAL_CAPACITY = if materials_uniform {
                materials.len().max(1)
            } else {
                1
            }
        ),
        spec!(MATERIALS_UNIFORM = materials_uniform),
    ];
    let items_per_lane = match options.trace_items_per_lane {
        Some(n @ 1..=MAX_TRACE_ITEMS_PER_LANE) => n,
        Some(n) => {
            return Err(PlanError::Unsupported(format!(
                "trace_items_per_lane = {n}: a trace kernel takes 1 to \
                 {MAX_TRACE_ITEMS_PER_LANE} pixels per invocation"
            )))
        }
        None => trace_items_per_lane(scene),
    };
    let traced = bvh.as_deref().map(|bvh| Traced {
        bvh,
        lights_uniform,
        materials: material_specialisation(scene, &materials, keep),
        light: light_specialisation(scene, &lights, keep),
        count_rays: options.count_rays,
        items_per_lane,
        light_groups,
        shared_work: caps.trace_shared_work && !options.trace_work_per_group,
        stores_after_loop: caps.trace_stores_after_loop || options.trace_store_after_loop,
    });
    let passes = match &traced {
        Some(traced) if hybrid => {
            hybrid_passes(keep, scene, spec, raster_materials, traced, vertex_shading)
        }
        Some(traced) => trace_passes(keep, scene, spec, traced, &target),
        None if vertex_shading => raster_passes(
            spec.into_iter().chain(raster_materials).collect(),
            vertex_shading,
            sampling.msaa,
        ),
        // Pixel shading reads the lights and materials as texels: no uniform block to size.
        None => raster_passes(
            spec.into_iter()
                .filter(|c| c.id != spec_id::LIGHT_CAPACITY)
                .collect(),
            vertex_shading,
            sampling.msaa,
        ),
    };
    if keep {
        left_out = vec![LeftOut {
            what: "nothing".into(),
            reason: "--no-plan: every pass, light, material and code path is built".into(),
        }];
    }
    let slots = FRAME_SLOTS as u32;
    let per_slot =
        |id, name: &str, bytes_each: u64, memory| (id, name.to_string(), bytes_each, slots, memory);
    let once =
        |id, name: &str, bytes_each: u64, memory| (id, name.to_string(), bytes_each, 1, memory);
    // The one list of buffers: what the renderer allocates, `check` prints and the limits below
    // are checked against. Sizes come from the GPU types and the real readback row pitch.
    let mut list = Vec::new();
    if !raytrace {
        list.push(once(
            ResourceId::Vertices,
            "vertices",
            bytes_of::<GpuVertex>(vertices),
            Memory::DeviceLocal,
        ));
        list.push(once(
            ResourceId::Indices,
            "indices",
            bytes_of::<u32>(raster_triangles * 3),
            Memory::DeviceLocal,
        ));
    }
    if let Some(bvh) = &bvh {
        let bytes = |b: usize| b as u64;
        let beside = match bvh.beside {
            Some([t, s, r]) => format!(", {} record(s) in a list beside it", t + s + r),
            None => String::new(),
        };
        let build = match bvh.preset {
            Some(preset) => format!("BVH nodes (CWBVH8, {} build{beside})", preset.name()),
            None => "BVH nodes (CWBVH8)".to_string(),
        };
        list.push(once(
            ResourceId::BvhNodes,
            &build,
            bytes(std::mem::size_of_val(bvh.nodes.as_slice())),
            Memory::DeviceLocal,
        ));
        list.push(once(
            ResourceId::BvhPrimitives,
            "BVH primitives",
            bytes(std::mem::size_of_val(bvh.primitives.as_slice())),
            Memory::DeviceLocal,
        ));
        list.push(once(
            ResourceId::BvhNormals,
            "BVH shading normals",
            bytes(std::mem::size_of_val(bvh.normals.as_slice())),
            Memory::DeviceLocal,
        ));
        list.push(once(
            ResourceId::BvhRoot,
            "BVH root box",
            bytes_of::<crate::bvh::GpuRootBox>(1),
            Memory::DeviceLocal,
        ));
        if raytrace {
            list.push(once(
                ResourceId::TraceCamera,
                "trace camera",
                bytes_of::<crate::gpu::types::GpuTraceCamera>(1),
                Memory::DeviceLocal,
            ));
        }
        list.push(per_slot(
            ResourceId::RayCounts,
            "ray counts",
            bytes_of::<[u32; 2]>(crate::passes::trace::COUNT_ENTRIES as u64),
            Memory::DeviceToHost,
        ));
        list.push(per_slot(
            ResourceId::TraceWork,
            "trace work counters",
            bytes_of::<u32>(u64::from(light_groups)),
            Memory::DeviceLocal,
        ));
    }
    let buffers: Vec<BufferPlan> = list
        .into_iter()
        .chain([
            once(
                ResourceId::Materials,
                "materials",
                bytes_of::<GpuMaterial>(materials.len().max(1) as u64),
                Memory::DeviceLocal,
            ),
            per_slot(
                ResourceId::Lights,
                "lights",
                bytes_of::<GpuLight>(lights.len().max(1) as u64),
                Memory::HostToDevice,
            ),
            per_slot(
                ResourceId::Readback,
                "readback",
                crate::gpu::readback::buffer_bytes(
                    out.width,
                    out.height,
                    target.format.texel_bytes(),
                ),
                Memory::DeviceToHost,
            ),
            per_slot(
                ResourceId::Timestamps,
                "timestamps",
                bytes_of::<u64>(2 * passes.len() as u64),
                Memory::DeviceToHost,
            ),
        ])
        .map(|(id, name, bytes_each, copies, memory)| BufferPlan {
            accesses: accesses_of(id, memory, &passes),
            id,
            name,
            bytes: bytes_each * u64::from(copies),
            bytes_each,
            copies,
            memory,
        })
        .collect();
    let image = |id, name: &str, format: Format, samples: u32| ImagePlan {
        id,
        name: name.to_string(),
        format,
        width: out.width,
        height: out.height,
        samples,
        bytes: u64::from(out.width)
            * u64::from(out.height)
            * format.texel_bytes()
            * u64::from(samples),
        accesses: accesses_of(id, Memory::DeviceLocal, &passes),
    };
    let mut images = vec![image(
        ResourceId::Colour,
        "colour target",
        target.format,
        sampling.msaa,
    )];
    if !raytrace {
        images.push(image(
            ResourceId::Depth,
            "depth target (reversed Z)",
            Format::D32Float,
            sampling.msaa,
        ));
    }
    if hybrid {
        images.push(image(
            ResourceId::GBufferHit,
            "G-buffer: position, material",
            Format::Rgba32Uint,
            1,
        ));
        images.push(image(
            ResourceId::GBufferNormals,
            "G-buffer: normals (octahedral snorm16)",
            Format::Rg32Uint,
            1,
        ));
    }
    if sampling.msaa > 1 {
        images.push(image(
            ResourceId::Resolve,
            "resolved colour",
            target.format,
            1,
        ));
    }
    // Storage buffers must fit the device's range for the shaders to see them whole.
    let storage = |a: &Access| {
        matches!(
            a,
            Access::GraphicsStorageRead
                | Access::ComputeStorageRead
                | Access::ComputeStorageWrite
                | Access::ComputeStorageReadWrite
        )
    };
    for b in buffers.iter().filter(|b| b.accesses.iter().any(storage)) {
        if b.bytes_each > caps.max_storage_buffer_range {
            return Err(PlanError::Unsupported(format!(
                "{} need {} bytes; this device's storage buffers hold at most {}",
                b.name, b.bytes_each, caps.max_storage_buffer_range
            )));
        }
    }
    // So must the lights' uniform buffer; its size is the number of lights.
    // (The traced kernels read them from a storage buffer where they do not fit, and the raster
    // passes so read the materials: their uniform binding covers the buffer's start only.)
    let uniform = |a: &Access| matches!(a, Access::GraphicsUniformRead);
    let lights_only = |b: &&BufferPlan| b.id == ResourceId::Lights;
    for b in buffers
        .iter()
        .filter(lights_only)
        .filter(|b| b.accesses.iter().any(uniform))
    {
        if b.bytes_each > caps.max_uniform_buffer_range {
            return Err(PlanError::Unsupported(format!(
                "the scene's {} lights need {} bytes of uniform buffer; {} holds at most {} \
                 bytes ({} lights); use fewer lights",
                lights.len(),
                b.bytes_each,
                caps.name,
                caps.max_uniform_buffer_range,
                caps.max_uniform_buffer_range / std::mem::size_of::<GpuLight>() as u64
            )));
        }
    }
    // Checked before allocating anything: one resource past the device's largest allocation, or
    // all together past its memory, would fail half-way through the upload.
    let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
    let each = buffers
        .iter()
        .map(|b| (&b.name, b.bytes_each))
        .chain(images.iter().map(|i| (&i.name, i.bytes)));
    for (name, one) in each {
        if one > caps.max_allocation_bytes {
            return Err(PlanError::OutOfMemory {
                what: format!("one {name}"),
                needed_mib: mib(one),
                available_mib: mib(caps.max_allocation_bytes),
                device: format!("{} as its largest single allocation", caps.name),
            });
        }
    }
    let total: u64 =
        buffers.iter().map(|b| b.bytes).sum::<u64>() + images.iter().map(|i| i.bytes).sum::<u64>();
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
        mode: match mode {
            Mode::Raytrace => "raytrace",
            Mode::Hybrid => "hybrid",
            _ => "raster",
        }
        .into(),
        shading: if vertex_shading { "vertex" } else { "pixel" }.into(),
        width: out.width,
        height: out.height,
        sampling,
        target,
        passes,
        lights,
        materials,
        culled_objects,
        left_out,
        buffers,
        images,
        triangles,
        raster_triangles,
        vertices: if raytrace { 0 } else { vertices },
        bvh_build_ms: bvh.as_ref().map(|b| b.build_ms),
        count_rays: options.count_rays && bvh.is_some(),
        bvh,
    })
}

/// The colour target for frames that go to `output` in `encoding`, rendered in `mode` with
/// `sampling`: 8 bits where the output stores 8 bits and nothing is averaged on the host (nor,
/// in hybrid mode, composited into the target), float everywhere else.
///
/// With `light_groups` (more than one, [`PlanOptions::light_groups`]) raytrace mode's target is
/// float: each dispatch adds its colour to it.
///
/// In raytrace mode the kernel stores each pixel once, its samples averaged in float, into an
/// RGBA8 UNORM storage image (no storage image takes an `_SRGB` format), encoding sRGB itself
/// in f32 first (trace_kernel.glsl's `trace_target_texel`). On lavapipe that matched the f64
/// encoder on every channel of the dense ramp below and of Whitted's spheres at four samples; a
/// linear UNORM store was one step off on 12% of Whitted's channels, the background's 0.3, whose
/// f32 product with 255 rounds to 76.5 and then to even where the encoder's f64 one is above.
/// The float target's store is a loop over the lanes per channel into four times the bytes; the
/// 8-bit one without the sRGB curve made Whitted's trace pass 4% faster, with it (three `pow`s
/// a pixel) 1.7% (min 18.93 -> 18.60 ms, six alternating runs on a quiet hour). The process
/// gains more: a quarter of the bytes to read back and no
/// encoding on the host: `lampa render assets/scenes/whitted.toml` 0.206 -> 0.173 s (median of
/// six alternating runs).
///
/// An 8-bit store is the encoder's rule only up to rounding: Vulkan converts a float to UNORM as
/// `round(clamp(x) * 255)` in single precision, and an `_SRGB` store encodes through the
/// driver's own sRGB curve. tests/it/colour_target.rs holds both to the f64 encoder
/// (`capture::encode_rgb8`) over a dense ramp rendered through the real pass (442 368 channels,
/// 161 437 distinct floats in [0, 1), all 256 codes). On lavapipe (Mesa 22.3.6, LLVM 15) the
/// UNORM store matched on every channel; the `_SRGB` store (llvmpipe's approximate curve) was one
/// step off on 23 898 (5.4 %) and never more: within the one step that lets it stand in for host
/// encoding, so an sRGB PNG gets `_SRGB` too. An MSAA resolve averages 8-bit samples, each
/// clamped first, as OpenGL's RGBA8 framebuffer does; that frame is within one step of the
/// float path's except where a sample leaves [0, 1] (the test measures it, and
/// opengl_fixed_function holds it to GL's own 4x frame).
pub fn colour_target(
    output: FrameOutput,
    encoding: crate::scene::Encoding,
    mode: Mode,
    sampling: Sampling,
    light_groups: bool,
) -> TargetPlan {
    let float = |reason: String| TargetPlan {
        format: Format::Rgba32Float,
        readback: "float".into(),
        output,
        reason,
    };
    let kind = match output {
        FrameOutput::Float => {
            return float(
                "frames are read as linear floats (the library's default; report, compare and \
                 golden tests): full precision, values above 1 kept"
                    .into(),
            )
        }
        FrameOutput::Exr => {
            return float("the output is EXR: linear 32-bit float radiance, not clamped".into())
        }
        FrameOutput::Png => "PNG",
        FrameOutput::Gif => "GIF",
    };
    if mode == Mode::Raytrace && light_groups {
        return float(
            "the trace pass shares the lights out among dispatches (PlanOptions::light_groups), \
             each adding its colour to the target's in float"
                .into(),
        );
    }
    if mode == Mode::Raytrace && sampling.jitter_passes == 1 {
        let store = match encoding {
            crate::scene::Encoding::Linear => {
                "the UNORM store clamps and rounds x * 255 in f32, within one step of the f64 \
                 encoder (tests/it/colour_target.rs)"
            }
            crate::scene::Encoding::Srgb => {
                "the kernel encodes sRGB in f32 first (no storage image takes an _SRGB format) and \
                 the UNORM store rounds, within one step of the f64 encoder \
                 (tests/it/colour_target.rs)"
            }
        };
        return TargetPlan {
            format: Format::Rgba8Unorm,
            readback: "rgb8".into(),
            output,
            reason: format!(
                "the output is an 8-bit {kind} and the trace kernel writes each pixel once, its \
                 samples averaged in float: {store}; RGB8 is packed straight from the readback"
            ),
        };
    }
    if mode != Mode::Raster {
        return float(format!(
            "mode is {}: the trace pass writes and composites the colour target as a float \
             storage image",
            if mode == Mode::Raytrace {
                "raytrace"
            } else {
                "hybrid"
            }
        ));
    }
    if sampling.jitter_passes > 1 {
        return float(format!(
            "{} jittered renders are averaged on the host: each would be rounded to 8 bits \
             before the average",
            sampling.jitter_passes
        ));
    }
    let (format, store) = match encoding {
        crate::scene::Encoding::Linear => (
            Format::Rgba8Unorm,
            "the UNORM store clamps and rounds x * 255 as the encoder does",
        ),
        crate::scene::Encoding::Srgb => (
            Format::Rgba8Srgb,
            "the _SRGB store encodes within one step of the f64 sRGB curve (measured on \
             lavapipe, tests/it/colour_target.rs)",
        ),
    };
    let resolve = if sampling.msaa > 1 {
        format!(
            "; the {}x MSAA resolve averages samples clamped to [0, 1], as OpenGL's RGBA8 \
             framebuffer does (within one step of a float average except where a sample is \
             above 1 or below 0)",
            sampling.msaa
        )
    } else {
        String::new()
    };
    TargetPlan {
        format,
        readback: "rgb8".into(),
        output,
        reason: format!(
            "the output is an 8-bit {kind} and nothing is averaged on the host: {store}{resolve}; \
             RGB8 is packed straight from the readback"
        ),
    }
}

/// The raytrace kernel's `TARGET_ENCODING` (trace_kernel.glsl) for a colour target of `format`:
/// 0 for a float target (the colour as traced), 1 for an 8-bit linear one (the UNORM store's
/// rounding alone), 2 for 8-bit sRGB (encoded by the kernel before the UNORM store).
fn trace_target_encoding(format: Format, encoding: crate::scene::Encoding) -> u32 {
    match (format.is_8bit(), encoding) {
        (false, _) => 0,
        (true, crate::scene::Encoding::Linear) => 1,
        (true, crate::scene::Encoding::Srgb) => 2,
    }
}

/// The traversal stack the trace pipeline is specialised on: the most groups a walk of the BVH
/// pushes ([`crate::bvh::stack_entries`], its depth less one) rounded up to a multiple of 4. A
/// camera move rebuilds the eye-relative BVH, whose depth may change by a level (the room's is 7
/// or 8 as the eye moves); rounding keeps the specialisation, and so the pipeline, across such
/// moves ([`crate::Renderer::replan`]). Unused room is not free: bvh.glsl's one-word stack is a
/// ladder, a compare and select per entry at every push and pop. Sized by the depth itself, as it
/// was, the bunny's stack (depth 5) had 8 entries where 4 are ever used; with 4 its kernel runs
/// 0.8% fewer instructions (2,037.8 M -> 2,021.1 M, `jit-instructions.sh`), the same walks.
fn bvh_stack_size(depth: u32) -> u32 {
    crate::bvh::stack_entries(depth)
        .next_multiple_of(4)
        .min(crate::bvh::STACK_SIZE)
}

/// The pixels each invocation of a trace kernel takes in turn (trace.glsl's
/// `TRACE_ITEMS_PER_LANE`): llvmpipe runs a subgroup's lanes until the last is done, so with one
/// pixel each, every lane waits for its subgroup's deepest ray tree; with several, a lane done
/// with one starts the next, and the subgroup waits for the largest sum of its lanes' trees,
/// which varies less. Per-frame trace pass over 12 frames in alternating runs on the 2-core
/// build machine (min and median ms; `lampa bench SCENE --frames 3 --no-encode`), 1, 2 and 4:
/// Whitted 88/107, 68/80, 71/85; two facing mirrors 283/375, 250/307, 220/294; the bunny
/// 128/161, 115/146, 121/161; the hybrid room within the noise. More items leave fewer
/// workgroups to share out between the cores at the frame's end.
pub const TRACE_ITEMS_PER_LANE: u32 = 4;

/// The most lights a scene with shadows may have and still get [`TRACE_ITEMS_PER_LANE`] pixels
/// per invocation; past it each invocation takes one. A first guess, which spares such a scene a
/// frame traced twice: the kernels check the limit (trace.glsl's `trace_loop_check`). llvmpipe (Mesa 22.3) cuts every loop of an
/// invocation batch short once its loops together have run 65,535 turns
/// (`LP_MAX_TGSI_LOOP_ITERATIONS`, the README's Limits), and every hit runs the light loop once per
/// light with a shadow walk inside: 1024 shadowed lights over a tessellated ball in hybrid mode,
/// four pixels a lane, left a speckle (tests/it/stability_traced.rs); one pixel a lane did not.
/// Why 64: a shadow walk over such a tree runs about 16 turns and a pixel's ray tree a few hits,
/// so four pixels of four hits each stay under the limit up to about 65,535 / (4 x 4 x 16) = 256
/// lights; 64 keeps a factor of four for deeper trees and larger meshes (a lane of the shipped
/// room in hybrid mode runs at most 5,738 turns with its two lights, the README's Limits).
pub const MANY_SHADOWED_LIGHTS: usize = 64;

/// The most pixels [`PlanOptions::trace_items_per_lane`] may ask each invocation to take: the
/// kernels keep each pixel's colour in registers until the end and unroll their stores.
pub const MAX_TRACE_ITEMS_PER_LANE: u32 = 16;

/// The pixels each invocation of a raytrace kernel takes where its ray trees are small (see
/// [`trace_items_per_lane`]). Trace pass min of alternating runs against four (four runs each,
/// three for glass and mirrors, quiet hour; `lampa bench SCENE --frames 15 --no-encode
/// --no-rays`): Whitted 17.23 -> 16.27 ms, the bunny 40.85 -> 40.05, two facing mirrors 36.97 ->
/// 36.20, glass.toml 110.9 -> 111.9; instructions (`tests/benches/jit-instructions.sh`) -4.8%,
/// -2.7%, -0.7% and +1.1%. glass.toml's trees, glass to depth 8, are large enough to balance a
/// lane's load with four, which is why the depth bound below is 6, Whitted's. In hybrid mode the
/// room's instructions went up 1.8%, so hybrid keeps four.
pub const RAYTRACE_ITEMS_PER_LANE: u32 = 8;

/// The pixels each invocation of `scene`'s trace kernel takes: in raytrace mode
/// [`RAYTRACE_ITEMS_PER_LANE`] where at most half of [`MANY_SHADOWED_LIGHTS`] lights are
/// shadowed and the trees are small (no transparent material, where a ray can make two, or
/// `max_depth` at most 6); else [`TRACE_ITEMS_PER_LANE`], or one with shadows and more than
/// [`MANY_SHADOWED_LIGHTS`] lights (the scene's, dark ones too: an upper bound of those the plan
/// keeps). Both bounds keep a batch's loop turns as far under llvmpipe's limit as four pixels
/// with 64 lights do; past the limit the renderer traces the frame again at half as many
/// (trace.glsl's `trace_loop_check`), so a wrong guess costs time, never rays.
pub fn trace_items_per_lane(scene: &Scene) -> u32 {
    let shadowed = if scene.render.shadows {
        scene.lights.len()
    } else {
        0
    };
    let shallow = scene.render.max_depth <= 6 || !scene.materials.iter().any(|m| m.transparent);
    if scene.render.mode == Mode::Raytrace && shallow && shadowed <= MANY_SHADOWED_LIGHTS / 2 {
        RAYTRACE_ITEMS_PER_LANE
    } else if shadowed > MANY_SHADOWED_LIGHTS {
        1
    } else {
        TRACE_ITEMS_PER_LANE
    }
}

/// What the trace kernels are specialised to beyond the lighting: the scene's BVH, whether they
/// read the lights from their uniform buffer, and the materials' constants
/// ([`material_specialisation`]).
struct Traced<'a> {
    bvh: &'a crate::bvh::Bvh,
    lights_uniform: bool,
    materials: Vec<SpecConstant>,
    light: Vec<SpecConstant>,
    count_rays: bool,
    /// `TRACE_ITEMS_PER_LANE`.
    items_per_lane: u32,
    /// `LIGHT_GROUPS` ([`PlanOptions::light_groups`]).
    light_groups: u32,
    /// `TRACE_SHARED_WORK` ([`DeviceCaps::trace_shared_work`]).
    shared_work: bool,
    /// `TRACE_STORE_PER_ITEM` off ([`DeviceCaps::trace_stores_after_loop`]).
    stores_after_loop: bool,
}

/// The trace constants (trace.glsl's and the kernels'), after the lighting constants, and
/// `VERTEX_SHADING` where the kernel reads it (hybrid: `Some(shading is vertex)`). With
/// `lights_uniform` the kernel reads the lights from their uniform buffer, else from the storage
/// buffer view of it (bindings.glsl's LAMPA_LIGHTS_IN_EITHER_BUFFER).
fn trace_specialisation(
    keep: bool,
    scene: &Scene,
    lighting: Vec<SpecConstant>,
    traced: &Traced,
    vertex_shading: Option<bool>,
) -> Vec<SpecConstant> {
    let (bvh, lights_uniform) = (traced.bvh, traced.lights_uniform);
    let r = &scene.render;
    let bg = scene.output.background.as_vec3();
    let refracts = keep || scene.materials.iter().any(|m| m.transparent);
    let exact = keep
        || scene.materials.iter().any(|m| {
            m.fresnel == crate::scene::Fresnel::Exact && (m.ior.is_some() || m.kappa.is_some())
        });
    let list = bvh.listed();
    let mut specialisation: Vec<SpecConstant> = lighting;
    if !lights_uniform {
        // The uniform block then sizes one light, within the range bound of it.
        for c in specialisation
            .iter_mut()
            .filter(|c| c.id == spec_id::LIGHT_CAPACITY)
        {
            c.value = 1;
        }
    }
    specialisation.push(SpecConstant {
        name: "LIGHTS_UNIFORM".into(),
        id: spec_id::LIGHTS_UNIFORM,
        value: lights_uniform as u32,
    });
    if let Some(vertex_shading) = vertex_shading {
        specialisation.push(SpecConstant {
            name: "VERTEX_SHADING".into(),
            id: spec_id::VERTEX_SHADING,
            value: vertex_shading as u32,
        });
    }
    specialisation.extend(
        [
            ("MAX_DEPTH", spec_id::MAX_DEPTH, r.max_depth),
            // Floats travel as their bits (specialisation data is raw 32-bit words).
            (
                "MIN_WEIGHT",
                spec_id::MIN_WEIGHT,
                (r.min_weight as f32).to_bits(),
            ),
            ("SHADOWS", spec_id::SHADOWS, r.shadows as u32),
            ("BACKGROUND_R", spec_id::BACKGROUND_R, bg.x.to_bits()),
            ("BACKGROUND_G", spec_id::BACKGROUND_G, bg.y.to_bits()),
            ("BACKGROUND_B", spec_id::BACKGROUND_B, bg.z.to_bits()),
            ("HAS_REFRACTION", spec_id::HAS_REFRACTION, refracts as u32),
            (
                "HAS_EXACT_FRESNEL",
                spec_id::HAS_EXACT_FRESNEL,
                exact as u32,
            ),
            (
                "BVH_STACK_SIZE",
                spec_id::BVH_STACK_SIZE,
                bvh_stack_size(bvh.depth),
            ),
            // With --no-plan the general two-word stack entries, which any tree takes.
            (
                "BVH_SMALL",
                spec_id::BVH_SMALL,
                (!keep && bvh.small()) as u32,
            ),
            (
                "HAS_TRIANGLES",
                spec_id::HAS_TRIANGLES,
                (keep || bvh.tree_has_kind(crate::bvh::PRIM_TRIANGLE)) as u32,
            ),
            (
                "HAS_SPHERES",
                spec_id::HAS_SPHERES,
                (keep || bvh.tree_has_kind(crate::bvh::PRIM_SPHERE)) as u32,
            ),
            (
                "HAS_RECTANGLES",
                spec_id::HAS_RECTANGLES,
                (keep || bvh.tree_has_kind(crate::bvh::PRIM_RECTANGLE)) as u32,
            ),
            ("LIST_TRIANGLES", spec_id::LIST_TRIANGLES, list[0]),
            ("LIST_SPHERES", spec_id::LIST_SPHERES, list[1]),
            ("LIST_RECTANGLES", spec_id::LIST_RECTANGLES, list[2]),
            (
                "LIST_BESIDE_TREE",
                spec_id::LIST_BESIDE_TREE,
                bvh.beside.is_some() as u32,
            ),
            (
                "TRACE_ITEMS_PER_LANE",
                spec_id::TRACE_ITEMS_PER_LANE,
                traced.items_per_lane,
            ),
            ("COUNT_RAYS", spec_id::COUNT_RAYS, traced.count_rays as u32),
        ]
        .into_iter()
        .map(|(name, id, value)| SpecConstant {
            name: name.to_string(),
            id,
            value,
        }),
    );
    if traced.light_groups > 1 {
        // Only where asked: every other plan's constants stay as they were.
        specialisation.push(SpecConstant {
            name: "LIGHT_GROUPS".into(),
            id: spec_id::LIGHT_GROUPS,
            value: traced.light_groups,
        });
    }
    if traced.shared_work {
        // Only where the device calls for it: other devices' constants stay as they were.
        specialisation.push(SpecConstant {
            name: "TRACE_SHARED_WORK".into(),
            id: spec_id::TRACE_SHARED_WORK,
            value: 1,
        });
    }
    if traced.stores_after_loop {
        // Likewise.
        specialisation.push(SpecConstant {
            name: "TRACE_STORE_PER_ITEM".into(),
            id: spec_id::TRACE_STORE_PER_ITEM,
            value: 0,
        });
    }
    specialisation.extend(list_specialisation(bvh));
    specialisation.extend(traced.materials.iter().cloned());
    specialisation.extend(traced.light.iter().cloned());
    specialisation
}

/// The most materials the trace kernels take as specialisation constants
/// (shaders/include/material_constants.glsl); a scene with more reads them as texels.
pub const MATERIAL_CONSTANT_LIMIT: usize = 8;

/// The uploaded `materials` (GPU order) as the trace kernels' `MATERIAL_*` constants and their
/// number as `MATERIAL_CONSTANTS`, where there are at most [`MATERIAL_CONSTANT_LIMIT`]; else
/// (and with `keep`) `MATERIAL_CONSTANTS = 0`, and the kernels read them as texels. A hit's
/// material is then a select among constants rather than ten texel loads per lane, and a field
/// every material shares folds away. With them `GREY_WEIGHTS` ([`grey_weights`]).
pub fn material_specialisation(
    scene: &Scene,
    materials: &[usize],
    keep: bool,
) -> Vec<SpecConstant> {
    let count = if keep || materials.len() > MATERIAL_CONSTANT_LIMIT {
        0
    } else {
        materials.len()
    };
    let gpu_index = gpu_material_index(scene.materials.len(), materials);
    let gpu = crate::renderer::gpu_materials(scene, materials, &gpu_index);
    let mut out = vec![
        spec!(MATERIAL_CONSTANTS = count),
        spec!(GREY_WEIGHTS = !keep && grey_weights(&gpu)),
    ];
    if count == 0 {
        return out;
    }
    for (m, material) in gpu.iter().enumerate() {
        let words: &[u32] = bytemuck::cast_slice(std::slice::from_ref(material));
        for (k, &value) in words.iter().enumerate() {
            let (r, c) = (k / 4, k % 4);
            out.push(SpecConstant {
                name: format!("MATERIAL_{m}_{r}_{}", ["X", "Y", "Z", "W"][c]),
                id: spec_id::MATERIAL_0_0_X + (40 * m + k) as u32,
                value,
            });
        }
    }
    out
}

/// Whether every uploaded material's traced factors are grey: its reflectance, ior, kappa and
/// transmittance the same bits in all three channels, as the kernels read them. Then every kr and
/// kt is grey (the kernels work each channel out alike), and so is every ray's weight, which the
/// Trace loop then carries and stacks as one channel (trace.glsl's `GREY_WEIGHTS`).
pub fn grey_weights(materials: &[GpuMaterial]) -> bool {
    let grey = |v: glam::Vec4| v.x.to_bits() == v.y.to_bits() && v.y.to_bits() == v.z.to_bits();
    materials
        .iter()
        .all(|m| grey(m.reflectance) && grey(m.ior) && grey(m.kappa) && grey(m.transmittance))
}

/// The trace kernels' `LIGHT_CONSTANTS` and, where it is set, a scene's only kept light's terms
/// that do not move (bindings.glsl's `lights_load`): its colours, attenuation, spot cutoff and
/// exponent, the words [`crate::renderer::gpu_light`] uploads for them, so the kernel reads the
/// same bits. Its position and direction stay in the light buffer, as a motion or `aim_at` moves
/// them every frame. None with more lights or with `keep`. The products of a light's and a
/// material's colours then fold into constants, and the light's colours take no register across
/// the Trace loop: Whitted's kernel 2.7% fewer instructions (callgrind). A colour edited in a
/// [`crate::Renderer::replan`] builds the trace pipeline again, as a material's does.
pub fn light_specialisation(scene: &Scene, lights: &[usize], keep: bool) -> Vec<SpecConstant> {
    let only = match lights {
        [only] if !keep => Some(&scene.lights[*only]),
        _ => None,
    };
    let mut out = vec![spec!(LIGHT_CONSTANTS = only.is_some())];
    let Some(light) = only else {
        return out;
    };
    // The colours do not move with time or eye: any pose gives the same words.
    let gpu = crate::renderer::gpu_light(
        &crate::scene::animation::pose(light, 0.0),
        glam::DVec3::ZERO,
    );
    out.extend([
        spec!(LIGHT_AMBIENT_R = gpu.ambient.x.to_bits()),
        spec!(LIGHT_AMBIENT_G = gpu.ambient.y.to_bits()),
        spec!(LIGHT_AMBIENT_B = gpu.ambient.z.to_bits()),
        spec!(LIGHT_SPOT_EXPONENT = gpu.ambient.w.to_bits()),
        spec!(LIGHT_DIFFUSE_R = gpu.diffuse.x.to_bits()),
        spec!(LIGHT_DIFFUSE_G = gpu.diffuse.y.to_bits()),
        spec!(LIGHT_DIFFUSE_B = gpu.diffuse.z.to_bits()),
        spec!(LIGHT_SPECULAR_R = gpu.specular.x.to_bits()),
        spec!(LIGHT_SPECULAR_G = gpu.specular.y.to_bits()),
        spec!(LIGHT_SPECULAR_B = gpu.specular.z.to_bits()),
        spec!(LIGHT_K0 = gpu.attenuation.x.to_bits()),
        spec!(LIGHT_K1 = gpu.attenuation.y.to_bits()),
        spec!(LIGHT_K2 = gpu.attenuation.z.to_bits()),
        spec!(LIGHT_COS_CUTOFF = gpu.direction.w.to_bits()),
    ]);
    out
}

/// A list's records as the trace kernels' constants (shaders/include/bvh_list_rows.glsl): the
/// words of each record that do not move with the camera as `LIST_FIXED_*`
/// ([`crate::bvh::list_eye_free_words`]) and its header as `LIST_HEADER_*`, of a list scene or
/// of the list beside a tree; none for a tree alone.
/// The camera-relative words stay in the buffer, so that a camera move keeps the pipeline.
pub fn list_specialisation(bvh: &crate::bvh::Bvh) -> Vec<SpecConstant> {
    let listed: u32 = bvh.listed().iter().sum();
    let mut out = Vec::new();
    for (i, p) in bvh.primitives.iter().enumerate().take(listed as usize) {
        for (k, w) in crate::bvh::list_eye_free_words(p).into_iter().enumerate() {
            out.push(SpecConstant {
                name: format!("LIST_FIXED_{i}_{k}"),
                id: spec_id::LIST_FIXED_0_0 + (16 * i + k) as u32,
                value: w.to_bits(),
            });
        }
        out.push(SpecConstant {
            name: format!("LIST_HEADER_{i}"),
            id: spec_id::LIST_HEADER_0 + 16 * i as u32,
            value: p.header(),
        });
    }
    out
}

/// The kinds of scene data the trace kernels take as specialisation constants, as the text
/// report names them.
const DATA_CONSTANTS: [&str; 2] = ["materials", "list records"];

/// The kind of scene data (one of [`DATA_CONSTANTS`]) a constant named `name` holds, if any.
fn data_constant(name: &str) -> Option<&'static str> {
    let material = name
        .strip_prefix("MATERIAL_")
        .is_some_and(|rest| rest.starts_with(|c: char| c.is_ascii_digit()));
    if material {
        Some(DATA_CONSTANTS[0])
    } else if name.starts_with("LIST_FIXED_") || name.starts_with("LIST_HEADER_") {
        Some(DATA_CONSTANTS[1])
    } else {
        None
    }
}

/// What the trace constants leave out, with reasons (for `check` and `--explain`).
pub fn traced_code_left_out(scene: &Scene) -> Vec<LeftOut> {
    let mut out = Vec::new();
    if !scene.materials.iter().any(|m| m.transparent) {
        out.push(LeftOut {
            what: "refraction code".into(),
            reason: "no material is transparent (HAS_REFRACTION = 0)".into(),
        });
    }
    if !scene.materials.iter().any(|m| {
        m.fresnel == crate::scene::Fresnel::Exact && (m.ior.is_some() || m.kappa.is_some())
    }) {
        out.push(LeftOut {
            what: "exact-Fresnel code".into(),
            reason: "no material asks for fresnel = \"exact\" (HAS_EXACT_FRESNEL = 0)".into(),
        });
    }
    out
}

/// Raytrace mode's kernel where the lights are shared out among dispatches: it has no variants.
pub const TRACE_GROUPED_KERNEL: &str = "trace/trace_grouped.comp";

/// Raytrace mode's pass list: the trace kernel writes the colour target as a storage image, then
/// the copy to the host. The lighting constants are the raster pass's; the trace constants are
/// trace.glsl's and the kernel's.
fn trace_passes(
    keep: bool,
    scene: &Scene,
    lighting: Vec<SpecConstant>,
    traced: &Traced,
    target: &TargetPlan,
) -> Vec<PassPlan> {
    use Access::*;
    use ResourceId::*;
    let bvh = traced.bvh;
    let mut specialisation = trace_specialisation(keep, scene, lighting, traced, None);
    specialisation.push(SpecConstant {
        name: "SAMPLES".into(),
        id: spec_id::SAMPLES,
        value: scene.output.samples.clamp(1, 8),
    });
    specialisation.push(SpecConstant {
        name: "TARGET_ENCODING".into(),
        id: spec_id::TARGET_ENCODING,
        value: trace_target_encoding(target.format, scene.output.encoding),
    });
    let u = |resource, access| Use { resource, access };
    vec![
        PassPlan {
            name: "trace".into(),
            kind: PassKind::Trace,
            // A list's kernel has no tree walk to compile (trace_list.comp says what it saves);
            // one that adds light groups reads its target (trace_grouped.comp).
            pipeline: if traced.light_groups > 1 {
                TRACE_GROUPED_KERNEL
            } else if bvh.list.is_some() {
                "trace/trace_list.comp"
            } else {
                "trace/trace.comp"
            }
            .into(),
            defines: if traced.light_groups > 1 {
                Vec::new()
            } else {
                trace_variant(&specialisation)
            },
            specialisation,
            uses: vec![
                // As a uniform and as a storage buffer (the kernel reads one, see LIGHTS_UNIFORM).
                u(Lights, ComputeUniformRead),
                u(Lights, ComputeStorageRead),
                // As texels (bindings.glsl's LAMPA_MATERIALS_AS_TEXELS).
                u(Materials, ComputeTexelRead),
                u(BvhNodes, ComputeTexelRead),
                u(BvhPrimitives, ComputeTexelRead),
                // The list's records (bvh.glsl's BvhList), read at constant offsets.
                u(BvhPrimitives, ComputeUniformRead),
                u(BvhNormals, ComputeTexelRead),
                u(BvhRoot, ComputeUniformRead),
                u(TraceCamera, ComputeUniformRead),
                // Zeroed by a fill, then counted into by the kernel (the pass orders the two).
                u(RayCounts, TransferWrite),
                u(RayCounts, ComputeStorageReadWrite),
                u(TraceWork, TransferWrite),
                u(TraceWork, ComputeStorageReadWrite),
                // Light groups add to what the dispatch before wrote.
                u(
                    Colour,
                    if traced.light_groups > 1 {
                        ComputeStorageReadWrite
                    } else {
                        ComputeStorageWrite
                    },
                ),
            ],
        },
        PassPlan {
            name: "readback".into(),
            kind: PassKind::Readback,
            pipeline: "copy image to buffer".into(),
            defines: Vec::new(),
            specialisation: Vec::new(),
            uses: vec![u(Colour, TransferRead), u(Readback, TransferWrite)],
        },
    ]
}

/// Hybrid mode's pass list: the G-buffer pass rasterises the primary hits (and, with vertex
/// shading, the Gouraud colour into the colour target), the trace pass reads them, traces the
/// secondary and shadow rays and writes the colour target, then the copy to the host.
fn hybrid_passes(
    keep: bool,
    scene: &Scene,
    lighting: Vec<SpecConstant>,
    raster_materials: Vec<SpecConstant>,
    traced: &Traced,
    vertex_shading: bool,
) -> Vec<PassPlan> {
    use Access::*;
    use ResourceId::*;
    let u = |resource, access| Use { resource, access };
    let mut gbuffer = vec![
        u(Vertices, VertexInput),
        u(Indices, IndexInput),
        u(GBufferHit, ColourAttachmentWrite),
        u(GBufferNormals, ColourAttachmentWrite),
        u(Depth, DepthAttachmentWrite),
    ];
    // With pixel shading the G-buffer pass only records the hit: the trace pass lights it, so
    // the lights stay a storage buffer and their number is not bound by maxUniformBufferRange.
    let gbuffer_specialisation = if vertex_shading {
        gbuffer.extend([
            // A uniform buffer, as in the raster pass (bindings.glsl's
            // LAMPA_LIGHTS_IN_UNIFORM_BUFFER).
            u(Lights, GraphicsUniformRead),
            // As a uniform and as a storage buffer (the shaders read one, MATERIALS_UNIFORM).
            u(Materials, GraphicsUniformRead),
            u(Materials, GraphicsStorageRead),
            u(Colour, ColourAttachmentWrite),
        ]);
        lighting.iter().cloned().chain(raster_materials).collect()
    } else {
        Vec::new()
    };
    let pipeline = if vertex_shading {
        RASTER_GBUFFER_VERTEX_SHADING
    } else {
        RASTER_GBUFFER_PIXEL_SHADING
    };
    let trace_spec = trace_specialisation(keep, scene, lighting, traced, Some(vertex_shading));
    vec![
        PassPlan {
            name: "gbuffer".into(),
            kind: PassKind::GBuffer,
            pipeline: pipeline.into(),
            defines: Vec::new(),
            specialisation: gbuffer_specialisation,
            uses: gbuffer,
        },
        PassPlan {
            name: "trace".into(),
            kind: PassKind::HybridTrace,
            pipeline: "trace/hybrid.comp".into(),
            defines: trace_variant(&trace_spec),
            specialisation: trace_spec,
            uses: vec![
                // As a uniform and as a storage buffer (the kernel reads one, see LIGHTS_UNIFORM).
                u(Lights, ComputeUniformRead),
                u(Lights, ComputeStorageRead),
                // As texels (bindings.glsl's LAMPA_MATERIALS_AS_TEXELS).
                u(Materials, ComputeTexelRead),
                u(BvhNodes, ComputeTexelRead),
                u(BvhPrimitives, ComputeTexelRead),
                // The list's records (bvh.glsl's BvhList), read at constant offsets.
                u(BvhPrimitives, ComputeUniformRead),
                u(BvhNormals, ComputeTexelRead),
                u(BvhRoot, ComputeUniformRead),
                u(GBufferHit, ComputeStorageRead),
                u(GBufferNormals, ComputeStorageRead),
                u(RayCounts, TransferWrite),
                u(RayCounts, ComputeStorageReadWrite),
                u(TraceWork, TransferWrite),
                u(TraceWork, ComputeStorageReadWrite),
                // Read and written whatever the shading and groups: the kernel reads the raster
                // pass's Gouraud colours with vertex shading and a light group's sum after the
                // first, and its SPIR-V holds both reads either way (a specialisation constant
                // drops them); synchronisation validation takes the SPIR-V's accesses.
                u(Colour, ComputeStorageReadWrite),
            ],
        },
        PassPlan {
            name: "readback".into(),
            kind: PassKind::Readback,
            pipeline: "copy image to buffer".into(),
            defines: Vec::new(),
            specialisation: Vec::new(),
            uses: vec![u(Colour, TransferRead), u(Readback, TransferWrite)],
        },
    ]
}

/// The trace kernels' `// lampa-variants:` macros, in their order, each with the
/// specialisation constant whose 0 lets the plan pick the kernel without that code.
pub(crate) const TRACE_VARIANTS: [(u32, &str); 3] = [
    (spec_id::HAS_TRIANGLES, "LAMPA_WITHOUT_TRIANGLES"),
    (spec_id::HAS_SPHERES, "LAMPA_WITHOUT_SPHERES"),
    (spec_id::HAS_EXACT_FRESNEL, "LAMPA_WITHOUT_EXACT_FRESNEL"),
];

/// A trace kernel's variant (its `// lampa-variants:` macros, in their order): without the
/// code of a primitive kind the scene has none of, and without exact Fresnel where no material
/// asks for it, as its specialisation constants already say (`--no-plan` keeps them all, so it
/// gets the kernel with everything).
fn trace_variant(specialisation: &[SpecConstant]) -> Vec<String> {
    let off = |id| specialisation.iter().any(|c| c.id == id && c.value == 0);
    TRACE_VARIANTS
        .into_iter()
        .filter(|&(id, _)| off(id))
        .map(|(_, define)| define.to_string())
        .collect()
}

/// Raster mode's pass list: the forward pass, then the copy of the finished image to the host.
/// Vertex shading has its own shaders, which pass on only the lit colours.
fn raster_passes(
    specialisation: Vec<SpecConstant>,
    vertex_shading: bool,
    msaa: u32,
) -> Vec<PassPlan> {
    use Access::*;
    use ResourceId::*;
    let output = if msaa > 1 { Resolve } else { Colour };
    let u = |resource, access| Use { resource, access };
    let mut raster = vec![
        u(Vertices, VertexInput),
        u(Indices, IndexInput),
        u(Colour, ColourAttachmentWrite),
        u(Depth, DepthAttachmentWrite),
    ];
    if vertex_shading {
        raster.extend([
            // A uniform buffer: bindings.glsl's LAMPA_LIGHTS_IN_UNIFORM_BUFFER says why.
            u(Lights, GraphicsUniformRead),
            // As a uniform and as a storage buffer (the shaders read one, MATERIALS_UNIFORM).
            u(Materials, GraphicsUniformRead),
            u(Materials, GraphicsStorageRead),
        ]);
    } else {
        // As texels: bindings.glsl's LAMPA_LIGHTS_AS_TEXELS says why.
        raster.extend([
            u(Lights, GraphicsTexelRead),
            u(Materials, GraphicsTexelRead),
        ]);
    }
    if msaa > 1 {
        raster.push(u(Resolve, ColourAttachmentWrite));
    }
    vec![
        PassPlan {
            name: "raster".into(),
            kind: PassKind::Raster,
            pipeline: if vertex_shading {
                RASTER_VERTEX_SHADING
            } else {
                RASTER_PIXEL_SHADING
            }
            .into(),
            defines: Vec::new(),
            specialisation,
            uses: raster,
        },
        PassPlan {
            name: "readback".into(),
            kind: PassKind::Readback,
            pipeline: "copy image to buffer".into(),
            defines: Vec::new(),
            specialisation: Vec::new(),
            uses: vec![u(output, TransferRead), u(Readback, TransferWrite)],
        },
    ]
}

/// Every access to `id`: the passes', in pass order, then the upload's or the host's as its
/// memory implies. Timestamps are written by the renderer around every pass.
fn accesses_of(id: ResourceId, memory: Memory, passes: &[PassPlan]) -> Vec<Access> {
    let mut out: Vec<Access> = Vec::new();
    let mut add = |a: Access| {
        if !out.contains(&a) {
            out.push(a);
        }
    };
    if id == ResourceId::Timestamps {
        add(Access::TransferWrite);
    }
    if memory == Memory::HostToDevice {
        add(Access::HostWrite);
    }
    if memory == Memory::DeviceLocal
        && !matches!(
            id,
            ResourceId::Colour
                | ResourceId::Resolve
                | ResourceId::Depth
                | ResourceId::GBufferHit
                | ResourceId::GBufferNormals
        )
    {
        add(Access::TransferWrite);
    }
    for u in passes
        .iter()
        .flat_map(|p| &p.uses)
        .filter(|u| u.resource == id)
    {
        add(u.access);
    }
    if memory == Memory::DeviceToHost {
        add(Access::HostRead);
    }
    out
}

/// Scene material index -> GPU material index, for the uploaded `materials`.
pub fn gpu_material_index(scene_materials: usize, materials: &[usize]) -> Vec<u32> {
    let mut gpu_index = vec![0u32; scene_materials];
    for (g, &m) in materials.iter().enumerate() {
        gpu_index[m] = g as u32;
    }
    gpu_index
}

/// One draw of the raster pass: a run of the index buffer whose triangles share a material.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Draw {
    /// The run's first index.
    pub first_index: u32,
    /// Its length in indices.
    pub index_count: u32,
    /// The GPU material every triangle of the run has, pushed as a constant per draw.
    pub material: u32,
    /// Its back material's GPU index (itself without one), pushed beside it.
    pub back: u32,
    /// Whether its back faces are culled: its triangles are of objects in
    /// [`Plan::culled_objects`], whose back faces the front faces always hide.
    pub cull_back: bool,
}

/// The raster pass's index buffer and its draws, one per GPU material and culling (the triangles
/// of `culled_objects` in a draw of their own): the world's triangles sorted by material, then
/// culling, in their order within each. The material is a push constant per draw
/// rather than a per-vertex attribute, so a shader's material loads are uniform (llvmpipe loads
/// a storage buffer at an index it cannot prove uniform lane by lane, lp_bld_nir_soa.c), as
/// OpenGL's glMaterial is state per draw, and a vertex shared by two materials is uploaded once.
///
/// `materials` are the uploaded GPU materials, whose `back` indices the draws carry.
pub fn raster_draws(
    world: &WorldMesh,
    gpu_index: &[u32],
    materials: &[GpuMaterial],
    culled_objects: &[usize],
    eye: glam::DVec3,
) -> (Vec<u32>, Vec<Draw>) {
    let material_of = |t: usize| {
        let m = world.triangle_material[t] as usize;
        gpu_index.get(m).copied().unwrap_or(0)
    };
    let culled = triangle_of(world, culled_objects);
    let drawn = drawn_triangles(world, culled_objects, eye);
    let mut order: Vec<usize> = (0..world.triangles.len()).filter(|&t| drawn[t]).collect();
    // Stable: each material's triangles keep the mesh's order, and with it the vertex reuse
    // the rasteriser's vertex cache sees.
    order.sort_by_key(|&t| (material_of(t), culled(t)));
    let mut indices = Vec::with_capacity(world.triangles.len() * 3);
    let mut draws: Vec<Draw> = Vec::new();
    for t in order {
        let material = material_of(t);
        let cull_back = culled(t);
        match draws.last_mut() {
            Some(d) if d.material == material && d.cull_back == cull_back => d.index_count += 3,
            _ => draws.push(Draw {
                first_index: indices.len() as u32,
                index_count: 3,
                material,
                back: materials
                    .get(material as usize)
                    .map_or(material, |m| m.back.x),
                cull_back,
            }),
        }
        indices.extend_from_slice(&world.triangles[t]);
    }
    (indices, draws)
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
        self.buffers.iter().map(|b| b.bytes).sum::<u64>()
            + self.images.iter().map(|i| i.bytes).sum::<u64>()
    }

    /// The buffer planned as `id`, if this plan has one.
    pub fn buffer(&self, id: ResourceId) -> Option<&BufferPlan> {
        self.buffers.iter().find(|b| b.id == id)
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
        let drawn = if self.raster_triangles != self.triangles && self.raster_triangles > 0 {
            format!(
                " ({} in the raster pass's index buffer)",
                self.raster_triangles
            )
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "geometry: {} triangles{drawn}, {} vertices",
            self.triangles, self.vertices
        );
        let _ = writeln!(
            s,
            "colour target: {:?}, read back as {} (for {:?} output): {}",
            self.target.format, self.target.readback, self.target.output, self.target.reason
        );
        let _ = writeln!(s, "passes:");
        for pass in &self.passes {
            // The scene data the trace kernels are specialised to (materials, a list's records)
            // as a count of words per kind: the words are in the JSON report.
            let mut spec: Vec<String> = pass
                .specialisation
                .iter()
                .filter(|c| data_constant(&c.name).is_none())
                .map(|c| format!("{}={}", c.name, c.value))
                .collect();
            for kind in DATA_CONSTANTS {
                let words = pass
                    .specialisation
                    .iter()
                    .filter(|c| data_constant(&c.name) == Some(kind))
                    .count();
                if words > 0 {
                    spec.push(format!("{kind}: {words} words"));
                }
            }
            let defines: String = pass.defines.iter().map(|d| format!(" -D{d}")).collect();
            let _ = writeln!(
                s,
                "  {}: {}{defines} [{}]",
                pass.name,
                pass.pipeline,
                spec.join(", ")
            );
        }
        let _ = writeln!(s, "lights kept: {:?}", self.lights);
        let _ = writeln!(s, "buffers:");
        for b in &self.buffers {
            let copies = if b.copies > 1 {
                format!(" (x{} frames in flight)", b.copies)
            } else {
                String::new()
            };
            let _ = writeln!(
                s,
                "  {}{copies}: {} bytes, {:?}, {:?}",
                b.name, b.bytes, b.memory, b.accesses
            );
        }
        let _ = writeln!(s, "images:");
        for i in &self.images {
            let _ = writeln!(
                s,
                "  {} ({:?}, {}x{}, {} sample(s)): {} bytes, {:?}",
                i.name, i.format, i.width, i.height, i.samples, i.bytes, i.accesses
            );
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

    /// `s` planned in `mode` for `caps` with `options`.
    fn plan_in_mode(
        s: &Scene,
        world: &WorldMesh,
        caps: &DeviceCaps,
        mode: Mode,
        options: PlanOptions,
    ) -> Plan {
        let mut s = s.clone();
        s.render.mode = mode;
        plan_with(&s, caps, world, options).unwrap()
    }

    /// The specialisation constant `id` of the plan's trace pass (raytrace's or hybrid's).
    fn trace_constant(p: &Plan, id: u32) -> Option<u32> {
        let traced = [PassKind::Trace, PassKind::HybridTrace];
        let pass = p.passes.iter().find(|p| traced.contains(&p.kind));
        pass.unwrap().constant(id)
    }

    /// Work from a counter: only on a device that asks for it (`trace_shared_work`) and not with
    /// `trace_work_per_group`, as the constant TRACE_SHARED_WORK, in both trace kernels; the
    /// counters always (the kernel's code names them either way), one per light group. And each
    /// pixel stored as its items are done (TRACE_STORE_PER_ITEM, on by default) but where the
    /// device asks to store after the loop (Mesa 22.3's lavapipe) or the options do: then the
    /// constant is 0 in both kernels, and nothing else changes.
    #[test]
    fn trace_work_from_a_counter_and_stores_after_the_loop_only_where_asked() {
        let mut text = String::from(
            "[output]\nwidth = 64\nheight = 48\n[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n\
             [render]\nshadows = true\n[[material]]\nname = \"m\"\n",
        );
        for i in 0..3 {
            text += &format!("[[light]]\ntype = \"point\"\nposition = [{i}, 1, 1]\n");
        }
        text += "[[object]]\nsphere = { center = [0, 0, 0], radius = 1 }\nmaterial = \"m\"\n";
        let s = scene(&text);
        let world = crate::scene::tessellate::build_world(&s);
        let lavapipe = DeviceCaps {
            trace_shared_work: true,
            ..DeviceCaps::unlimited()
        };
        let with = |caps: &DeviceCaps, mode: Mode, options: PlanOptions| {
            plan_in_mode(&s, &world, caps, mode, options)
        };
        let shared = |p: &Plan| trace_constant(p, spec_id::TRACE_SHARED_WORK);
        let counters = |p: &Plan| {
            let b = p.buffers.iter().find(|b| b.id == ResourceId::TraceWork);
            b.map(|b| (b.bytes_each, b.memory))
        };
        for mode in [Mode::Raytrace, Mode::Hybrid] {
            let plain = PlanOptions::default();
            let asked = with(&lavapipe, mode, plain);
            assert_eq!(shared(&asked), Some(1), "{mode:?}");
            assert_eq!(counters(&asked), Some((4, Memory::DeviceLocal)), "{mode:?}");
            let gpu = with(&DeviceCaps::unlimited(), mode, plain);
            assert_eq!(shared(&gpu), None, "{mode:?}");
            assert_eq!(counters(&gpu), Some((4, Memory::DeviceLocal)), "{mode:?}");
            let per_group = PlanOptions {
                trace_work_per_group: true,
                ..plain
            };
            assert_eq!(
                with(&lavapipe, mode, per_group).passes,
                gpu.passes,
                "{mode:?}"
            );
            let grouped = PlanOptions {
                light_groups: Some(3),
                ..plain
            };
            let three = with(&lavapipe, mode, grouped);
            assert_eq!(shared(&three), Some(1), "{mode:?}");
            assert_eq!(
                counters(&three),
                Some((12, Memory::DeviceLocal)),
                "{mode:?}"
            );
        }
        let old_lavapipe = DeviceCaps {
            trace_stores_after_loop: true,
            ..DeviceCaps::unlimited()
        };
        let per_item = |p: &Plan| trace_constant(p, spec_id::TRACE_STORE_PER_ITEM);
        for mode in [Mode::Raytrace, Mode::Hybrid] {
            let plain = PlanOptions::default();
            let gpu = with(&DeviceCaps::unlimited(), mode, plain);
            assert_eq!(per_item(&gpu), None, "{mode:?}");
            let old = with(&old_lavapipe, mode, plain);
            assert_eq!(per_item(&old), Some(0), "{mode:?}");
            let asked = PlanOptions {
                trace_store_after_loop: true,
                ..plain
            };
            assert_eq!(
                with(&DeviceCaps::unlimited(), mode, asked).passes,
                old.passes,
                "{mode:?}"
            );
        }
        // Nothing traced: no trace pass, no counters.
        let mut raster = s.clone();
        raster.render.shadows = false;
        raster.render.mode = Mode::Raster;
        let p = plan(&raster, &lavapipe, &world).unwrap();
        assert_eq!(counters(&p), None);
    }

    /// Light groups: the kernel that adds to its target, a float one, and the constant.
    #[test]
    fn light_groups_take_a_float_target_that_each_dispatch_adds_to() {
        let mut text = String::from(
            "[output]\nwidth = 64\nheight = 48\n[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n\
             [render]\nmode = \"raytrace\"\nshadows = true\n[[material]]\nname = \"m\"\n",
        );
        for i in 0..5 {
            text += &format!("[[light]]\ntype = \"point\"\nposition = [{i}, 1, 1]\n");
        }
        text += "[[object]]\nsphere = { center = [0, 0, 0], radius = 1 }\nmaterial = \"m\"\n";
        let s = scene(&text);
        let world = crate::scene::tessellate::build_world(&s);
        let caps = DeviceCaps::unlimited();
        let with = |mode: Mode, groups: Option<u32>| {
            let mut s = s.clone();
            s.render.mode = mode;
            let options = PlanOptions {
                output: FrameOutput::Png,
                light_groups: groups,
                ..Default::default()
            };
            plan_with(&s, &caps, &world, options)
        };
        let trace = |p: &Plan| p.passes.iter().find(|p| p.name == "trace").unwrap().clone();
        let groups = |p: &PassPlan| p.constant(spec_id::LIGHT_GROUPS);
        let colour = |p: &PassPlan| {
            p.uses
                .iter()
                .find(|u| u.resource == ResourceId::Colour)
                .unwrap()
                .access
        };
        // Without groups: the list kernel, an 8-bit target for a PNG, no LIGHT_GROUPS constant.
        let one = with(Mode::Raytrace, None).unwrap();
        assert_eq!(trace(&one).pipeline, "trace/trace_list.comp");
        assert_eq!(one.target.format, Format::Rgba8Unorm);
        assert_eq!(groups(&trace(&one)), None);
        assert_eq!(with(Mode::Raytrace, Some(1)).unwrap().passes, one.passes);
        // With: the kernel that reads its target, which is float, read and written.
        let three = with(Mode::Raytrace, Some(3)).unwrap();
        assert_eq!(trace(&three).pipeline, TRACE_GROUPED_KERNEL);
        assert!(trace(&three).defines.is_empty(), "it has no variants");
        assert_eq!(three.target.format, Format::Rgba32Float);
        assert!(three.target.reason.contains("light_groups"));
        assert_eq!(groups(&trace(&three)), Some(3));
        assert_eq!(colour(&trace(&three)), Access::ComputeStorageReadWrite);
        // Hybrid keeps its kernel and float target; the trace pass reads what it adds to.
        let hybrid = with(Mode::Hybrid, Some(5)).unwrap();
        assert_eq!(trace(&hybrid).pipeline, "trace/hybrid.comp");
        assert_eq!(groups(&trace(&hybrid)), Some(5));
        assert_eq!(colour(&trace(&hybrid)), Access::ComputeStorageReadWrite);
        // Without groups too, in either shading: its SPIR-V reads the target (colour_before.glsl)
        // whatever a specialisation constant leaves of the reads, and synchronisation validation
        // checks the barrier before it against the SPIR-V's accesses.
        for shading in [Shading::Pixel, Shading::Vertex] {
            let mut s = s.clone();
            s.render.mode = Mode::Hybrid;
            s.render.shading = shading;
            let options = PlanOptions {
                output: FrameOutput::Png,
                ..Default::default()
            };
            let plan = plan_with(&s, &caps, &world, options).unwrap();
            assert_eq!(groups(&trace(&plan)), None, "{shading:?}");
            assert_eq!(
                colour(&trace(&plan)),
                Access::ComputeStorageReadWrite,
                "{shading:?}"
            );
        }
        // At most one light a group; none is an error.
        let six = with(Mode::Raytrace, Some(6)).unwrap();
        assert_eq!(groups(&trace(&six)), Some(5));
        let err = with(Mode::Raytrace, Some(0)).unwrap_err().to_string();
        assert!(err.contains("light_groups = 0"), "{err}");
    }

    /// Eight pixels a lane for raytrace mode's small trees, four for hybrid mode and deep glass,
    /// one for many shadowed lights (lavapipe's loop limit).
    #[test]
    fn items_per_lane_follow_the_mode_the_trees_and_the_shadowed_lights() {
        let with = |mode: &str, lights: usize, shadows: bool, glass: bool, depth: u32| {
            let mut text = format!(
                "[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n[render]\nmode = \"{mode}\"\n\
                 shadows = {shadows}\nmax_depth = {depth}\n[[material]]\nname = \"m\"\n\
                 transparent = {glass}\nior = 1.5\n"
            );
            for i in 0..lights {
                text += &format!("[[light]]\ntype = \"point\"\nposition = [{i}, 1, 1]\n");
            }
            text += "[[object]]\nsphere = { center = [0, 0, 0], radius = 1 }\nmaterial = \"m\"\n";
            trace_items_per_lane(&scene(&text))
        };
        let half = MANY_SHADOWED_LIGHTS / 2;
        assert_eq!(
            with("raytrace", half, true, true, 6),
            RAYTRACE_ITEMS_PER_LANE
        );
        assert_eq!(
            with("raytrace", 1, true, false, 64),
            RAYTRACE_ITEMS_PER_LANE
        );
        assert_eq!(with("raytrace", 1, true, true, 7), TRACE_ITEMS_PER_LANE);
        assert_eq!(
            with("raytrace", half + 1, true, false, 4),
            TRACE_ITEMS_PER_LANE
        );
        assert_eq!(
            with("raytrace", half + 1, false, false, 4),
            RAYTRACE_ITEMS_PER_LANE
        );
        assert_eq!(with("hybrid", 1, true, false, 4), TRACE_ITEMS_PER_LANE);
        assert_eq!(
            with("hybrid", MANY_SHADOWED_LIGHTS, true, false, 4),
            TRACE_ITEMS_PER_LANE
        );
        assert_eq!(
            with("raytrace", MANY_SHADOWED_LIGHTS + 1, true, false, 4),
            1
        );
        assert_eq!(with("hybrid", MANY_SHADOWED_LIGHTS + 1, true, false, 4), 1);
        assert_eq!(
            with("hybrid", MANY_SHADOWED_LIGHTS + 1, false, false, 4),
            TRACE_ITEMS_PER_LANE
        );
    }

    #[test]
    fn raster_draws_are_one_run_per_material_in_mesh_order() {
        // Materials interleaved as an OBJ's `usemtl` groups leave them; scene materials 0..3
        // map to GPU materials 2, 0, 1, and GPU material 1 has GPU material 0 as its back.
        let world = WorldMesh {
            triangles: (0..6).map(|t| [t, t + 1, t + 2]).collect(),
            triangle_material: vec![0, 1, 0, 2, 1, 0],
            ..WorldMesh::default()
        };
        let gpu_index = [2, 0, 1];
        let mut materials = vec![GpuMaterial::default(); 3];
        for (g, m) in materials.iter_mut().enumerate() {
            m.back.x = g as u32;
        }
        materials[1].back.x = 0;
        let (indices, draws) = raster_draws(&world, &gpu_index, &materials, &[], glam::DVec3::ZERO);
        let draw = |first_index, index_count, material, back| Draw {
            first_index,
            index_count,
            material,
            back,
            cull_back: false,
        };
        assert_eq!(
            draws,
            [draw(0, 6, 0, 0), draw(6, 3, 1, 0), draw(9, 9, 2, 2)],
            "one draw per GPU material, ascending, each carrying its back material"
        );
        // Every triangle once, each material's in the mesh's order.
        let triangles: Vec<u32> = indices.chunks(3).map(|t| t[0]).collect();
        assert_eq!(triangles, [1, 4, 3, 0, 2, 5]);

        // Triangles 0, 2 and 4 of object 1, culled: each material's culled triangles make a
        // draw of their own after its others.
        let world = WorldMesh {
            object: vec![1, 0, 1, 0, 1, 0],
            ..world
        };
        // No positions: nothing is left out of the index buffer.
        let (indices, draws) =
            raster_draws(&world, &gpu_index, &materials, &[1], glam::DVec3::ZERO);
        let culled = |d: Draw| Draw {
            cull_back: true,
            ..d
        };
        assert_eq!(
            draws,
            [
                draw(0, 3, 0, 0),
                culled(draw(3, 3, 0, 0)),
                draw(6, 3, 1, 0),
                draw(9, 3, 2, 2),
                culled(draw(12, 6, 2, 2)),
            ]
        );
        let triangles: Vec<u32> = indices.chunks(3).map(|t| t[0]).collect();
        assert_eq!(triangles, [1, 4, 3, 5, 0, 2]);
    }

    #[test]
    fn back_faces_beyond_doubt_leave_the_index_buffer_and_no_front_face_does() {
        let scene = scene(
            r#"
            [camera]
            eye = [0, 0, 10]
            target = [0, 0, 0]
            [[object]]
            sphere = { center = [0, 0, 0], radius = 1, segments = 48 }
            [[object]]
            plane = { center = [0, -1, 0], normal = [0, 1, 0], size = [4, 4] }
            "#,
        );
        let world = crate::scene::tessellate::build_world(&scene);
        let eye = scene.camera.eye;
        let plan = plan(&scene, &DeviceCaps::unlimited(), &world).unwrap();
        assert_eq!(plan.culled_objects, [0]);
        let drawn = drawn_triangles(&world, &plan.culled_objects, eye);
        assert_eq!(
            plan.raster_triangles,
            drawn.iter().filter(|&&d| d).count() as u64
        );
        let mut left_out = 0;
        for (t, triangle) in world.triangles.iter().enumerate() {
            let [a, b, c] = triangle.map(|i| world.positions[i as usize]);
            let normal = (b - a).cross(c - a);
            // Cosine of the angle between the face normal and the way to the eye.
            let facing = normal.dot(eye - a) / (normal.length() * (eye - a).length());
            if world.object[t] == 1 || facing >= 0.0 {
                assert!(
                    drawn[t],
                    "triangle {t}: a front face or the plane's, always drawn"
                );
            } else if facing < -1e-3 {
                assert!(!drawn[t], "triangle {t} faces away (cosine {facing})");
                left_out += 1;
            }
        }
        // A sphere seen from 10 radii away shows a little less than half of itself.
        let sphere = world.object.iter().filter(|&&o| o == 0).count();
        assert!(
            left_out > sphere / 2 && left_out < sphere * 6 / 10,
            "{left_out} of {sphere}"
        );
        assert!(plan
            .left_out
            .iter()
            .any(|l| l.reason.contains(&format!("{left_out} of the world's"))));
        let indices = plan.buffer(ResourceId::Indices).unwrap().bytes_each;
        assert_eq!(indices, plan.raster_triangles * 12);
    }

    #[test]
    fn only_spheres_wholly_beyond_the_near_plane_lose_their_back_faces() {
        let at = |eye: &str, near: f64| {
            let scene = scene(&format!(
                r#"
                [camera]
                eye = {eye}
                target = [0, 0, 0]
                near = {near}
                [[object]]
                sphere = {{ center = [0, 0, 0], radius = 1 }}
                [[object]]
                sphere = {{ center = [0, 0, 0], radius = 1 }}
                translate = [3, 0, 0]
                scale = [-1, 2, 0.5]
                [[object]]
                plane = {{ center = [0, -1, 0], normal = [0, 1, 0], size = [4, 4] }}
                [[object]]
                sphere = {{ center = [0, 0, -30], radius = 1 }}
                "#
            ));
            let world = crate::scene::tessellate::build_world(&scene);
            let plan = plan(&scene, &DeviceCaps::unlimited(), &world).unwrap();
            assert_eq!(
                plan.left_out
                    .iter()
                    .any(|l| l.what.starts_with("back faces")),
                !plan.culled_objects.is_empty()
            );
            plan.culled_objects
        };
        // The plane never; a sphere behind the camera neither (its depths are negative).
        assert_eq!(at("[0, 0, 10]", 0.1), [0, 1, 3]);
        assert_eq!(at("[0, 0, -20]", 0.1), [0, 1]);
        // The eye inside sphere 0 (and the near plane through sphere 1 beside it); then the
        // near plane through sphere 0 only (sphere 1's nearest depth is 9.5).
        assert_eq!(at("[0, 0, 0.5]", 0.1), [3]);
        assert_eq!(at("[0, 0, 10]", 9.2), [1, 3]);
        // Within the margin of the near plane: kept.
        assert_eq!(at("[0, 0, 10]", 8.999), [1, 3]);
        assert_eq!(at("[0, 0, 10]", 8.98), [0, 1, 3]);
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

    /// A list's eye-free words and headers are the trace kernels' LIST_FIXED_* and LIST_HEADER_*
    /// constants, word for word the records'; a tree has none.
    #[test]
    fn a_lists_eye_free_words_become_specialisation_constants() {
        let with = |spheres: usize| {
            let mut text = String::from(
                "[camera]\neye = [0, 0, 30]\ntarget = [0, 0, 0]\n[render]\nmode = \"raytrace\"\n\
                 [[material]]\nname = \"m\"\nreflectance = [0.5, 0.5, 0.5]\n\
                 [[object]]\nplane = { size = [4, 4] }\nmaterial = \"m\"\n",
            );
            for k in 0..spheres {
                text += &format!(
                    "[[object]]\nsphere = {{ center = [{k}, 1, 0], radius = 0.4 }}\nmaterial = \"m\"\n"
                );
            }
            let s = scene(&text);
            let world = crate::scene::tessellate::build_world(&s);
            let options = PlanOptions::default();
            let bvh = traced_bvh(&s, &world, options).unwrap().unwrap();
            let p = plan_with(&s, &DeviceCaps::unlimited(), &world, options).unwrap();
            (bvh, p.passes[0].specialisation.clone())
        };
        let (bvh, spec) = with(2);
        assert_eq!(bvh.list, Some([0, 2, 1]));
        let value = |name: &str| {
            spec.iter()
                .find(|c| c.name == name)
                .map(|c| (c.id, c.value))
        };
        for (i, p) in bvh.primitives.iter().enumerate() {
            let words = crate::bvh::list_eye_free_words(p);
            assert_eq!(words.len(), 9);
            for (k, w) in words.iter().enumerate() {
                let id = spec_id::LIST_FIXED_0_0 + (16 * i + k) as u32;
                assert_eq!(
                    value(&format!("LIST_FIXED_{i}_{k}")),
                    Some((id, w.to_bits()))
                );
            }
            let id = spec_id::LIST_HEADER_0 + 16 * i as u32;
            assert_eq!(value(&format!("LIST_HEADER_{i}")), Some((id, p.header())));
        }
        assert!(value("LIST_HEADER_3").is_none());
        let (bvh, spec) = with(crate::bvh::LIST_LIMIT);
        assert_eq!(bvh.list, None);
        assert!(!spec.iter().any(|c| c.name.starts_with("LIST_")
            && !matches!(
                c.name.as_str(),
                "LIST_TRIANGLES" | "LIST_SPHERES" | "LIST_RECTANGLES" | "LIST_BESIDE_TREE"
            )));
    }

    /// The trace kernels take up to MATERIAL_CONSTANT_LIMIT materials as specialisation
    /// constants, word for word what the material buffer holds; more materials (or
    /// `--no-plan`) stay in the buffer.
    #[test]
    fn few_materials_become_specialisation_constants() {
        let traced = |materials: usize, spheres: usize, keep: bool| {
            let mut text = String::from(
                "[camera]\neye = [0, 0, 30]\ntarget = [0, 0, 0]\n[render]\nmode = \"raytrace\"\n\
                 [[light]]\ntype = \"point\"\nposition = [1, 1, 1]\n",
            );
            for m in 0..materials {
                text +=
                    &format!("[[material]]\nname = \"m{m}\"\nreflectance = [0.{m}, 0.5, 0.5]\n");
            }
            for k in 0..spheres {
                let m = k % materials;
                text += &format!(
                    "[[object]]\nsphere = {{ center = [{k}, 0, 0], radius = 0.4 }}\nmaterial = \"m{m}\"\n"
                );
            }
            let s = scene(&text);
            let world = crate::scene::tessellate::build_world(&s);
            let options = PlanOptions {
                keep_everything: keep,
                ..Default::default()
            };
            let p = plan_with(&s, &DeviceCaps::unlimited(), &world, options).unwrap();
            let spec = p.passes[0].specialisation.clone();
            let text = p.describe();
            (s, p.materials, spec, text)
        };
        let value = |spec: &[SpecConstant], name: &str| {
            spec.iter()
                .find(|c| c.name == name)
                .map(|c| (c.id, c.value))
        };
        // Three materials: every one of their 40 words.
        let (s, materials, spec, text) = traced(3, 3, false);
        assert_eq!(value(&spec, "MATERIAL_CONSTANTS").unwrap().1, 3);
        let gpu_index = gpu_material_index(s.materials.len(), &materials);
        let gpu = crate::renderer::gpu_materials(&s, &materials, &gpu_index);
        for (m, g) in gpu.iter().enumerate() {
            let words: &[u32] = bytemuck::cast_slice(std::slice::from_ref(g));
            for (k, &w) in words.iter().enumerate() {
                let name = format!("MATERIAL_{m}_{}_{}", k / 4, ["X", "Y", "Z", "W"][k % 4]);
                let want = spec_id::MATERIAL_0_0_X + (40 * m + k) as u32;
                assert_eq!(value(&spec, &name), Some((want, w)), "{name}");
            }
        }
        assert!(value(&spec, "MATERIAL_3_0_X").is_none());
        // The text report counts their words rather than listing them.
        assert!(text.contains("MATERIAL_CONSTANTS=3,"), "{text}");
        assert!(
            text.contains("materials: 120 words, list records: 30 words]"),
            "{text}"
        );
        assert!(!text.contains("MATERIAL_0_0_X"), "{text}");
        // More materials than the limit; at the limit; with --no-plan.
        let limit = MATERIAL_CONSTANT_LIMIT;
        let (_, _, spec, _) = traced(limit + 1, limit + 1, false);
        assert_eq!(value(&spec, "MATERIAL_CONSTANTS").unwrap().1, 0);
        assert!(!spec.iter().any(|c| c.name.starts_with("MATERIAL_0_")));
        let (_, _, spec, _) = traced(limit, limit, false);
        assert_eq!(value(&spec, "MATERIAL_CONSTANTS").unwrap().1, limit as u32);
        let (_, _, spec, _) = traced(3, 3, true);
        assert_eq!(value(&spec, "MATERIAL_CONSTANTS").unwrap().1, 0);
    }

    #[test]
    fn grey_weights_only_where_every_traced_factor_is_grey() {
        let grey = |material: &str, keep: bool| {
            let s = scene(&format!(
                "[camera]\neye = [0, 0, 30]\ntarget = [0, 0, 0]\n[render]\nmode = \"raytrace\"\n\
                 [[light]]\ntype = \"point\"\nposition = [1, 1, 1]\n\
                 [[material]]\nname = \"grey\"\nreflectance = [0.8, 0.8, 0.8]\n\
                 [[material]]\nname = \"other\"\n{material}\n\
                 [[object]]\nsphere = {{ center = [0, 0, 0], radius = 1 }}\nmaterial = \"grey\"\n\
                 [[object]]\nsphere = {{ center = [3, 0, 0], radius = 1 }}\nmaterial = \"other\"\n"
            ));
            let world = crate::scene::tessellate::build_world(&s);
            let options = PlanOptions {
                keep_everything: keep,
                ..Default::default()
            };
            let p = plan_with(&s, &DeviceCaps::unlimited(), &world, options).unwrap();
            let c = p.passes[0]
                .specialisation
                .iter()
                .find(|c| c.name == "GREY_WEIGHTS");
            c.unwrap().value == 1
        };
        assert!(
            grey("diffuse = [0.9, 0.1, 0.1]", false),
            "untraced colours do not count"
        );
        assert!(grey("ior = 1.5\ntransparent = true", false));
        assert!(grey(
            "ior = [1.5, 1.5, 1.5]\nkappa = [2, 2, 2]\nfresnel = \"exact\"",
            false
        ));
        assert!(
            !grey("ior = 1.5\ntransparent = true", true),
            "--no-plan keeps three"
        );
        for material in [
            "reflectance = [0.8, 0.8, 0.7]",
            "ior = [0.17, 0.35, 1.5]",
            "ior = 1.5\nkappa = [3.1, 2.7, 1.9]",
            "ior = 1.5\ntransparent = true\ntransmittance = [1, 1, 0.9]",
        ] {
            assert!(!grey(material, false), "{material}");
        }
    }

    #[test]
    fn a_raster_scene_leaves_out_the_tracer_dark_lights_and_unused_materials() {
        let s = scene(SCENE);
        let world = crate::scene::tessellate::build_world(&s);
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        let names: Vec<&str> = p.passes.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["raster", "readback"]);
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
    fn the_raster_pass_reads_materials_from_a_uniform_buffer_where_they_fit() {
        let mut s = scene(SCENE);
        // Pixel shading reads them as texels, whatever their number.
        let world = crate::scene::tessellate::build_world(&s);
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        let materials = p.buffers.iter().find(|b| b.id == ResourceId::Materials);
        assert_eq!(
            materials.unwrap().accesses,
            vec![Access::TransferWrite, Access::GraphicsTexelRead]
        );
        assert!(!p.passes[0]
            .specialisation
            .iter()
            .any(|c| c.name == "MATERIALS_UNIFORM"));
        // Vertex shading reads them from a uniform block where they fit.
        s.render.shading = Shading::Vertex;
        let world = crate::scene::tessellate::build_world(&s);
        let read = |caps: &DeviceCaps| {
            let p = plan(&s, caps, &world).unwrap();
            let pass = &p.passes[0];
            let value = |name: &str| {
                let c = pass.specialisation.iter().find(|c| c.name == name).unwrap();
                c.value
            };
            let materials = p.buffers.iter().find(|b| b.id == ResourceId::Materials);
            let accesses = materials.unwrap().accesses.clone();
            (
                p.materials.len() as u32,
                value("MATERIALS_UNIFORM"),
                value("MATERIAL_CAPACITY"),
                accesses,
            )
        };
        let (n, uniform, capacity, accesses) = read(&DeviceCaps::unlimited());
        assert_eq!((uniform, capacity), (1, n));
        // Bound as both (the shaders read one).
        assert!(accesses.contains(&Access::GraphicsUniformRead));
        assert!(accesses.contains(&Access::GraphicsStorageRead));
        // One byte short of them all: from the storage buffer, and the plan still holds (the
        // lights, a uniform buffer of their own, still fit).
        let mut caps = DeviceCaps::unlimited();
        caps.max_uniform_buffer_range = n as u64 * std::mem::size_of::<GpuMaterial>() as u64 - 1;
        let (_, uniform, capacity, _) = read(&caps);
        assert_eq!((uniform, capacity), (0, 1));
    }

    #[test]
    fn lights_are_grouped_by_kind_and_counted_for_the_shaders() {
        let mut s = scene(SCENE);
        let mut light = |kind: LightKind| {
            let mut l = s.lights[0].clone();
            l.kind = kind;
            s.lights.push(l);
        };
        light(LightKind::Directional);
        light(LightKind::Spot);
        light(LightKind::Point);
        light(LightKind::Directional);
        // Scene lights: 0 point, 1 dark spot (dropped), 2 directional, 3 spot, 4 point,
        // 5 directional.
        let world = crate::scene::tessellate::build_world(&s);
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        assert_eq!(p.lights, vec![2, 5, 0, 4, 3]);
        let spec: std::collections::HashMap<_, _> = p.passes[0]
            .specialisation
            .iter()
            .map(|c| (c.name.as_str(), (c.id, c.value)))
            .collect();
        assert_eq!(spec["LIGHT_COUNT"], (spec_id::LIGHT_COUNT, 5));
        assert_eq!(spec["DIRECTIONAL_COUNT"], (spec_id::DIRECTIONAL_COUNT, 2));
        assert_eq!(spec["POINT_COUNT"], (spec_id::POINT_COUNT, 2));
        assert_eq!(spec["SPOT_COUNT"], (spec_id::SPOT_COUNT, 1));
        // Pixel shading reads them as texels: no uniform block to size.
        assert!(!spec.contains_key("LIGHT_CAPACITY"));
        // With vertex shading the lights are a uniform buffer: the device's range bounds their
        // number, and LIGHT_CAPACITY sizes the block. Pixel shading's texels are not bounded
        // by it.
        let light_bytes = std::mem::size_of::<GpuLight>() as u64;
        let mut caps = DeviceCaps::unlimited();
        caps.max_uniform_buffer_range = 4 * light_bytes;
        assert_eq!(s.render.shading, Shading::Pixel);
        let pixel = plan(&s, &caps, &world).unwrap();
        let lights_use = |p: &Plan| {
            p.passes[0]
                .uses
                .iter()
                .filter(|u| u.resource == ResourceId::Lights)
                .map(|u| u.access)
                .collect::<Vec<_>>()
        };
        assert_eq!(lights_use(&pixel), vec![Access::GraphicsTexelRead]);
        s.render.shading = Shading::Vertex;
        let err = plan(&s, &caps, &world).unwrap_err();
        assert_eq!(err.exit_code(), 2);
        assert!(err.to_string().contains("5 lights"), "{err}");
        caps.max_uniform_buffer_range = 5 * light_bytes;
        let vertex = plan(&s, &caps, &world).unwrap();
        assert_eq!(lights_use(&vertex), vec![Access::GraphicsUniformRead]);
        let capacity = vertex.passes[0]
            .specialisation
            .iter()
            .find(|c| c.name == "LIGHT_CAPACITY")
            .map(|c| c.value);
        assert_eq!(capacity, Some(5));
        s.render.shading = Shading::Pixel;
        // The trace kernel reads them from the uniform buffer where they fit, else from the
        // storage buffer, with no limit but its range.
        s.render.mode = Mode::Raytrace;
        let trace_spec = |caps: &DeviceCaps| {
            let p = plan(&s, caps, &world).unwrap();
            let spec = &p.passes[0].specialisation;
            let value = |name: &str| spec.iter().find(|c| c.name == name).unwrap().value;
            (value("LIGHTS_UNIFORM"), value("LIGHT_CAPACITY"))
        };
        assert_eq!(trace_spec(&caps), (1, 5));
        caps.max_uniform_buffer_range = 4 * light_bytes;
        assert_eq!(trace_spec(&caps), (0, 1));
    }

    #[test]
    fn vertex_shading_gets_its_own_shaders() {
        let mut s = scene(SCENE);
        let world = crate::scene::tessellate::build_world(&s);
        s.render.shading = Shading::Pixel;
        let pixel = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        s.render.shading = Shading::Vertex;
        let vertex = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        assert_eq!(pixel.passes[0].pipeline, RASTER_PIXEL_SHADING);
        assert_eq!(vertex.passes[0].pipeline, RASTER_VERTEX_SHADING);
    }

    /// In raytrace mode a mesh's floor goes in a list beside the tree of its triangles: the
    /// tree's kinds are the triangles alone, and the kernel tests the floor from its constants.
    /// Hybrid mode does too up to its own limit (HYBRID_BESIDE_LIMIT), and `--no-plan` keeps the
    /// rectangles in the tree as triangle pairs.
    #[test]
    fn a_floor_beside_a_mesh_is_a_list_beside_the_tree() {
        let planned_with = |mode: Mode, keep: bool, planes: usize| {
            let plane = "[[object]]\nplane = { normal = [0, 1, 0], size = [9, 9] }\n\
                         material = \"m\"\n";
            let mut s = scene(&format!(
                "[camera]\neye = [0, 2, 6]\ntarget = [0, 0, 0]\n[[material]]\nname = \"m\"\n\
                 reflectance = [0.5, 0.5, 0.5]\n{}",
                plane.repeat(planes)
            ));
            s.render.mode = mode;
            s.objects.push(crate::scene::Object::mesh(
                crate::scene::tessellate::sphere(glam::DVec3::Y, 1.0, 12),
            ));
            let world = crate::scene::tessellate::build_world(&s);
            let options = PlanOptions {
                keep_everything: keep,
                ..Default::default()
            };
            plan_with(&s, &DeviceCaps::unlimited(), &world, options).unwrap()
        };
        let planned = |mode: Mode, keep: bool| planned_with(mode, keep, 1);
        let p = planned(Mode::Raytrace, false);
        let bvh = p.bvh.as_ref().unwrap();
        assert_eq!((bvh.list, bvh.beside), (None, Some([0, 0, 1])));
        let value = |name: &str| {
            p.passes[0]
                .specialisation
                .iter()
                .find(|c| c.name == name)
                .map(|c| c.value)
        };
        for (name, want) in [
            ("HAS_TRIANGLES", 1),
            ("HAS_RECTANGLES", 0),
            ("LIST_RECTANGLES", 1),
            ("LIST_BESIDE_TREE", 1),
        ] {
            assert_eq!(value(name), Some(want), "{name}");
        }
        assert_eq!(value("LIST_HEADER_0"), Some(bvh.primitives[0].header()));
        assert!(p.describe().contains("1 record(s) in a list beside it"));
        let beside = |mode: Mode, keep: bool, planes: usize| {
            planned_with(mode, keep, planes)
                .bvh
                .as_ref()
                .unwrap()
                .beside
        };
        let over = HYBRID_BESIDE_LIMIT + 1;
        let count = |n: usize| Some([0, 0, n as u32]);
        assert_eq!(beside(Mode::Hybrid, false, 1), count(1));
        assert_eq!(
            beside(Mode::Hybrid, false, HYBRID_BESIDE_LIMIT),
            count(HYBRID_BESIDE_LIMIT)
        );
        assert_eq!(beside(Mode::Hybrid, false, over), None);
        assert_eq!(beside(Mode::Raytrace, false, over), count(over));
        assert_eq!(
            beside(Mode::Raytrace, false, crate::bvh::BESIDE_LIMIT + 1),
            None
        );
        assert_eq!(beside(Mode::Raytrace, true, 1), None);
        assert_eq!(beside(Mode::Hybrid, true, 1), None);
    }

    #[test]
    fn trace_constants_keep_only_the_primitive_kinds_present() {
        let kinds = |mode: &str, objects: &str| {
            let s = scene(&format!(
                "[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n[render]\nmode = \"{mode}\"\n\
                 [[material]]\nname = \"m\"\n\
                 reflectance = [0.5, 0.5, 0.5]\n{objects}"
            ));
            let world = crate::scene::tessellate::build_world(&s);
            let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
            let trace = p.passes.iter().find(|p| p.name == "trace").unwrap();
            let value = |name: &str| {
                trace
                    .specialisation
                    .iter()
                    .find(|c| c.name == name)
                    .unwrap()
                    .value
            };
            [
                value("HAS_TRIANGLES"),
                value("HAS_SPHERES"),
                value("HAS_RECTANGLES"),
            ]
        };
        let sphere = "[[object]]\nsphere = { radius = 1 }\nmaterial = \"m\"\n";
        let plane = "[[object]]\nplane = { normal = [0, 1, 0], size = [4, 4] }\n";
        assert_eq!(kinds("raytrace", sphere), [0, 1, 0]);
        assert_eq!(kinds("raytrace", &format!("{sphere}{plane}")), [0, 1, 1]);
        // Hybrid traces the raster pass's tessellated sphere.
        assert_eq!(kinds("hybrid", sphere), [1, 0, 0]);
        // An empty scene tests nothing.
        assert_eq!(kinds("raytrace", ""), [0, 0, 0]);
    }

    #[test]
    fn hybrid_plans_the_gbuffer_only_its_trace_pass_reads() {
        let mut s = scene(SCENE);
        s.render.mode = Mode::Hybrid;
        s.materials[0].reflectance = Some(glam::DVec3::splat(0.5));
        let world = crate::scene::tessellate::build_world(&s);
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        let names: Vec<&str> = p.passes.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["gbuffer", "trace", "readback"]);
        assert_eq!(p.mode, "hybrid");
        let images: Vec<ResourceId> = p.images.iter().map(|i| i.id).collect();
        assert!(images.contains(&ResourceId::GBufferHit));
        assert!(images.contains(&ResourceId::GBufferNormals));
        assert!(p.buffer(ResourceId::BvhNodes).is_some());
        assert!(
            p.buffer(ResourceId::TraceCamera).is_none(),
            "no primary rays"
        );
        // Every G-buffer image the G-buffer pass writes, the trace pass reads.
        for i in p.images.iter().filter(|i| i.format != Format::D32Float) {
            assert!(
                i.accesses.iter().any(|a| matches!(
                    a,
                    Access::ComputeStorageRead
                        | Access::ComputeStorageWrite
                        | Access::ComputeStorageReadWrite
                )),
                "{} is not read by the trace pass",
                i.name
            );
        }
        // Pixel shading: the raster pass writes no colour; nothing refracts, no exact Fresnel, no
        // shadows: all specialised away and listed.
        let colour = p
            .images
            .iter()
            .find(|i| i.id == ResourceId::Colour)
            .unwrap();
        assert!(!colour.accesses.contains(&Access::ColourAttachmentWrite));
        let spec: std::collections::HashMap<_, _> = p.passes[1]
            .specialisation
            .iter()
            .map(|c| (c.name.as_str(), c.value))
            .collect();
        assert_eq!(spec["HAS_REFRACTION"], 0);
        assert_eq!(spec["HAS_EXACT_FRESNEL"], 0);
        assert_eq!(spec["SHADOWS"], 0);
        assert_eq!(spec["LIGHT_COUNT"], 1, "the dark light stays dropped");
        let left: Vec<&str> = p.left_out.iter().map(|l| l.what.as_str()).collect();
        for what in [
            "refraction code",
            "exact-Fresnel code",
            "shadow rays",
            "light[1]",
        ] {
            assert!(left.contains(&what), "{what} not in {left:?}");
        }
        // Vertex shading: the Gouraud colour goes through the colour target.
        s.render.shading = Shading::Vertex;
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        let colour = p
            .images
            .iter()
            .find(|i| i.id == ResourceId::Colour)
            .unwrap();
        assert!(colour.accesses.contains(&Access::ColourAttachmentWrite));
        assert!(colour.accesses.contains(&Access::ComputeStorageReadWrite));
    }

    #[test]
    fn the_colour_target_is_8bit_only_for_8bit_outputs_that_average_nothing_on_the_host() {
        use crate::scene::Encoding;
        let mut s = scene(SCENE);
        let world = crate::scene::tessellate::build_world(&s);
        let lavapipe = DeviceCaps {
            sample_counts: vec![1, 4],
            ..DeviceCaps::unlimited()
        };
        let with = |s: &Scene, output| {
            let options = PlanOptions {
                output,
                ..Default::default()
            };
            plan_with(s, &lavapipe, &world, options).unwrap()
        };
        let colour = |p: &Plan| {
            p.images
                .iter()
                .find(|i| i.id == ResourceId::Colour)
                .unwrap()
                .format
        };
        let readback = |p: &Plan| p.buffer(ResourceId::Readback).unwrap().bytes_each;
        // The library's default keeps floats.
        let p = plan(&s, &lavapipe, &world).unwrap();
        assert_eq!(
            (p.target.format, colour(&p)),
            (Format::Rgba32Float, Format::Rgba32Float)
        );
        assert_eq!(p.target.readback, "float");
        let float_bytes = readback(&p);
        for (encoding, format) in [
            (Encoding::Linear, Format::Rgba8Unorm),
            (Encoding::Srgb, Format::Rgba8Srgb),
        ] {
            s.output.encoding = encoding;
            for output in [FrameOutput::Png, FrameOutput::Gif] {
                let p = with(&s, output);
                assert_eq!(
                    (p.target.format, colour(&p)),
                    (format, format),
                    "{output:?}"
                );
                assert_eq!(p.target.readback, "rgb8");
                // 4 bytes a texel, rows still 256-byte aligned: about a quarter of the float
                // readback (800 texels a row pad to 832).
                assert_eq!(readback(&p), 832 * 600 * 4);
                assert_eq!(float_bytes, 800 * 600 * 16);
            }
        }
        // 4x MSAA resolves in hardware: the resolve image is 8-bit too.
        s.output.samples = 4;
        let p = with(&s, FrameOutput::Png);
        let resolve = p
            .images
            .iter()
            .find(|i| i.id == ResourceId::Resolve)
            .unwrap();
        assert_eq!(resolve.format, Format::Rgba8Srgb);
        assert!(
            p.target.reason.contains("4x MSAA resolve"),
            "{}",
            p.target.reason
        );
        // Two 1x renders averaged on the host keep floats.
        s.output.samples = 2;
        let p = with(&s, FrameOutput::Png);
        assert_eq!(p.target.format, Format::Rgba32Float);
        assert!(p.target.reason.contains("jittered"), "{}", p.target.reason);
        s.output.samples = 1;
        let p = with(&s, FrameOutput::Exr);
        assert_eq!(p.target.format, Format::Rgba32Float);
        // Traced modes write the target from the compute pass.
        s.render.mode = Mode::Hybrid;
        let p = with(&s, FrameOutput::Png);
        assert_eq!(colour(&p), Format::Rgba32Float);
        assert!(p.target.reason.contains("hybrid"), "{}", p.target.reason);
        assert!(p.describe().contains("colour target: Rgba32Float"));
    }

    #[test]
    fn a_raster_scene_plans_no_trace_pass_bvh_or_gbuffer() {
        let s = scene(SCENE);
        let world = crate::scene::tessellate::build_world(&s);
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        let json = serde_json::to_string(&p).unwrap();
        for absent in [
            "\"trace\"",
            "bvh_nodes",
            "g_buffer",
            "ray_counts",
            "trace_work",
        ] {
            assert!(!json.contains(absent), "{absent} in {json}");
        }
    }

    /// A scene of a few primitives gets the kernel compiled without the tree walk; a tree, or
    /// `--no-plan` (which builds a tree for every scene), the kernel with it. Either way the
    /// kernel's variant leaves out what the scene lacks (one sphere: triangles and exact
    /// Fresnel), but for `--no-plan`, which keeps everything.
    #[test]
    fn a_list_scene_gets_the_trace_kernel_without_the_tree_walk() {
        let mut s = scene(SCENE);
        s.render.mode = Mode::Raytrace;
        let world = crate::scene::tessellate::build_world(&s);
        let planned = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        assert!(planned.bvh.as_ref().unwrap().list.is_some());
        assert_eq!(planned.passes[0].pipeline, "trace/trace_list.comp");
        assert_eq!(
            planned.passes[0].defines,
            ["LAMPA_WITHOUT_TRIANGLES", "LAMPA_WITHOUT_EXACT_FRESNEL"]
        );
        assert!(planned.describe().contains(
            "trace/trace_list.comp -DLAMPA_WITHOUT_TRIANGLES -DLAMPA_WITHOUT_EXACT_FRESNEL"
        ));
        let options = PlanOptions {
            keep_everything: true,
            ..Default::default()
        };
        let kept = plan_with(&s, &DeviceCaps::unlimited(), &world, options).unwrap();
        assert!(kept.bvh.as_ref().unwrap().list.is_none());
        assert_eq!(kept.passes[0].pipeline, "trace/trace.comp");
        assert!(kept.passes[0].defines.is_empty());
    }

    #[test]
    fn raytrace_plans_the_trace_pass_and_its_bvh_and_no_raster_resources() {
        let mut s = scene(SCENE);
        s.render.mode = Mode::Raytrace;
        s.render.max_depth = 7;
        s.render.shadows = true;
        s.output.samples = 4;
        let world = crate::scene::tessellate::build_world(&s);
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        assert_eq!(p.mode, "raytrace");
        let names: Vec<&str> = p.passes.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["trace", "readback"]);
        // The kernel averages the samples itself: no MSAA, no jittered passes.
        assert_eq!((p.sampling.msaa, p.sampling.jitter_passes), (1, 1));
        let spec: std::collections::HashMap<_, _> = p.passes[0]
            .specialisation
            .iter()
            .map(|c| (c.name.as_str(), c.value))
            .collect();
        assert_eq!(spec["MAX_DEPTH"], 7);
        assert_eq!(spec["SHADOWS"], 1);
        assert_eq!(spec["SAMPLES"], 4);
        // The pass sizes its dispatch by it (src/passes/trace.rs): the kernel must get it.
        assert_eq!(spec["TRACE_ITEMS_PER_LANE"], trace_items_per_lane(&s));
        assert_eq!(
            f32::from_bits(spec["MIN_WEIGHT"]),
            s.render.min_weight as f32
        );
        let bvh = p.bvh.as_ref().expect("a BVH for the trace pass");
        let entries = crate::bvh::stack_entries(bvh.depth);
        assert!((entries..entries + 4).contains(&spec["BVH_STACK_SIZE"]));
        assert_eq!(spec["BVH_STACK_SIZE"] % 4, 0);
        assert_eq!(spec["BVH_SMALL"], 1, "{} nodes", bvh.nodes.len());
        let ids: Vec<ResourceId> = p.buffers.iter().map(|b| b.id).collect();
        for id in [
            ResourceId::BvhNodes,
            ResourceId::BvhPrimitives,
            ResourceId::BvhNormals,
            ResourceId::BvhRoot,
            ResourceId::TraceCamera,
            ResourceId::RayCounts,
        ] {
            assert!(ids.contains(&id), "{id:?}");
        }
        assert!(!ids.contains(&ResourceId::Vertices) && !ids.contains(&ResourceId::Indices));
        let nodes = p
            .buffers
            .iter()
            .find(|b| b.id == ResourceId::BvhNodes)
            .unwrap();
        assert_eq!(nodes.bytes, 80 * bvh.nodes.len() as u64);
        let images: Vec<ResourceId> = p.images.iter().map(|i| i.id).collect();
        assert_eq!(images, [ResourceId::Colour]);
        assert!(p.images[0].accesses.contains(&Access::ComputeStorageWrite));
        assert!(p.bvh_build_ms.is_some());
    }

    #[test]
    fn auto_picks_hybrid_for_a_mirror_and_raster_otherwise() {
        let mut s = scene(SCENE);
        s.materials[0].reflectance = Some(glam::DVec3::splat(0.5));
        let world = crate::scene::tessellate::build_world(&s);
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        assert_eq!(
            p.mode, "hybrid",
            "SPEC 4: auto is hybrid when anything is traced"
        );
        s.materials[0].reflectance = None;
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        assert_eq!((p.mode.as_str(), p.bvh.is_none()), ("raster", true));
        s.render.mode = Mode::Hybrid;
        let p = plan(&s, &DeviceCaps::unlimited(), &world).unwrap();
        assert_eq!(
            p.mode, "hybrid",
            "asked for, hybrid runs even with nothing to trace"
        );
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
