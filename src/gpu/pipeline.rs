//! Shader modules, specialisation constants and pipeline objects.

use super::{vk_err, Context, GpuError, Result};
use ash::vk;

/// Creates a shader module from SPIR-V words; the caller destroys it once the pipeline is built.
pub fn shader_module(ctx: &Context, code: &[u32]) -> Result<vk::ShaderModule> {
    let info = vk::ShaderModuleCreateInfo::default().code(code);
    // SAFETY: `code` is SPIR-V produced by build.rs.
    unsafe { ctx.device().create_shader_module(&info, None) }
        .map_err(vk_err("vkCreateShaderModule"))
}

/// Specialisation constants, kept with their names so the render plan can print them.
#[derive(Clone, Debug, Default)]
pub struct SpecConstants {
    entries: Vec<vk::SpecializationMapEntry>,
    data: Vec<u8>,
    /// Each constant's name and value, for the plan's report and for debugging a pipeline.
    pub named: Vec<(String, u32)>,
}

impl SpecConstants {
    /// Adds the 32-bit constant `id` (`layout(constant_id = id)` in GLSL), named `name` in reports.
    pub fn u32(mut self, id: u32, name: &str, value: u32) -> Self {
        self.entries.push(vk::SpecializationMapEntry {
            constant_id: id,
            offset: self.data.len() as u32,
            size: 4,
        });
        self.data.extend_from_slice(&value.to_ne_bytes());
        self.named.push((name.to_string(), value));
        self
    }

    /// A GLSL `bool` constant is a 32-bit VkBool32.
    pub fn bool(self, id: u32, name: &str, value: bool) -> Self {
        self.u32(id, name, value as u32)
    }

    fn info(&self) -> vk::SpecializationInfo<'_> {
        vk::SpecializationInfo::default()
            .map_entries(&self.entries)
            .data(&self.data)
    }
}

/// Everything needed to build the raster pass's graphics pipeline (dynamic rendering, no render
/// pass).
pub struct GraphicsDesc<'a> {
    /// SPIR-V words of the vertex shader.
    pub vertex: &'a [u32],
    /// SPIR-V words of the fragment shader.
    pub fragment: &'a [u32],
    /// Specialisation constants, given to both stages.
    pub spec: &'a SpecConstants,
    /// The pipeline layout (descriptor sets and push constants).
    pub layout: vk::PipelineLayout,
    /// One per colour attachment, in location order.
    pub colour_formats: &'a [vk::Format],
    /// Format of the depth attachment.
    pub depth_format: vk::Format,
    /// Samples per pixel of every attachment.
    pub samples: vk::SampleCountFlags,
    /// Bytes from one vertex to the next in the vertex buffer.
    pub vertex_stride: u32,
    /// Where each vertex attribute lies within a vertex, binding 0.
    pub vertex_attributes: &'a [vk::VertexInputAttributeDescription],
}

/// A triangle-list pipeline for dynamic rendering, reversed-Z depth (GREATER), counter-clockwise
/// fronts as OpenGL's default. The cull mode is dynamic state (core in Vulkan 1.3), set per draw:
/// only the plan knows which draws' back faces can never show (see `plan::hidden_back_faces`).
pub fn graphics_pipeline(ctx: &Context, desc: &GraphicsDesc<'_>) -> Result<vk::Pipeline> {
    let vert = shader_module(ctx, desc.vertex)?;
    let frag = match shader_module(ctx, desc.fragment) {
        Ok(m) => m,
        Err(e) => {
            // SAFETY: unused module.
            unsafe { ctx.device().destroy_shader_module(vert, None) };
            return Err(e);
        }
    };
    let spec = desc.spec.info();
    let stages = [
        vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::VERTEX)
            .module(vert)
            .name(c"main")
            .specialization_info(&spec),
        vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::FRAGMENT)
            .module(frag)
            .name(c"main")
            .specialization_info(&spec),
    ];
    let bindings = [vk::VertexInputBindingDescription {
        binding: 0,
        stride: desc.vertex_stride,
        input_rate: vk::VertexInputRate::VERTEX,
    }];
    let vertex_input = vk::PipelineVertexInputStateCreateInfo::default()
        .vertex_binding_descriptions(&bindings)
        .vertex_attribute_descriptions(desc.vertex_attributes);
    let assembly = vk::PipelineInputAssemblyStateCreateInfo::default()
        .topology(vk::PrimitiveTopology::TRIANGLE_LIST);
    let viewport = vk::PipelineViewportStateCreateInfo::default()
        .viewport_count(1)
        .scissor_count(1);
    let raster = vk::PipelineRasterizationStateCreateInfo::default()
        .polygon_mode(vk::PolygonMode::FILL)
        .cull_mode(vk::CullModeFlags::NONE)
        .front_face(vk::FrontFace::COUNTER_CLOCKWISE)
        .line_width(1.0);
    let multisample =
        vk::PipelineMultisampleStateCreateInfo::default().rasterization_samples(desc.samples);
    let depth = vk::PipelineDepthStencilStateCreateInfo::default()
        .depth_test_enable(true)
        .depth_write_enable(true)
        .depth_compare_op(vk::CompareOp::GREATER);
    let attachments: Vec<_> = desc
        .colour_formats
        .iter()
        .map(|_| {
            vk::PipelineColorBlendAttachmentState::default()
                .color_write_mask(vk::ColorComponentFlags::RGBA)
        })
        .collect();
    let blend = vk::PipelineColorBlendStateCreateInfo::default().attachments(&attachments);
    let dynamic_states = [
        vk::DynamicState::VIEWPORT,
        vk::DynamicState::SCISSOR,
        vk::DynamicState::CULL_MODE,
    ];
    let dynamic = vk::PipelineDynamicStateCreateInfo::default().dynamic_states(&dynamic_states);
    let colour_formats = desc.colour_formats;
    let mut rendering = vk::PipelineRenderingCreateInfo::default()
        .color_attachment_formats(colour_formats)
        .depth_attachment_format(desc.depth_format);
    let info = vk::GraphicsPipelineCreateInfo::default()
        .stages(&stages)
        .vertex_input_state(&vertex_input)
        .input_assembly_state(&assembly)
        .viewport_state(&viewport)
        .rasterization_state(&raster)
        .multisample_state(&multisample)
        .depth_stencil_state(&depth)
        .color_blend_state(&blend)
        .dynamic_state(&dynamic)
        .layout(desc.layout)
        .push_next(&mut rendering);
    // SAFETY: every referenced object is alive; the modules may go once the pipeline exists.
    let result = unsafe {
        ctx.device()
            .create_graphics_pipelines(vk::PipelineCache::null(), &[info], None)
    };
    // SAFETY: modules are no longer needed after pipeline creation.
    unsafe {
        ctx.device().destroy_shader_module(vert, None);
        ctx.device().destroy_shader_module(frag, None);
    }
    match result {
        Ok(pipelines) => Ok(pipelines[0]),
        Err((_, e)) => Err(GpuError::from_vk("vkCreateGraphicsPipelines", e)),
    }
}

/// A compute pipeline of `code`, specialised by `spec`; with `full_subgroups`, every subgroup
/// full (the shader's x size must be a multiple of the device's largest subgroup:
/// VUID-VkPipelineShaderStageCreateInfo-flags-02759).
pub fn compute_pipeline(
    ctx: &Context,
    code: &[u32],
    spec: &SpecConstants,
    layout: vk::PipelineLayout,
    full_subgroups: bool,
) -> Result<vk::Pipeline> {
    let module = shader_module(ctx, code)?;
    let spec = spec.info();
    let flags = if full_subgroups {
        vk::PipelineShaderStageCreateFlags::REQUIRE_FULL_SUBGROUPS
    } else {
        vk::PipelineShaderStageCreateFlags::empty()
    };
    let stage = vk::PipelineShaderStageCreateInfo::default()
        .flags(flags)
        .stage(vk::ShaderStageFlags::COMPUTE)
        .module(module)
        .name(c"main")
        .specialization_info(&spec);
    let info = vk::ComputePipelineCreateInfo::default()
        .stage(stage)
        .layout(layout);
    // SAFETY: every referenced object is alive.
    let result = unsafe {
        ctx.device()
            .create_compute_pipelines(vk::PipelineCache::null(), &[info], None)
    };
    // SAFETY: the module is no longer needed after pipeline creation.
    unsafe { ctx.device().destroy_shader_module(module, None) };
    match result {
        Ok(pipelines) => Ok(pipelines[0]),
        Err((_, e)) => Err(GpuError::from_vk("vkCreateComputePipelines", e)),
    }
}

/// A descriptor set layout of storage buffers at bindings 0..count, visible to `stages`.
pub fn storage_buffer_layout(
    ctx: &Context,
    count: u32,
    stages: vk::ShaderStageFlags,
) -> Result<vk::DescriptorSetLayout> {
    let types = vec![vk::DescriptorType::STORAGE_BUFFER; count as usize];
    buffer_layout(ctx, &types, stages)
}

/// A descriptor set layout of buffers at bindings `0..types.len()`, binding `i` of type `types[i]`,
/// visible to `stages`.
pub fn buffer_layout(
    ctx: &Context,
    types: &[vk::DescriptorType],
    stages: vk::ShaderStageFlags,
) -> Result<vk::DescriptorSetLayout> {
    let bindings: Vec<_> = types
        .iter()
        .enumerate()
        .map(|(binding, &ty)| {
            vk::DescriptorSetLayoutBinding::default()
                .binding(binding as u32)
                .descriptor_type(ty)
                .descriptor_count(1)
                .stage_flags(stages)
        })
        .collect();
    let info = vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings);
    // SAFETY: a valid device and create-info.
    unsafe { ctx.device().create_descriptor_set_layout(&info, None) }
        .map_err(vk_err("vkCreateDescriptorSetLayout"))
}

/// Points each `(binding, type, buffer)` of `buffers` in `set` at its buffer, a descriptor of
/// that type: the whole buffer, or for a uniform buffer at most its first
/// `maxUniformBufferRange` bytes (VUID-VkWriteDescriptorSet-descriptorType-00332), which a shader
/// that reads past them must not read (bindings.glsl's MATERIALS_UNIFORM).
pub fn write_buffers(
    ctx: &Context,
    set: vk::DescriptorSet,
    buffers: &[(u32, vk::DescriptorType, &super::Buffer)],
) {
    let uniform_range = u64::from(ctx.limits().max_uniform_buffer_range);
    let infos: Vec<[vk::DescriptorBufferInfo; 1]> = buffers
        .iter()
        .map(|&(_, ty, buffer)| {
            let range = if ty == vk::DescriptorType::UNIFORM_BUFFER {
                buffer.size.min(uniform_range)
            } else {
                vk::WHOLE_SIZE
            };
            [vk::DescriptorBufferInfo {
                buffer: buffer.raw,
                offset: 0,
                range,
            }]
        })
        .collect();
    let writes: Vec<_> = infos
        .iter()
        .zip(buffers)
        .map(|(info, &(binding, ty, _))| {
            vk::WriteDescriptorSet::default()
                .dst_set(set)
                .dst_binding(binding)
                .descriptor_type(ty)
                .buffer_info(info)
        })
        .collect();
    // SAFETY: the set and buffers are alive and not in use by the GPU.
    unsafe { ctx.device().update_descriptor_sets(&writes, &[]) };
}

/// A view of the whole of `buffer` as RGBA32UI texels, for a `readonly uimageBuffer` (the buffer
/// created with STORAGE_TEXEL_BUFFER, its size a multiple of 16 bytes; the format's storage texel
/// buffer support is one Vulkan requires of every device). Fails, naming `what` the scene's
/// buffer holds, when it has more texels than the device's `maxTexelBufferElements`.
pub fn texel_view(ctx: &Context, buffer: &super::Buffer, what: &str) -> Result<vk::BufferView> {
    let texels = buffer.size / 16;
    let limit = u64::from(ctx.limits().max_texel_buffer_elements);
    if texels > limit {
        return Err(GpuError::MissingFeature {
            device: ctx.info().name.clone(),
            feature: format!(
                "maxTexelBufferElements of at least {texels} (it has {limit}) for this scene's \
                 {what}"
            ),
        });
    }
    let info = vk::BufferViewCreateInfo::default()
        .buffer(buffer.raw)
        .format(vk::Format::R32G32B32A32_UINT)
        .offset(0)
        .range(texels * 16);
    // SAFETY: a valid device, and a live buffer created with STORAGE_TEXEL_BUFFER usage.
    unsafe { ctx.device().create_buffer_view(&info, None) }.map_err(vk_err("vkCreateBufferView"))
}
