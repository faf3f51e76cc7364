//! The forward pass: every triangle, one draw per material, into the plan's colour target
//! (RGBA32F, or 8-bit for an 8-bit output: `plan::colour_target`; multisampled and resolved when
//! asked) with reversed-Z depth, shaded per vertex or per pixel.
//!
//! Reads: vertices, indices, the lights (a uniform buffer) and materials (a uniform buffer where
//! they fit one, else a storage buffer), the frame and each draw's material as push constants.
//! Writes: the colour target (and its resolve), depth. The barriers around it follow from the
//! plan's declared uses; this file records only the draw.

use crate::gpu::commands::Recording;
use crate::gpu::pipeline::{self, GraphicsDesc, SpecConstants};
use crate::gpu::types::{GpuFrame, GpuVertex};
use crate::gpu::{vk_err, Buffer, Context, Result};
use crate::passes::{access, FrameInput, Pass, Resources};
use crate::plan::{Draw, Format, PassKind, PassPlan, Plan, ResourceId};
use ash::vk;
use std::mem::{offset_of, size_of};
use std::sync::Arc;

/// Format of a colour attachment the plan lists no image for: linear float, so radiance above 1
/// survives to the readback.
pub const COLOUR_FORMAT: Format = Format::Rgba32Float;
/// The push constants: the frame ([`GpuFrame`]), then the draw's material and back material
/// (bindings.glsl's `draw_material`, `draw_back_material`).
const PUSH_BYTES: u32 = (size_of::<GpuFrame>() + 2 * size_of::<u32>()) as u32;

/// Format of the depth attachment.
pub const DEPTH_FORMAT: Format = Format::D32Float;

/// The descriptor type of each binding, by binding number. With vertex shading the lights are a
/// uniform buffer (bindings.glsl's LAMPA_LIGHTS_IN_UNIFORM_BUFFER says why) and the materials the
/// same buffer as a uniform and as a storage buffer (the shaders read one, by MATERIALS_UNIFORM).
/// Pixel shading (`texels`) reads both as texels instead (its LAMPA_LIGHTS_AS_TEXELS and
/// LAMPA_MATERIALS_AS_TEXELS, bindings LIGHT_TEXELS and MATERIAL_TEXELS); the other bindings stay
/// in the layout, unwritten and unread.
fn descriptor_types(texels: bool) -> [vk::DescriptorType; 4] {
    use crate::shaders::binding;
    use vk::DescriptorType as D;
    const _: () = assert!(binding::MATERIAL_TEXELS == binding::MATERIALS);
    let mut types = [D::STORAGE_TEXEL_BUFFER; 4];
    types[binding::LIGHTS as usize] = D::UNIFORM_BUFFER;
    types[binding::MATERIALS as usize] = if texels {
        D::STORAGE_TEXEL_BUFFER
    } else {
        D::UNIFORM_BUFFER
    };
    types[binding::MATERIALS_STORAGE as usize] = D::STORAGE_BUFFER;
    types[binding::LIGHT_TEXELS as usize] = D::STORAGE_TEXEL_BUFFER;
    types
}

/// The format the plan gave image `id`.
fn format_of(plan: &Plan, id: ResourceId) -> Format {
    plan.images
        .iter()
        .find(|i| i.id == id)
        .map_or(COLOUR_FORMAT, |i| i.format)
}

/// The graphics pass that rasterises the scene and shades it with the OpenGL light model, per
/// vertex or per pixel as the plan's shaders say.
pub struct RasterPass {
    ctx: Arc<Context>,
    set_layout: vk::DescriptorSetLayout,
    /// The pipeline layout, for pushing constants and binding the pass's descriptor sets.
    pub layout: vk::PipelineLayout,
    pipeline: vk::Pipeline,
    pool: vk::DescriptorPool,
    /// One descriptor set per frame slot (each slot has its own light buffer); none when the
    /// pass reads no buffer.
    sets: Vec<vk::DescriptorSet>,
    /// Whether the shaders read the lights and materials as texels (the plan's
    /// GraphicsTexelRead: pixel shading).
    texels: bool,
    /// With `texels`, the texel views the sets name (two per slot).
    views: Vec<vk::BufferView>,
    /// One draw per material, each with its material as a push constant.
    draws: Vec<Draw>,
    /// The single-sample image MSAA resolves into, when the plan has one.
    resolve: bool,
    /// What the pass draws into, in location order: the colour target, or hybrid's G-buffer
    /// (and the colour target with vertex shading).
    targets: Vec<ResourceId>,
}

impl RasterPass {
    /// Builds the pipeline and descriptor sets for `plan`'s raster pass.
    pub fn new(
        ctx: &Arc<Context>,
        plan: &Plan,
        pass_plan: &PassPlan,
        resources: &Resources,
        draws: &[Draw],
    ) -> Result<RasterPass> {
        let spec = pass_plan
            .specialisation
            .iter()
            .fold(SpecConstants::default(), |spec, c| {
                spec.u32(c.id, &c.name, c.value)
            });
        let samples = plan.sampling.msaa;
        let gbuffer = pass_plan.kind == PassKind::GBuffer;
        let vertex_shading = plan.shading == "vertex";
        let targets = match (gbuffer, vertex_shading) {
            (false, _) => vec![ResourceId::Colour],
            (true, false) => vec![ResourceId::GBufferHit, ResourceId::GBufferNormals],
            (true, true) => vec![
                ResourceId::GBufferHit,
                ResourceId::GBufferNormals,
                ResourceId::Colour,
            ],
        };
        // Vertex shading's own shaders interpolate only the lit colours (and, in the G-buffer
        // pass, the hit as well).
        use crate::shaders as sh;
        let shaders = match (gbuffer, vertex_shading) {
            (false, false) => (sh::RASTER_MESH_VERT, sh::RASTER_MESH_FRAG),
            (false, true) => (sh::RASTER_GOURAUD_VERT, sh::RASTER_GOURAUD_FRAG),
            (true, false) => (sh::RASTER_MESH_VERT, sh::RASTER_GBUFFER_FRAG),
            (true, true) => (
                sh::RASTER_GBUFFER_GOURAUD_VERT,
                sh::RASTER_GBUFFER_GOURAUD_FRAG,
            ),
        };
        let formats: Vec<vk::Format> = targets
            .iter()
            .map(|&id| access::vk_format(format_of(plan, id)))
            .collect();
        let slots = crate::plan::FRAME_SLOTS as usize;
        // Hybrid's pixel-shading G-buffer pass reads no buffer (the plan lists none): it gets no
        // descriptor set, so nothing binds the lights as a uniform buffer there.
        let reads_buffers = pass_plan
            .uses
            .iter()
            .any(|u| matches!(u.resource, ResourceId::Lights | ResourceId::Materials));
        // Pixel shading reads the lights and materials as texels (the plan says so by its uses).
        let texels = pass_plan
            .uses
            .iter()
            .any(|u| u.access == crate::plan::Access::GraphicsTexelRead);
        let set_layout = if reads_buffers {
            let stages = vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT;
            pipeline::buffer_layout(ctx, &descriptor_types(texels), stages)?
        } else {
            vk::DescriptorSetLayout::null()
        };
        let mut pass = RasterPass {
            ctx: ctx.clone(),
            set_layout,
            layout: vk::PipelineLayout::null(),
            pipeline: vk::Pipeline::null(),
            pool: vk::DescriptorPool::null(),
            sets: Vec::new(),
            texels,
            views: Vec::new(),
            draws: draws.to_vec(),
            resolve: samples > 1,
            targets,
        };
        // On failure, dropping `pass` frees whatever `build` made.
        pass.build(ctx, &spec, samples, slots, shaders, &formats)?;
        for slot in (0..slots).filter(|_| reads_buffers) {
            pass.bind_buffers(
                slot,
                resources.buffer(ResourceId::Lights, slot),
                resources.buffer(ResourceId::Materials, slot),
            )?;
        }
        Ok(pass)
    }

    fn build(
        &mut self,
        ctx: &Context,
        spec: &SpecConstants,
        samples: u32,
        slots: usize,
        (vertex, fragment): (&[u32], &[u32]),
        colour_formats: &[vk::Format],
    ) -> Result<()> {
        let ranges = [vk::PushConstantRange {
            stage_flags: vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT,
            offset: 0,
            size: PUSH_BYTES,
        }];
        let set_layouts: &[vk::DescriptorSetLayout] =
            if self.set_layout == vk::DescriptorSetLayout::null() {
                &[]
            } else {
                std::slice::from_ref(&self.set_layout)
            };
        let info = vk::PipelineLayoutCreateInfo::default()
            .set_layouts(set_layouts)
            .push_constant_ranges(&ranges);
        // SAFETY: valid device and set layout.
        self.layout = unsafe { ctx.device().create_pipeline_layout(&info, None) }
            .map_err(vk_err("vkCreatePipelineLayout"))?;

        let attributes = [
            vk::VertexInputAttributeDescription {
                location: 0,
                binding: 0,
                format: vk::Format::R32G32B32_SFLOAT,
                offset: offset_of!(GpuVertex, position) as u32,
            },
            vk::VertexInputAttributeDescription {
                location: 1,
                binding: 0,
                format: vk::Format::R32G32B32_SFLOAT,
                offset: offset_of!(GpuVertex, normal) as u32,
            },
        ];
        self.pipeline = pipeline::graphics_pipeline(
            ctx,
            &GraphicsDesc {
                vertex,
                fragment,
                spec,
                layout: self.layout,
                colour_formats,
                depth_format: access::vk_format(DEPTH_FORMAT),
                samples: vk::SampleCountFlags::from_raw(samples),
                vertex_stride: size_of::<GpuVertex>() as u32,
                vertex_attributes: &attributes,
            },
        )?;

        ctx.name_object(self.pipeline, "raster pipeline");
        if set_layouts.is_empty() {
            return Ok(());
        }
        let sizes = descriptor_types(self.texels).map(|ty| vk::DescriptorPoolSize {
            ty,
            descriptor_count: slots as u32,
        });
        let info = vk::DescriptorPoolCreateInfo::default()
            .max_sets(slots as u32)
            .pool_sizes(&sizes);
        // SAFETY: valid device and create-info.
        self.pool = unsafe { ctx.device().create_descriptor_pool(&info, None) }
            .map_err(vk_err("vkCreateDescriptorPool"))?;
        let layouts = vec![self.set_layout; slots];
        let info = vk::DescriptorSetAllocateInfo::default()
            .descriptor_pool(self.pool)
            .set_layouts(&layouts);
        // SAFETY: the pool was sized for exactly these sets.
        self.sets = unsafe { ctx.device().allocate_descriptor_sets(&info) }
            .map_err(vk_err("vkAllocateDescriptorSets"))?;
        Ok(())
    }

    /// Points slot `slot`'s descriptor set at its light buffer and the shared materials: as
    /// buffers, or with `texels` through texel views made for it. Called once per slot after
    /// the views of a previous binding were destroyed.
    fn bind_buffers(&mut self, slot: usize, lights: &Buffer, materials: &Buffer) -> Result<()> {
        use crate::shaders::binding;
        let types = descriptor_types(self.texels);
        if !self.texels {
            let buffer = |b: u32, buffer| (b, types[b as usize], buffer);
            let all = [
                buffer(binding::LIGHTS, lights),
                buffer(binding::MATERIALS, materials),
                buffer(binding::MATERIALS_STORAGE, materials),
            ];
            pipeline::write_buffers(&self.ctx, self.sets[slot], &all);
            return Ok(());
        }
        for (b, buffer, what) in [
            (binding::LIGHT_TEXELS, lights, "lights"),
            (binding::MATERIAL_TEXELS, materials, "materials"),
        ] {
            let view = self.texel_view(buffer, what)?;
            let views = [view];
            let write = vk::WriteDescriptorSet::default()
                .dst_set(self.sets[slot])
                .dst_binding(b)
                .descriptor_type(vk::DescriptorType::STORAGE_TEXEL_BUFFER)
                .texel_buffer_view(&views);
            // SAFETY: the set and the view are alive and the set is not in use by the GPU.
            unsafe { self.ctx.device().update_descriptor_sets(&[write], &[]) };
        }
        Ok(())
    }

    /// A texel view of `buffer` (pipeline::texel_view), kept in `views`; lights of 112 and
    /// materials of 160 bytes fill whole texels.
    fn texel_view(&mut self, buffer: &Buffer, what: &str) -> Result<vk::BufferView> {
        let view = pipeline::texel_view(&self.ctx, buffer, &format!("{what} with pixel shading"))?;
        self.views.push(view);
        Ok(view)
    }

    fn destroy_views(&mut self) {
        for view in self.views.drain(..) {
            // SAFETY: the owner has waited for every submission that used the sets.
            unsafe { self.ctx.device().destroy_buffer_view(view, None) };
        }
    }
}

impl Pass for RasterPass {
    fn rebind(&mut self, _plan: &Plan, resources: &Resources, draws: &[Draw]) -> Result<()> {
        // The viewport, scissor and cull mode are dynamic, set while recording: only the
        // buffers the sets name are pointed anew, and the draws (a camera move changes which
        // back faces the index buffer holds, plan::drawn_triangles) are taken as they are.
        self.draws = draws.to_vec();
        self.destroy_views();
        for slot in 0..self.sets.len() {
            self.bind_buffers(
                slot,
                resources.buffer(ResourceId::Lights, slot),
                resources.buffer(ResourceId::Materials, slot),
            )?;
        }
        Ok(())
    }

    fn record(&self, rec: &mut Recording, resources: &Resources, input: &FrameInput<'_>) {
        let d = self.ctx.device();
        let cmd = rec.raw();
        let slot = rec.slot();
        let colour_target = resources.image(self.targets[0]);
        let depth_target = resources.image(ResourceId::Depth);
        let resolve = self.resolve.then(|| resources.image(ResourceId::Resolve));
        let (vertices, indices) = (
            resources.buffer(ResourceId::Vertices, slot),
            resources.buffer(ResourceId::Indices, slot),
        );
        let background = input.background;
        let extent = colour_target.extent;
        let colours: Vec<_> = self
            .targets
            .iter()
            .map(|&id| {
                let clear = match id {
                    // A pixel nothing covers is a miss.
                    ResourceId::GBufferHit => vk::ClearColorValue {
                        uint32: [0, 0, 0, u32::MAX],
                    },
                    ResourceId::GBufferNormals => vk::ClearColorValue { uint32: [0; 4] },
                    _ => vk::ClearColorValue {
                        float32: [background[0], background[1], background[2], 1.0],
                    },
                };
                let mut colour = vk::RenderingAttachmentInfo::default()
                    .image_view(resources.image(id).view)
                    .image_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
                    .load_op(vk::AttachmentLoadOp::CLEAR)
                    .store_op(vk::AttachmentStoreOp::STORE)
                    .clear_value(vk::ClearValue { color: clear });
                if let Some(resolve) = resolve {
                    colour = colour
                        .store_op(vk::AttachmentStoreOp::DONT_CARE)
                        .resolve_mode(vk::ResolveModeFlags::AVERAGE)
                        .resolve_image_view(resolve.view)
                        .resolve_image_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL);
                }
                colour
            })
            .collect();
        let depth = vk::RenderingAttachmentInfo::default()
            .image_view(depth_target.view)
            .image_layout(vk::ImageLayout::DEPTH_ATTACHMENT_OPTIMAL)
            .load_op(vk::AttachmentLoadOp::CLEAR)
            .store_op(vk::AttachmentStoreOp::DONT_CARE)
            .clear_value(vk::ClearValue {
                // Reversed Z: the far plane is 0.
                depth_stencil: vk::ClearDepthStencilValue {
                    depth: 0.0,
                    stencil: 0,
                },
            });
        let area = vk::Rect2D {
            offset: vk::Offset2D::default(),
            extent,
        };
        let rendering = vk::RenderingInfo::default()
            .render_area(area)
            .layer_count(1)
            .color_attachments(&colours)
            .depth_attachment(&depth);
        let viewport = vk::Viewport {
            x: 0.0,
            y: 0.0,
            width: extent.width as f32,
            height: extent.height as f32,
            min_depth: 0.0,
            max_depth: 1.0,
        };
        // SAFETY: `cmd` is recording; every bound object is alive for the submission.
        unsafe {
            d.cmd_begin_rendering(cmd, &rendering);
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::GRAPHICS, self.pipeline);
            d.cmd_set_viewport(cmd, 0, &[viewport]);
            d.cmd_set_scissor(cmd, 0, &[area]);
            if let Some(&set) = self.sets.get(slot) {
                d.cmd_bind_descriptor_sets(
                    cmd,
                    vk::PipelineBindPoint::GRAPHICS,
                    self.layout,
                    0,
                    &[set],
                    &[],
                );
            }
            let stages = vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT;
            d.cmd_push_constants(cmd, self.layout, stages, 0, bytemuck::bytes_of(input.frame));
            d.cmd_bind_vertex_buffers(cmd, 0, &[vertices.raw], &[0]);
            d.cmd_bind_index_buffer(cmd, indices.raw, 0, vk::IndexType::UINT32);
            let mut culling = None;
            for draw in &self.draws {
                if culling != Some(draw.cull_back) {
                    let mode = if draw.cull_back {
                        vk::CullModeFlags::BACK
                    } else {
                        vk::CullModeFlags::NONE
                    };
                    d.cmd_set_cull_mode(cmd, mode);
                    culling = Some(draw.cull_back);
                }
                let materials = [draw.material, draw.back];
                d.cmd_push_constants(
                    cmd,
                    self.layout,
                    stages,
                    size_of::<GpuFrame>() as u32,
                    bytemuck::bytes_of(&materials),
                );
                d.cmd_draw_indexed(cmd, draw.index_count, 1, draw.first_index, 0, 0);
            }
            d.cmd_end_rendering(cmd);
        }
    }
}

impl Drop for RasterPass {
    fn drop(&mut self) {
        self.destroy_views();
        let ctx = &self.ctx;
        // SAFETY: the owner has waited for the GPU; null handles are ignored by Vulkan.
        unsafe {
            ctx.device().destroy_descriptor_pool(self.pool, None);
            ctx.device().destroy_pipeline(self.pipeline, None);
            ctx.device().destroy_pipeline_layout(self.layout, None);
            ctx.device()
                .destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}
