//! The renderer: uploads a planned scene once, then renders frames at any time `t`, writing only
//! the light buffer per frame. Frames are pipelined over two slots, so the readback and encoding
//! of frame k overlap the rendering of frame k + 1.

use crate::frame::Frame;
use crate::gpu::commands::Commands;
use crate::gpu::pipeline::SpecConstants;
use crate::gpu::timing::Timestamps;
use crate::gpu::types::{
    GpuFrame, GpuLight, GpuMaterial, GpuVertex, LIGHT_DIRECTIONAL, LIGHT_POINT, LIGHT_SPOT,
};
use crate::gpu::{readback, Buffer, Context, GpuError};
use crate::passes::raster::{RasterPass, Targets};
use crate::plan::{self, DeviceCaps, Plan};
use crate::reference::light::cos_cutoff;
use crate::scene::tessellate::{build_world, WorldMesh};
use crate::scene::{animation, camera, LightKind, Material, PosedLight, Scene};
use crate::Error;
use ash::vk;
use glam::{DVec3, Vec4};
use gpu_allocator::MemoryLocation;
use std::sync::Arc;

/// The device capabilities the planner needs, read off an open context.
pub fn device_caps(ctx: &Context) -> DeviceCaps {
    DeviceCaps {
        name: ctx.info.name.clone(),
        max_image_dimension: ctx.info.max_image_dimension_2d,
        sample_counts: ctx.info.max_color_samples.clone(),
        max_storage_buffer_range: u64::from(ctx.info.max_storage_buffer_range),
        max_uniform_buffer_range: u64::from(ctx.limits.max_uniform_buffer_range),
        device_memory_bytes: ctx.info.device_local_memory_bytes,
        max_allocation_bytes: ctx.info.max_allocation_bytes,
    }
}

/// Sub-pixel offsets of the jittered passes: the standard Vulkan sample positions for `passes`
/// samples, relative to the pixel centre, shrunk to the cell of one MSAA sample so the passes
/// interleave with the hardware pattern.
fn jitter_offsets(passes: u32, msaa: u32) -> Vec<(f64, f64)> {
    let standard: &[(f64, f64)] = match passes {
        2 => &[(0.75, 0.75), (0.25, 0.25)],
        4 => &[
            (0.375, 0.125),
            (0.875, 0.375),
            (0.125, 0.625),
            (0.625, 0.875),
        ],
        8 => &[
            (0.5625, 0.3125),
            (0.4375, 0.6875),
            (0.8125, 0.5625),
            (0.3125, 0.1875),
            (0.1875, 0.8125),
            (0.0625, 0.4375),
            (0.6875, 0.9375),
            (0.9375, 0.0625),
        ],
        _ => &[(0.5, 0.5)],
    };
    let cell = 1.0 / f64::from(msaa).sqrt();
    standard
        .iter()
        .map(|&(x, y)| ((x - 0.5) * cell, (y - 0.5) * cell))
        .collect()
}

struct Slot {
    lights: Buffer,
    readback: Buffer,
    /// The job (frame and jittered pass) in flight in this slot, if any.
    pending: Option<usize>,
}

/// What the GPU spent on one frame, from timestamp queries.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameTiming {
    /// The raster pass: target transitions, the draw and the MSAA resolve.
    pub raster_ms: f64,
    /// The copy of the finished image into the readback buffer.
    pub copy_ms: f64,
}

/// Timestamps per frame slot: before the raster pass, after it, after the readback copy.
const TIMESTAMPS: u32 = 3;

/// Field order is drop order: the command buffers (whose drop waits for the GPU) go first.
pub struct Renderer {
    commands: Commands,
    ctx: Arc<Context>,
    scene: Scene,
    plan: Plan,
    raster: RasterPass,
    targets: Targets,
    vertices: Buffer,
    indices: Buffer,
    index_count: u32,
    /// Read by the GPU only, through the descriptor sets; held so it lives as long as they do.
    _materials: Buffer,
    slots: Vec<Slot>,
    jitter: Vec<(f64, f64)>,
    timestamps: Timestamps,
    /// One entry per frame rendered (per jittered pass, for jittered anti-aliasing), in order.
    timings: Vec<FrameTiming>,
}

impl Renderer {
    /// Plans `scene` for the device and uploads everything a frame needs. Nothing else is created
    /// later: frames write only the light buffer.
    pub fn new(ctx: Arc<Context>, scene: Scene) -> Result<Renderer, Error> {
        let world = build_world(&scene);
        let plan = plan::plan(&scene, &device_caps(&ctx), &world)?;
        Renderer::with_plan(ctx, scene, plan, &world)
    }

    fn with_plan(
        ctx: Arc<Context>,
        scene: Scene,
        plan: Plan,
        world: &WorldMesh,
    ) -> Result<Renderer, Error> {
        let extent = vk::Extent2D {
            width: scene.output.width,
            height: scene.output.height,
        };
        let slot_count = plan::FRAME_SLOTS as usize;
        let spec = plan.passes[0]
            .specialisation
            .iter()
            .fold(SpecConstants::default(), |spec, c| {
                spec.u32(c.id, &c.name, c.value)
            });

        // Scene material index -> GPU material index, for the materials the plan uploads.
        let mut gpu_index = vec![0u32; scene.materials.len()];
        for (g, &m) in plan.materials.iter().enumerate() {
            gpu_index[m] = g as u32;
        }
        let (vertex_data, index_data) = gpu_geometry(world, scene.camera.eye, &gpu_index);
        let vertices = upload(
            &ctx,
            "vertices",
            bytemuck::cast_slice(&vertex_data),
            vk::BufferUsageFlags::VERTEX_BUFFER,
        )?;
        let indices = upload(
            &ctx,
            "indices",
            bytemuck::cast_slice(&index_data),
            vk::BufferUsageFlags::INDEX_BUFFER,
        )?;
        let materials = upload(
            &ctx,
            "materials",
            bytemuck::cast_slice(&gpu_materials(&scene, &plan.materials, &gpu_index)),
            vk::BufferUsageFlags::STORAGE_BUFFER,
        )?;
        let light_bytes = plan.lights.len().max(1) as u64 * plan::LIGHT_BYTES;
        let slots = (0..slot_count)
            .map(|_| {
                Ok(Slot {
                    lights: Buffer::new(
                        &ctx,
                        "lights",
                        light_bytes,
                        crate::passes::raster::LIGHT_BUFFER_USAGE,
                        MemoryLocation::CpuToGpu,
                    )?,
                    readback: readback::buffer(&ctx, extent)?,
                    pending: None,
                })
            })
            .collect::<Result<Vec<_>, GpuError>>()?;
        let targets = Targets::new(&ctx, extent, plan.sampling.msaa)?;
        let vertex_shading = scene.render.shading == crate::scene::Shading::Vertex;
        let raster = RasterPass::new(&ctx, &spec, vertex_shading, plan.sampling.msaa, slot_count)?;
        for (i, slot) in slots.iter().enumerate() {
            raster.bind_buffers(i, &slot.lights, &materials);
        }
        let commands = Commands::new(&ctx, slot_count)?;
        let timestamps = Timestamps::new(&ctx, slot_count, TIMESTAMPS)?;
        let jitter = jitter_offsets(plan.sampling.jitter_passes, plan.sampling.msaa);
        Ok(Renderer {
            index_count: index_data.len() as u32,
            ctx,
            scene,
            plan,
            commands,
            raster,
            targets,
            vertices,
            indices,
            _materials: materials,
            slots,
            jitter,
            timestamps,
            timings: Vec::new(),
        })
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// GPU timings of every frame rendered so far (one per jittered pass when the plan averages
    /// several), oldest first. [`Renderer::take_timings`] empties the list.
    pub fn timings(&self) -> &[FrameTiming] {
        &self.timings
    }

    pub fn take_timings(&mut self) -> Vec<FrameTiming> {
        std::mem::take(&mut self.timings)
    }

    /// Renders the frame at time `t` (seconds) and reads it back.
    pub fn render(&mut self, t: f64) -> Result<Frame, Error> {
        let mut out = None;
        self.render_sequence(&[t], |_, frame| {
            out = Some(frame);
            Ok(())
        })?;
        Ok(out.expect("one frame was rendered"))
    }

    /// Renders a frame at each of `times`, handing each to `sink` in order. Frame k + 1 is
    /// recorded and submitted before frame k is read back and passed on, so the GPU works while
    /// the caller encodes.
    pub fn render_sequence(
        &mut self,
        times: &[f64],
        mut sink: impl FnMut(usize, Frame) -> Result<(), Error>,
    ) -> Result<(), Error> {
        let result = self.render_sequence_inner(times, &mut sink);
        if result.is_err() {
            // Leave no submission pending on resources the caller may drop.
            let _ = self.commands.drain();
            for slot in &mut self.slots {
                slot.pending = None;
            }
        }
        result
    }

    /// Every frame is one job per jittered pass (one job without jittering). Jobs go round the
    /// frame slots: job j + 1 is submitted before job j is read back, and a frame's passes are
    /// averaged as they arrive, so jittered anti-aliasing overlaps just as plain frames do.
    fn render_sequence_inner(
        &mut self,
        times: &[f64],
        sink: &mut impl FnMut(usize, Frame) -> Result<(), Error>,
    ) -> Result<(), Error> {
        let slots = self.slots.len();
        let passes = self.jitter.len();
        let jobs = times.len() * passes;
        let (width, height) = (self.scene.output.width, self.scene.output.height);
        let mut sum = Frame::new(width, height);
        let mut pass = Frame::new(width, height);
        // Reads back job `job` (in slot `job % slots`), adds it to the frame being averaged, and
        // hands the frame on after its last pass.
        let mut finish = |this: &mut Self, job: usize, sum: &mut Frame, pass: &mut Frame| {
            let target = if passes == 1 { &mut *sum } else { &mut *pass };
            this.collect(job % slots, target)?;
            if passes > 1 {
                if job % passes == 0 {
                    sum.pixels.copy_from_slice(&pass.pixels);
                } else {
                    sum.pixels
                        .iter_mut()
                        .zip(&pass.pixels)
                        .for_each(|(s, p)| *s += *p);
                }
            }
            if job % passes == passes - 1 {
                if passes > 1 {
                    let n = passes as f32;
                    sum.pixels.iter_mut().for_each(|s| *s /= n);
                }
                sink(
                    job / passes,
                    std::mem::replace(sum, Frame::new(width, height)),
                )?;
            }
            Ok::<(), Error>(())
        };
        for job in 0..jobs {
            let slot = job % slots;
            if let Some(previous) = self.slots[slot].pending {
                finish(self, previous, &mut sum, &mut pass)?;
            }
            self.submit(slot, times[job / passes], self.jitter[job % passes])?;
            self.slots[slot].pending = Some(job);
        }
        // The last jobs, in submission order.
        for job in jobs.saturating_sub(slots)..jobs {
            if self.slots[job % slots].pending == Some(job) {
                finish(self, job, &mut sum, &mut pass)?;
            }
        }
        Ok(())
    }

    /// Writes the lights at time `t` into slot `slot` and submits the frame.
    fn submit(&mut self, slot: usize, t: f64, jitter: (f64, f64)) -> Result<(), Error> {
        // Waiting for the slot's fence first: its light buffer may still be read by the GPU.
        let cmd = self.commands.begin(slot)?;
        let lights = gpu_lights(&self.scene, &self.plan.lights, t);
        self.slots[slot]
            .lights
            .write(0, bytemuck::cast_slice(&lights))?;
        let frame = gpu_frame(&self.scene, jitter);
        let bg = self.scene.output.background.as_vec3().to_array();
        self.timestamps.reset(cmd, slot);
        self.timestamps
            .write(cmd, slot, 0, vk::PipelineStageFlags2::TOP_OF_PIPE);
        self.raster.record(
            cmd,
            slot,
            &self.targets,
            &self.vertices,
            &self.indices,
            self.index_count,
            &frame,
            bg,
        );
        self.timestamps.write(
            cmd,
            slot,
            1,
            vk::PipelineStageFlags2::COLOR_ATTACHMENT_OUTPUT,
        );
        readback::record_copy(
            &self.ctx,
            cmd,
            self.targets.output(),
            &self.slots[slot].readback,
        );
        self.timestamps
            .write(cmd, slot, 2, vk::PipelineStageFlags2::COPY);
        self.commands.submit(slot)?;
        Ok(())
    }

    /// Waits for slot `slot` and reads its frame into `frame`.
    fn collect(&mut self, slot: usize, frame: &mut Frame) -> Result<(), Error> {
        self.commands.wait(slot, "a frame")?;
        self.slots[slot].pending = None;
        let t = self.timestamps.read_ms(slot)?;
        self.timings.push(FrameTiming {
            raster_ms: t[1] - t[0],
            copy_ms: t[2] - t[1],
        });
        let extent = self.targets.output().extent;
        readback::read_rgb(&self.slots[slot].readback, extent, &mut frame.pixels)?;
        Ok(())
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // Nothing may be freed while the GPU still uses it; the fields then drop themselves.
        let _ = self.commands.drain();
    }
}

/// Vertices relative to the camera eye, each carrying its material; a vertex shared by triangles
/// of different materials is duplicated so that each keeps its own.
fn gpu_geometry(world: &WorldMesh, eye: DVec3, gpu_index: &[u32]) -> (Vec<GpuVertex>, Vec<u32>) {
    let mut vertices: Vec<GpuVertex> = world
        .positions
        .iter()
        .zip(&world.normals)
        .map(|(p, n)| GpuVertex {
            position: (*p - eye).as_vec3().to_array(),
            normal: n.as_vec3().to_array(),
            material: 0,
        })
        .collect();
    let mut owner: Vec<Option<u32>> = vec![None; vertices.len()];
    let mut indices = Vec::with_capacity(world.triangles.len() * 3);
    for (tri, &material) in world.triangles.iter().zip(&world.triangle_material) {
        let material = gpu_index.get(material as usize).copied().unwrap_or(0);
        for &v in tri {
            let v = v as usize;
            let index = match owner[v] {
                None => {
                    owner[v] = Some(material);
                    vertices[v].material = material;
                    v as u32
                }
                Some(m) if m == material => v as u32,
                Some(_) => {
                    let mut copy = vertices[v];
                    copy.material = material;
                    vertices.push(copy);
                    owner.push(Some(material));
                    (vertices.len() - 1) as u32
                }
            };
            indices.push(index);
        }
    }
    (vertices, indices)
}

/// Uploads `data` into a new device-local buffer through a staging buffer.
fn upload(
    ctx: &Arc<Context>,
    name: &str,
    data: &[u8],
    usage: vk::BufferUsageFlags,
) -> Result<Buffer, GpuError> {
    let staging = Buffer::with_data(ctx, "staging", data, vk::BufferUsageFlags::TRANSFER_SRC)?;
    let buffer = Buffer::new(
        ctx,
        name,
        data.len() as u64,
        usage | vk::BufferUsageFlags::TRANSFER_DST,
        MemoryLocation::GpuOnly,
    )?;
    let commands = Commands::new(ctx, 1)?;
    let cmd = commands.begin(0)?;
    let region = vk::BufferCopy {
        src_offset: 0,
        dst_offset: 0,
        size: staging.size.min(buffer.size).max(4),
    };
    // Later work on the queue reads vertices, indices and storage buffers: make the copy visible
    // to every stage.
    let barrier = [vk::MemoryBarrier2::default()
        .src_stage_mask(vk::PipelineStageFlags2::COPY)
        .src_access_mask(vk::AccessFlags2::TRANSFER_WRITE)
        .dst_stage_mask(vk::PipelineStageFlags2::ALL_COMMANDS)
        .dst_access_mask(vk::AccessFlags2::MEMORY_READ)];
    let dependency = vk::DependencyInfo::default().memory_barriers(&barrier);
    // SAFETY: `cmd` is recording; both buffers are alive and at least `size` bytes long.
    unsafe {
        ctx.device
            .cmd_copy_buffer(cmd, staging.raw, buffer.raw, &[region]);
        ctx.device.cmd_pipeline_barrier2(cmd, &dependency);
    }
    commands.submit(0)?;
    commands.wait(0, "an upload")?;
    Ok(buffer)
}

fn v4(v: DVec3, w: f32) -> Vec4 {
    v.as_vec3().extend(w)
}

/// The uploaded materials in GPU order; a back index points at the back material's GPU index,
/// or at the material itself when it has none.
fn gpu_materials(scene: &Scene, uploaded: &[usize], gpu_index: &[u32]) -> Vec<GpuMaterial> {
    let mut out: Vec<GpuMaterial> = uploaded
        .iter()
        .enumerate()
        .map(|(g, &i)| {
            let m = &scene.materials[i];
            let back = m
                .back
                .filter(|_| scene.lighting.two_side)
                .map_or(g as u32, |b| gpu_index[b]);
            gpu_material(m, back)
        })
        .collect();
    if out.is_empty() {
        out.push(GpuMaterial::default());
    }
    out
}

/// The kept lights at time `t`, positions relative to the camera eye.
pub(crate) fn gpu_lights(scene: &Scene, kept: &[usize], t: f64) -> Vec<GpuLight> {
    let mut out: Vec<GpuLight> = kept
        .iter()
        .map(|&i| gpu_light(&animation::pose(&scene.lights[i], t), scene.camera.eye))
        .collect();
    if out.is_empty() {
        out.push(GpuLight::default());
    }
    out
}

/// A posed light as `types.glsl` lays it out, its position relative to `eye`, the cosine of its
/// cutoff computed in f64 (exactly 0 at 90 degrees).
pub fn gpu_light(l: &PosedLight, eye: DVec3) -> GpuLight {
    let kind = match l.kind {
        LightKind::Directional => LIGHT_DIRECTIONAL,
        LightKind::Point => LIGHT_POINT,
        LightKind::Spot => LIGHT_SPOT,
    };
    GpuLight {
        position: v4(l.position - eye, 0.0),
        direction: v4(l.direction, cos_cutoff(l.cutoff) as f32),
        ambient: v4(l.ambient, l.exponent as f32),
        diffuse: v4(l.diffuse, 0.0),
        specular: v4(l.specular, 0.0),
        attenuation: v4(l.attenuation, 0.0),
        kind: glam::UVec4::new(kind, 0, 0, 0),
    }
}

/// A material as `types.glsl` lays it out, with `back` the GPU index of its back material.
pub fn gpu_material(m: &Material, back: u32) -> GpuMaterial {
    GpuMaterial {
        ambient: v4(m.ambient, 0.0),
        diffuse: v4(m.diffuse, 0.0),
        specular: v4(m.specular, m.shininess as f32),
        emission: v4(m.emission, 0.0),
        back: glam::UVec4::new(back, 0, 0, 0),
    }
}

fn gpu_frame(scene: &Scene, jitter: (f64, f64)) -> GpuFrame {
    let (forward, _, _) = camera::basis(&scene.camera);
    GpuFrame {
        view_proj: camera::view_proj_relative(
            &scene.camera,
            scene.output.width,
            scene.output.height,
            jitter,
        )
        .as_mat4(),
        view_back: v4(-forward, 0.0),
        global_ambient: v4(scene.lighting.ambient, 0.0),
    }
}
