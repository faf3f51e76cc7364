//! A compute pipeline with its descriptor sets, behind safe calls: the layout comes from a list of
//! binding kinds (storage buffers, storage images, sampled images), each set is written through
//! typed `bind_*` calls, and `dispatch` records into a [`Recording`]. Barriers stay with the
//! caller (the renderer derives them from the plan).

use super::commands::Recording;
use super::pipeline::{self, SpecConstants};
use super::{vk_err, Buffer, Context, Image, Result};
use ash::vk;
use std::sync::Arc;

/// What one binding of set 0 holds; a binding's number is its index in [`ComputeDesc::bindings`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binding {
    /// Read or written through an SSBO (`buffer` block), whole buffer bound.
    StorageBuffer,
    /// Read or written with `imageLoad` / `imageStore`, in GENERAL layout.
    StorageImage,
    /// Read with `texture` / `texelFetch` through the pipeline's nearest, clamped sampler, in
    /// SHADER_READ_ONLY_OPTIMAL layout.
    SampledImage,
    /// Read with `imageLoad` on a `readonly uimageBuffer` (a storage texel buffer of RGBA32UI
    /// texels, whole buffer viewed): lavapipe fetches a texel per lane in one vector load, where an
    /// SSBO read of a non-constant index is a branchy scalar load per lane and component.
    TexelBuffer,
    /// Read through a `uniform` block: llvmpipe loads a uniform-buffer value at an offset it
    /// knows to be uniform (a constant) once for all lanes.
    UniformBuffer,
}

impl Binding {
    fn descriptor_type(self) -> vk::DescriptorType {
        match self {
            Binding::StorageBuffer => vk::DescriptorType::STORAGE_BUFFER,
            Binding::StorageImage => vk::DescriptorType::STORAGE_IMAGE,
            Binding::SampledImage => vk::DescriptorType::COMBINED_IMAGE_SAMPLER,
            Binding::TexelBuffer => vk::DescriptorType::STORAGE_TEXEL_BUFFER,
            Binding::UniformBuffer => vk::DescriptorType::UNIFORM_BUFFER,
        }
    }
}

/// Everything needed to build a [`ComputePipeline`]: its SPIR-V, constants, bindings and sets.
pub struct ComputeDesc<'a> {
    /// For object names in validation messages.
    pub name: &'a str,
    /// SPIR-V words of the compute shader (from [`crate::shaders`]).
    pub code: &'a [u32],
    /// Specialisation constants the shader is built with.
    pub spec: &'a SpecConstants,
    /// The bindings of set 0, in binding-number order.
    pub bindings: &'a [Binding],
    /// Bytes of the push-constant block (0 for none).
    pub push_constant_bytes: u32,
    /// Descriptor sets to allocate (one per frame slot, typically).
    pub sets: usize,
    /// Whether every subgroup must be full (REQUIRE_FULL_SUBGROUPS): for a shader whose work is
    /// cut into subgroups' shares. The context enables computeFullSubgroups where the device has
    /// it (`DeviceInfo::full_subgroups`).
    pub full_subgroups: bool,
}

/// A compute pipeline with its own set layout, pipeline layout and descriptor sets; destroyed on
/// drop.
pub struct ComputePipeline {
    ctx: Arc<Context>,
    bindings: Vec<Binding>,
    set_layout: vk::DescriptorSetLayout,
    layout: vk::PipelineLayout,
    pipeline: vk::Pipeline,
    pool: vk::DescriptorPool,
    sampler: vk::Sampler,
    sets: Vec<vk::DescriptorSet>,
    /// The views behind [`Binding::TexelBuffer`] bindings, destroyed with the pipeline.
    views: Vec<vk::BufferView>,
    push_constant_bytes: u32,
}

impl ComputePipeline {
    /// Builds the pipeline and allocates `desc.sets` descriptor sets of its layout.
    pub fn new(ctx: &Arc<Context>, desc: &ComputeDesc<'_>) -> Result<ComputePipeline> {
        let mut this = ComputePipeline {
            ctx: ctx.clone(),
            bindings: desc.bindings.to_vec(),
            set_layout: vk::DescriptorSetLayout::null(),
            layout: vk::PipelineLayout::null(),
            pipeline: vk::Pipeline::null(),
            pool: vk::DescriptorPool::null(),
            sampler: vk::Sampler::null(),
            sets: Vec::new(),
            views: Vec::new(),
            push_constant_bytes: desc.push_constant_bytes,
        };
        // On failure, dropping `this` destroys whatever was made (null handles are ignored).
        this.build(desc)?;
        Ok(this)
    }

    fn build(&mut self, desc: &ComputeDesc<'_>) -> Result<()> {
        let d = self.ctx.device();
        let layout_bindings: Vec<_> = desc
            .bindings
            .iter()
            .enumerate()
            .map(|(i, b)| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(i as u32)
                    .descriptor_type(b.descriptor_type())
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let info = vk::DescriptorSetLayoutCreateInfo::default().bindings(&layout_bindings);
        // SAFETY: a valid device and create-info.
        self.set_layout = unsafe { d.create_descriptor_set_layout(&info, None) }
            .map_err(vk_err("vkCreateDescriptorSetLayout"))?;
        let ranges = [vk::PushConstantRange {
            stage_flags: vk::ShaderStageFlags::COMPUTE,
            offset: 0,
            size: desc.push_constant_bytes,
        }];
        let set_layouts = [self.set_layout];
        let mut info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
        if desc.push_constant_bytes > 0 {
            info = info.push_constant_ranges(&ranges);
        }
        // SAFETY: a valid device and set layout.
        self.layout = unsafe { d.create_pipeline_layout(&info, None) }
            .map_err(vk_err("vkCreatePipelineLayout"))?;
        self.pipeline = pipeline::compute_pipeline(
            &self.ctx,
            desc.code,
            desc.spec,
            self.layout,
            desc.full_subgroups,
        )?;
        self.ctx.name_object(self.pipeline, desc.name);
        if desc.bindings.contains(&Binding::SampledImage) {
            let info = vk::SamplerCreateInfo::default()
                .mag_filter(vk::Filter::NEAREST)
                .min_filter(vk::Filter::NEAREST)
                .address_mode_u(vk::SamplerAddressMode::CLAMP_TO_EDGE)
                .address_mode_v(vk::SamplerAddressMode::CLAMP_TO_EDGE)
                .address_mode_w(vk::SamplerAddressMode::CLAMP_TO_EDGE);
            // SAFETY: a valid device and create-info.
            self.sampler =
                unsafe { d.create_sampler(&info, None) }.map_err(vk_err("vkCreateSampler"))?;
        }
        let sets = desc.sets.max(1) as u32;
        let sizes: Vec<_> = [
            Binding::StorageBuffer,
            Binding::StorageImage,
            Binding::SampledImage,
            Binding::TexelBuffer,
            Binding::UniformBuffer,
        ]
        .into_iter()
        .map(|kind| {
            let count = desc.bindings.iter().filter(|&&b| b == kind).count() as u32;
            (kind, count)
        })
        .filter(|&(_, count)| count > 0)
        .map(|(kind, count)| vk::DescriptorPoolSize {
            ty: kind.descriptor_type(),
            descriptor_count: count * sets,
        })
        .collect();
        if sizes.is_empty() {
            return Ok(());
        }
        let info = vk::DescriptorPoolCreateInfo::default()
            .max_sets(sets)
            .pool_sizes(&sizes);
        // SAFETY: a valid device and create-info.
        self.pool = unsafe { d.create_descriptor_pool(&info, None) }
            .map_err(vk_err("vkCreateDescriptorPool"))?;
        let layouts = vec![self.set_layout; sets as usize];
        let info = vk::DescriptorSetAllocateInfo::default()
            .descriptor_pool(self.pool)
            .set_layouts(&layouts);
        // SAFETY: the pool was sized for exactly these sets.
        self.sets = unsafe { d.allocate_descriptor_sets(&info) }
            .map_err(vk_err("vkAllocateDescriptorSets"))?;
        Ok(())
    }

    fn expect(&self, binding: u32, kind: Binding) {
        assert_eq!(
            self.bindings.get(binding as usize),
            Some(&kind),
            "binding {binding} of this pipeline"
        );
    }

    fn write(&self, set: usize, binding: u32, write: vk::WriteDescriptorSet<'_>) {
        let write = write
            .dst_set(self.sets[set])
            .dst_binding(binding)
            .descriptor_type(self.bindings[binding as usize].descriptor_type());
        // SAFETY: the set and the objects the write points at are alive; `&mut self` on the
        // callers keeps this from racing another update, and the caller binds only sets no
        // submission in flight uses (before the first frame, or after the slot's fence).
        unsafe { self.ctx.device().update_descriptor_sets(&[write], &[]) };
    }

    /// Points storage-buffer `binding` of set `set` at the whole of `buffer`.
    pub fn bind_buffer(&mut self, set: usize, binding: u32, buffer: &Buffer) {
        self.expect(binding, Binding::StorageBuffer);
        let info = [vk::DescriptorBufferInfo {
            buffer: buffer.raw,
            offset: 0,
            range: vk::WHOLE_SIZE,
        }];
        self.write(
            set,
            binding,
            vk::WriteDescriptorSet::default().buffer_info(&info),
        );
    }

    /// Points uniform-buffer `binding` of set `set` at the first `range` bytes of `buffer`
    /// (at most its size and the device's `maxUniformBufferRange`, which the plan checked).
    pub fn bind_uniform_buffer(&mut self, set: usize, binding: u32, buffer: &Buffer, range: u64) {
        self.expect(binding, Binding::UniformBuffer);
        let info = [vk::DescriptorBufferInfo {
            buffer: buffer.raw,
            offset: 0,
            range: range.min(buffer.size),
        }];
        self.write(
            set,
            binding,
            vk::WriteDescriptorSet::default().buffer_info(&info),
        );
    }

    /// Points storage-image `binding` of set `set` at `image` (used in GENERAL layout).
    pub fn bind_storage_image(&mut self, set: usize, binding: u32, image: &Image) {
        self.expect(binding, Binding::StorageImage);
        let info = [vk::DescriptorImageInfo {
            sampler: vk::Sampler::null(),
            image_view: image.view,
            image_layout: vk::ImageLayout::GENERAL,
        }];
        self.write(
            set,
            binding,
            vk::WriteDescriptorSet::default().image_info(&info),
        );
    }

    /// Points sampled-image `binding` of set `set` at `image` (in SHADER_READ_ONLY_OPTIMAL).
    pub fn bind_sampled_image(&mut self, set: usize, binding: u32, image: &Image) {
        self.expect(binding, Binding::SampledImage);
        let info = [vk::DescriptorImageInfo {
            sampler: self.sampler,
            image_view: image.view,
            image_layout: vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        }];
        self.write(
            set,
            binding,
            vk::WriteDescriptorSet::default().image_info(&info),
        );
    }

    /// Destroys the texel-buffer views made so far, before every binding is written again (a
    /// re-plan that replaced the buffers). The caller has waited for every submission that used
    /// the sets, and writes each texel binding again before the next.
    pub fn release_views(&mut self) {
        for view in self.views.drain(..) {
            // SAFETY: no pending submission uses the view (the caller waited), and the sets
            // that name it are written again before any use.
            unsafe { self.ctx.device().destroy_buffer_view(view, None) };
        }
    }

    /// Points texel-buffer `binding` of set `set` at the whole of `buffer`, viewed as RGBA32UI
    /// texels (the buffer's size a multiple of 16 bytes, created with STORAGE_TEXEL_BUFFER).
    /// Fails when the buffer holds more texels than the device's `maxTexelBufferElements`.
    pub fn bind_texel_buffer(&mut self, set: usize, binding: u32, buffer: &Buffer) -> Result<()> {
        self.expect(binding, Binding::TexelBuffer);
        let view = super::pipeline::texel_view(&self.ctx, buffer, "BVH or materials")?;
        self.views.push(view);
        let views = [view];
        self.write(
            set,
            binding,
            vk::WriteDescriptorSet::default().texel_buffer_view(&views),
        );
        Ok(())
    }

    /// Records a dispatch of `groups` work groups with set `set` bound and `push` as the
    /// push constants (exactly the block's size, or empty when it has none).
    pub fn dispatch(&self, rec: &mut Recording, set: usize, push: &[u8], groups: [u32; 3]) {
        assert_eq!(
            push.len() as u32,
            self.push_constant_bytes,
            "push-constant bytes"
        );
        let d = self.ctx.device();
        let cmd = rec.raw();
        // SAFETY: the buffer is recording; the pipeline, layout and set are alive as long as
        // `self`, which the caller keeps until the slot's fence; `push` matches the layout's range.
        unsafe {
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, self.pipeline);
            if !self.sets.is_empty() {
                d.cmd_bind_descriptor_sets(
                    cmd,
                    vk::PipelineBindPoint::COMPUTE,
                    self.layout,
                    0,
                    &[self.sets[set]],
                    &[],
                );
            }
            if !push.is_empty() {
                d.cmd_push_constants(cmd, self.layout, vk::ShaderStageFlags::COMPUTE, 0, push);
            }
            d.cmd_dispatch(cmd, groups[0], groups[1], groups[2]);
        }
    }
}

impl Drop for ComputePipeline {
    fn drop(&mut self) {
        let d = self.ctx.device();
        // SAFETY: the owner has waited for every submission that used the pipeline; null
        // handles are ignored by Vulkan.
        unsafe {
            d.destroy_descriptor_pool(self.pool, None);
            for &view in &self.views {
                d.destroy_buffer_view(view, None);
            }
            d.destroy_sampler(self.sampler, None);
            d.destroy_pipeline(self.pipeline, None);
            d.destroy_pipeline_layout(self.layout, None);
            d.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}
