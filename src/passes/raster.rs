//! The forward pass: one draw of every triangle into an RGBA32F colour target (multisampled and
//! resolved when asked) with reversed-Z depth, shaded per vertex or per pixel.
//!
//! Reads: vertices, indices, the lights and materials storage buffers, the frame push constants.
//! Writes: the colour target (and its resolve), depth. Leaves the single-sample colour image in
//! TRANSFER_SRC_OPTIMAL for the readback.

use crate::gpu::memory::subresource_range;
use crate::gpu::pipeline::{self, GraphicsDesc, SpecConstants};
use crate::gpu::types::{GpuFrame, GpuVertex};
use crate::gpu::{vk_err, Buffer, Context, Image, Result};
use ash::vk;
use std::mem::{offset_of, size_of};
use std::sync::Arc;

pub const COLOUR_FORMAT: vk::Format = vk::Format::R32G32B32A32_SFLOAT;
pub const DEPTH_FORMAT: vk::Format = vk::Format::D32_SFLOAT;
/// Bindings 0 and 1: the lights, a uniform buffer (bindings.glsl's LAMPA_LIGHTS_IN_UNIFORM_BUFFER
/// says why), and the materials, a storage buffer.
const DESCRIPTORS: [vk::DescriptorType; 2] = [
    vk::DescriptorType::UNIFORM_BUFFER,
    vk::DescriptorType::STORAGE_BUFFER,
];
/// The usage the light buffer needs for its binding.
pub const LIGHT_BUFFER_USAGE: vk::BufferUsageFlags = vk::BufferUsageFlags::UNIFORM_BUFFER;

/// The render targets of one resolution and sample count.
pub struct Targets {
    pub colour: Image,
    /// The single-sample image MSAA resolves into; `None` without MSAA.
    pub resolve: Option<Image>,
    pub depth: Image,
}

impl Targets {
    pub fn new(ctx: &Arc<Context>, extent: vk::Extent2D, samples: u32) -> Result<Targets> {
        let sample_flags = vk::SampleCountFlags::from_raw(samples);
        let single_usage =
            vk::ImageUsageFlags::COLOR_ATTACHMENT | vk::ImageUsageFlags::TRANSFER_SRC;
        let colour_usage = if samples > 1 {
            vk::ImageUsageFlags::COLOR_ATTACHMENT
        } else {
            single_usage
        };
        let colour = Image::new(
            ctx,
            "colour target",
            extent,
            COLOUR_FORMAT,
            sample_flags,
            colour_usage,
            vk::ImageAspectFlags::COLOR,
        )?;
        let resolve = if samples > 1 {
            Some(Image::new(
                ctx,
                "resolved colour",
                extent,
                COLOUR_FORMAT,
                vk::SampleCountFlags::TYPE_1,
                single_usage,
                vk::ImageAspectFlags::COLOR,
            )?)
        } else {
            None
        };
        let depth = Image::new(
            ctx,
            "depth target",
            extent,
            DEPTH_FORMAT,
            sample_flags,
            vk::ImageUsageFlags::DEPTH_STENCIL_ATTACHMENT,
            vk::ImageAspectFlags::DEPTH,
        )?;
        Ok(Targets {
            colour,
            resolve,
            depth,
        })
    }

    /// The single-sample image that holds the finished frame.
    pub fn output(&self) -> &Image {
        self.resolve.as_ref().unwrap_or(&self.colour)
    }
}

pub struct RasterPass {
    ctx: Arc<Context>,
    set_layout: vk::DescriptorSetLayout,
    pub layout: vk::PipelineLayout,
    pipeline: vk::Pipeline,
    pool: vk::DescriptorPool,
    /// One descriptor set per frame slot (each slot has its own light buffer).
    sets: Vec<vk::DescriptorSet>,
}

impl RasterPass {
    /// `vertex_shading` picks the Gouraud shaders (colours lit at the vertices, nothing else
    /// interpolated) over the pixel-shading ones.
    pub fn new(
        ctx: &Arc<Context>,
        spec: &SpecConstants,
        vertex_shading: bool,
        samples: u32,
        slots: usize,
    ) -> Result<RasterPass> {
        let stages = vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT;
        let set_layout = pipeline::buffer_layout(ctx, &DESCRIPTORS, stages)?;
        let mut pass = RasterPass {
            ctx: ctx.clone(),
            set_layout,
            layout: vk::PipelineLayout::null(),
            pipeline: vk::Pipeline::null(),
            pool: vk::DescriptorPool::null(),
            sets: Vec::new(),
        };
        // On failure, dropping `pass` frees whatever `build` made.
        pass.build(ctx, spec, vertex_shading, samples, slots)?;
        Ok(pass)
    }

    fn build(
        &mut self,
        ctx: &Context,
        spec: &SpecConstants,
        vertex_shading: bool,
        samples: u32,
        slots: usize,
    ) -> Result<()> {
        let ranges = [vk::PushConstantRange {
            stage_flags: vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT,
            offset: 0,
            size: size_of::<GpuFrame>() as u32,
        }];
        let set_layouts = [self.set_layout];
        let info = vk::PipelineLayoutCreateInfo::default()
            .set_layouts(&set_layouts)
            .push_constant_ranges(&ranges);
        // SAFETY: valid device and set layout.
        self.layout = unsafe { ctx.device.create_pipeline_layout(&info, None) }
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
            vk::VertexInputAttributeDescription {
                location: 2,
                binding: 0,
                format: vk::Format::R32_UINT,
                offset: offset_of!(GpuVertex, material) as u32,
            },
        ];
        let (vertex, fragment) = if vertex_shading {
            (
                crate::shaders::RASTER_GOURAUD_VERT,
                crate::shaders::RASTER_GOURAUD_FRAG,
            )
        } else {
            (
                crate::shaders::RASTER_MESH_VERT,
                crate::shaders::RASTER_MESH_FRAG,
            )
        };
        self.pipeline = pipeline::graphics_pipeline(
            ctx,
            &GraphicsDesc {
                vertex,
                fragment,
                spec,
                layout: self.layout,
                colour_format: COLOUR_FORMAT,
                depth_format: DEPTH_FORMAT,
                samples: vk::SampleCountFlags::from_raw(samples),
                vertex_stride: size_of::<GpuVertex>() as u32,
                vertex_attributes: &attributes,
            },
        )?;

        let sizes = DESCRIPTORS.map(|ty| vk::DescriptorPoolSize {
            ty,
            descriptor_count: slots as u32,
        });
        let info = vk::DescriptorPoolCreateInfo::default()
            .max_sets(slots as u32)
            .pool_sizes(&sizes);
        // SAFETY: valid device and create-info.
        self.pool = unsafe { ctx.device.create_descriptor_pool(&info, None) }
            .map_err(vk_err("vkCreateDescriptorPool"))?;
        let layouts = vec![self.set_layout; slots];
        let info = vk::DescriptorSetAllocateInfo::default()
            .descriptor_pool(self.pool)
            .set_layouts(&layouts);
        // SAFETY: the pool was sized for exactly these sets.
        self.sets = unsafe { ctx.device.allocate_descriptor_sets(&info) }
            .map_err(vk_err("vkAllocateDescriptorSets"))?;
        Ok(())
    }

    /// Points slot `slot`'s descriptor set at its light buffer and the shared materials.
    pub fn bind_buffers(&self, slot: usize, lights: &Buffer, materials: &Buffer) {
        let [light_type, material_type] = DESCRIPTORS;
        pipeline::write_buffers(
            &self.ctx,
            self.sets[slot],
            &[(light_type, lights.raw), (material_type, materials.raw)],
        );
    }

    /// Records the whole pass: target transitions, the draw, and the hand-over of the output image
    /// to the transfer stage.
    #[allow(clippy::too_many_arguments)] // each is a distinct resource the pass reads
    pub fn record(
        &self,
        cmd: vk::CommandBuffer,
        slot: usize,
        targets: &Targets,
        vertices: &Buffer,
        indices: &Buffer,
        index_count: u32,
        frame: &GpuFrame,
        background: [f32; 3],
    ) {
        let d = &self.ctx.device;
        let extent = targets.colour.extent;
        let colour_range = subresource_range(vk::ImageAspectFlags::COLOR);
        let depth_range = subresource_range(vk::ImageAspectFlags::DEPTH);
        // The previous frame's copy read the output image and its draw wrote depth: wait for both
        // (write-after-read and write-after-write) before discarding them with UNDEFINED.
        let to_attachment = |image: vk::Image| {
            vk::ImageMemoryBarrier2::default()
                .src_stage_mask(
                    vk::PipelineStageFlags2::COPY
                        | vk::PipelineStageFlags2::COLOR_ATTACHMENT_OUTPUT,
                )
                .src_access_mask(vk::AccessFlags2::COLOR_ATTACHMENT_WRITE)
                .dst_stage_mask(vk::PipelineStageFlags2::COLOR_ATTACHMENT_OUTPUT)
                .dst_access_mask(
                    vk::AccessFlags2::COLOR_ATTACHMENT_WRITE
                        | vk::AccessFlags2::COLOR_ATTACHMENT_READ,
                )
                .old_layout(vk::ImageLayout::UNDEFINED)
                .new_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
                .image(image)
                .subresource_range(colour_range)
        };
        let tests = vk::PipelineStageFlags2::EARLY_FRAGMENT_TESTS
            | vk::PipelineStageFlags2::LATE_FRAGMENT_TESTS;
        let mut barriers = vec![
            to_attachment(targets.colour.raw),
            vk::ImageMemoryBarrier2::default()
                .src_stage_mask(tests)
                .src_access_mask(vk::AccessFlags2::DEPTH_STENCIL_ATTACHMENT_WRITE)
                .dst_stage_mask(tests)
                .dst_access_mask(
                    vk::AccessFlags2::DEPTH_STENCIL_ATTACHMENT_READ
                        | vk::AccessFlags2::DEPTH_STENCIL_ATTACHMENT_WRITE,
                )
                .old_layout(vk::ImageLayout::UNDEFINED)
                .new_layout(vk::ImageLayout::DEPTH_ATTACHMENT_OPTIMAL)
                .image(targets.depth.raw)
                .subresource_range(depth_range),
        ];
        if let Some(resolve) = &targets.resolve {
            barriers.push(to_attachment(resolve.raw));
        }
        let dependency = vk::DependencyInfo::default().image_memory_barriers(&barriers);
        // SAFETY: `cmd` is recording; the images are alive.
        unsafe { d.cmd_pipeline_barrier2(cmd, &dependency) };

        let mut colour = vk::RenderingAttachmentInfo::default()
            .image_view(targets.colour.view)
            .image_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
            .load_op(vk::AttachmentLoadOp::CLEAR)
            .store_op(vk::AttachmentStoreOp::STORE)
            .clear_value(vk::ClearValue {
                color: vk::ClearColorValue {
                    float32: [background[0], background[1], background[2], 1.0],
                },
            });
        if let Some(resolve) = &targets.resolve {
            colour = colour
                .store_op(vk::AttachmentStoreOp::DONT_CARE)
                .resolve_mode(vk::ResolveModeFlags::AVERAGE)
                .resolve_image_view(resolve.view)
                .resolve_image_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL);
        }
        let colours = [colour];
        let depth = vk::RenderingAttachmentInfo::default()
            .image_view(targets.depth.view)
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
            d.cmd_bind_descriptor_sets(
                cmd,
                vk::PipelineBindPoint::GRAPHICS,
                self.layout,
                0,
                &[self.sets[slot]],
                &[],
            );
            d.cmd_push_constants(
                cmd,
                self.layout,
                vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT,
                0,
                bytemuck::bytes_of(frame),
            );
            d.cmd_bind_vertex_buffers(cmd, 0, &[vertices.raw], &[0]);
            d.cmd_bind_index_buffer(cmd, indices.raw, 0, vk::IndexType::UINT32);
            if index_count > 0 {
                d.cmd_draw_indexed(cmd, index_count, 1, 0, 0, 0);
            }
            d.cmd_end_rendering(cmd);
        }

        let to_transfer = [vk::ImageMemoryBarrier2::default()
            .src_stage_mask(vk::PipelineStageFlags2::COLOR_ATTACHMENT_OUTPUT)
            .src_access_mask(vk::AccessFlags2::COLOR_ATTACHMENT_WRITE)
            .dst_stage_mask(vk::PipelineStageFlags2::COPY)
            .dst_access_mask(vk::AccessFlags2::TRANSFER_READ)
            .old_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
            .new_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
            .image(targets.output().raw)
            .subresource_range(colour_range)];
        let dependency = vk::DependencyInfo::default().image_memory_barriers(&to_transfer);
        // SAFETY: `cmd` is recording.
        unsafe { d.cmd_pipeline_barrier2(cmd, &dependency) };
    }
}

impl Drop for RasterPass {
    fn drop(&mut self) {
        let ctx = &self.ctx;
        // SAFETY: the owner has waited for the GPU; null handles are ignored by Vulkan.
        unsafe {
            ctx.device.destroy_descriptor_pool(self.pool, None);
            ctx.device.destroy_pipeline(self.pipeline, None);
            ctx.device.destroy_pipeline_layout(self.layout, None);
            ctx.device
                .destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}
