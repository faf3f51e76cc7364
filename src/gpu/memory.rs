//! Buffers and images with their gpu-allocator memory. Each holds the context and frees itself on
//! drop; its owner drops it only once the GPU is done with it (after a fence wait).

use super::{vk_err, Context, GpuError, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;
use std::sync::Arc;

fn allocate(
    ctx: &Context,
    name: &str,
    requirements: vk::MemoryRequirements,
    location: MemoryLocation,
    linear: bool,
) -> Result<Allocation> {
    let mut allocator = ctx.allocator().lock().map_err(|_| GpuError::Allocation {
        what: name.to_string(),
        message: "the allocator lock was poisoned by an earlier panic".into(),
    })?;
    allocator
        .allocate(&AllocationCreateDesc {
            name,
            requirements,
            location,
            linear,
            allocation_scheme: AllocationScheme::GpuAllocatorManaged,
        })
        .map_err(|e| match e {
            gpu_allocator::AllocationError::OutOfMemory => GpuError::OutOfMemory {
                what: name.to_string(),
                bytes: requirements.size,
            },
            e => GpuError::Allocation {
                what: name.to_string(),
                message: e.to_string(),
            },
        })
}

fn free(ctx: &Context, allocation: Allocation) {
    if let Ok(mut allocator) = ctx.allocator().lock() {
        // Freeing only fails for an allocation this allocator did not make, which cannot happen.
        let _ = allocator.free(allocation);
    }
}

/// A Vulkan buffer with its gpu-allocator memory, both freed on drop.
pub struct Buffer {
    ctx: Arc<Context>,
    /// The Vulkan handle, for binding and copies; valid as long as this `Buffer` lives.
    pub raw: vk::Buffer,
    /// Size in bytes, as asked for (the allocation may be larger).
    pub size: u64,
    allocation: Option<Allocation>,
}

impl Buffer {
    /// Creates a buffer of `size` bytes with `usage`, named `name` in validation messages, in
    /// memory of the given location (host-visible for uploads and readback, device-local
    /// otherwise).
    pub fn new(
        ctx: &Arc<Context>,
        name: &str,
        size: u64,
        usage: vk::BufferUsageFlags,
        location: MemoryLocation,
    ) -> Result<Buffer> {
        let info = vk::BufferCreateInfo::default()
            .size(size.max(4))
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: a valid device and create-info.
        let raw =
            unsafe { ctx.device().create_buffer(&info, None) }.map_err(vk_err("vkCreateBuffer"))?;
        // SAFETY: `raw` was just created on this device.
        let requirements = unsafe { ctx.device().get_buffer_memory_requirements(raw) };
        let allocation = match allocate(ctx, name, requirements, location, true) {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: unused, unbound buffer.
                unsafe { ctx.device().destroy_buffer(raw, None) };
                return Err(e);
            }
        };
        // SAFETY: the allocation satisfies the buffer's requirements.
        let bound = unsafe {
            ctx.device()
                .bind_buffer_memory(raw, allocation.memory(), allocation.offset())
        };
        let buffer = Buffer {
            ctx: ctx.clone(),
            raw,
            size,
            allocation: Some(allocation),
        };
        if let Err(e) = bound {
            return Err(GpuError::from_vk("vkBindBufferMemory", e));
        }
        ctx.name_object(raw, name);
        Ok(buffer)
    }

    /// The context the buffer belongs to.
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// A host-visible buffer filled with `data`.
    pub fn with_data(
        ctx: &Arc<Context>,
        name: &str,
        data: &[u8],
        usage: vk::BufferUsageFlags,
    ) -> Result<Buffer> {
        let mut buffer = Buffer::new(
            ctx,
            name,
            data.len() as u64,
            usage,
            MemoryLocation::CpuToGpu,
        )?;
        buffer.write(0, data)?;
        Ok(buffer)
    }

    /// Copies `data` into a mapped buffer at `offset` and flushes it if the memory is not coherent.
    pub fn write(&mut self, offset: u64, data: &[u8]) -> Result<()> {
        let ctx = self.ctx.clone();
        let allocation = self.allocation.as_mut().expect("live buffer");
        let coherent = allocation
            .memory_properties()
            .contains(vk::MemoryPropertyFlags::HOST_COHERENT);
        let slice = allocation
            .mapped_slice_mut()
            .expect("write() is only called on host-visible buffers");
        let start = offset as usize;
        slice[start..start + data.len()].copy_from_slice(data);
        if !coherent {
            let range = self.mapped_range(offset, data.len() as u64);
            // SAFETY: the range lies inside this buffer's mapped allocation.
            unsafe { ctx.device().flush_mapped_memory_ranges(&[range]) }
                .map_err(vk_err("vkFlushMappedMemoryRanges"))?;
        }
        Ok(())
    }

    /// The mapped bytes, after invalidating them if the memory is not coherent, so that what the
    /// GPU wrote (made available by a TRANSFER->HOST barrier) is what the host reads.
    pub fn read(&self) -> Result<&[u8]> {
        let ctx = &self.ctx;
        let allocation = self.allocation.as_ref().expect("live buffer");
        if !allocation
            .memory_properties()
            .contains(vk::MemoryPropertyFlags::HOST_COHERENT)
        {
            let range = self.mapped_range(0, self.size);
            // SAFETY: the range lies inside this buffer's mapped allocation.
            unsafe { ctx.device().invalidate_mapped_memory_ranges(&[range]) }
                .map_err(vk_err("vkInvalidateMappedMemoryRanges"))?;
        }
        let slice = allocation
            .mapped_slice()
            .expect("read() is only called on host-visible buffers");
        Ok(&slice[..self.size as usize])
    }

    /// A range aligned to `nonCoherentAtomSize`, as flush and invalidate require
    /// (VUID-VkMappedMemoryRange-offset-00687, -size-01390).
    fn mapped_range(&self, offset: u64, size: u64) -> vk::MappedMemoryRange<'static> {
        let allocation = self.allocation.as_ref().expect("live buffer");
        let atom = self.ctx.limits().non_coherent_atom_size.max(1);
        let start = allocation.offset() + offset;
        let aligned_start = start / atom * atom;
        // gpu-allocator's blocks are whole mebibytes, so rounding the end up stays inside one.
        let end = (start + size).div_ceil(atom) * atom;
        // SAFETY: the memory handle is only passed on, never freed here.
        let memory = unsafe { allocation.memory() };
        vk::MappedMemoryRange::default()
            .memory(memory)
            .offset(aligned_start)
            .size(end - aligned_start)
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        // SAFETY: the owner guarantees the GPU no longer uses the buffer.
        unsafe { self.ctx.device().destroy_buffer(self.raw, None) };
        if let Some(allocation) = self.allocation.take() {
            free(&self.ctx, allocation);
        }
    }
}

/// A 2D Vulkan image with one view and its gpu-allocator memory, all freed on drop.
pub struct Image {
    ctx: Arc<Context>,
    /// The Vulkan image handle, for barriers and copies.
    pub raw: vk::Image,
    /// A view of the whole image (one mip level, one layer), for attachments and descriptors.
    pub view: vk::ImageView,
    /// The image's format.
    pub format: vk::Format,
    /// Size in pixels.
    pub extent: vk::Extent2D,
    /// Samples per pixel (more than one for a multisampled attachment).
    pub samples: vk::SampleCountFlags,
    /// The bytes the device asked for (vkGetImageMemoryRequirements), alignment padding included.
    pub memory_bytes: u64,
    allocation: Option<Allocation>,
}

impl Image {
    /// A 2D, single-mip, device-local image in OPTIMAL tiling with a view of `aspect`.
    pub fn new(
        ctx: &Arc<Context>,
        name: &str,
        extent: vk::Extent2D,
        format: vk::Format,
        samples: vk::SampleCountFlags,
        usage: vk::ImageUsageFlags,
        aspect: vk::ImageAspectFlags,
    ) -> Result<Image> {
        let info = vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_2D)
            .format(format)
            .extent(vk::Extent3D {
                width: extent.width,
                height: extent.height,
                depth: 1,
            })
            .mip_levels(1)
            .array_layers(1)
            .samples(samples)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE)
            .initial_layout(vk::ImageLayout::UNDEFINED);
        // SAFETY: a valid device and create-info.
        let raw =
            unsafe { ctx.device().create_image(&info, None) }.map_err(vk_err("vkCreateImage"))?;
        // SAFETY: `raw` was just created on this device.
        let requirements = unsafe { ctx.device().get_image_memory_requirements(raw) };
        let allocation = match allocate(ctx, name, requirements, MemoryLocation::GpuOnly, false) {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: unused, unbound image.
                unsafe { ctx.device().destroy_image(raw, None) };
                return Err(e);
            }
        };
        let mut image = Image {
            ctx: ctx.clone(),
            raw,
            view: vk::ImageView::null(),
            format,
            extent,
            samples,
            memory_bytes: requirements.size,
            allocation: Some(allocation),
        };
        let allocation = image.allocation.as_ref().expect("just set");
        // SAFETY: the allocation satisfies the image's requirements.
        if let Err(e) = unsafe {
            ctx.device()
                .bind_image_memory(raw, allocation.memory(), allocation.offset())
        } {
            return Err(GpuError::from_vk("vkBindImageMemory", e));
        }
        // A view is only valid for usages that read or write through one
        // (VUID-VkImageViewCreateInfo-image-04441); a transfer-only image gets none.
        let viewable = vk::ImageUsageFlags::SAMPLED
            | vk::ImageUsageFlags::STORAGE
            | vk::ImageUsageFlags::COLOR_ATTACHMENT
            | vk::ImageUsageFlags::DEPTH_STENCIL_ATTACHMENT
            | vk::ImageUsageFlags::INPUT_ATTACHMENT;
        if usage.intersects(viewable) {
            let view_info = vk::ImageViewCreateInfo::default()
                .image(raw)
                .view_type(vk::ImageViewType::TYPE_2D)
                .format(format)
                .subresource_range(subresource_range(aspect));
            // SAFETY: a bound image of this device.
            image.view = unsafe { ctx.device().create_image_view(&view_info, None) }
                .map_err(vk_err("vkCreateImageView"))?;
        }
        ctx.name_object(raw, name);
        if image.view != vk::ImageView::null() {
            ctx.name_object(image.view, &format!("{name} view"));
        }
        Ok(image)
    }
}

impl Drop for Image {
    fn drop(&mut self) {
        // SAFETY: the owner guarantees the GPU no longer uses the image; a null view is ignored.
        unsafe {
            self.ctx.device().destroy_image_view(self.view, None);
            self.ctx.device().destroy_image(self.raw, None);
        }
        if let Some(allocation) = self.allocation.take() {
            free(&self.ctx, allocation);
        }
    }
}

/// The range of one mip level and one layer of `aspect`: all lampa's images have.
pub fn subresource_range(aspect: vk::ImageAspectFlags) -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange {
        aspect_mask: aspect,
        base_mip_level: 0,
        level_count: 1,
        base_array_layer: 0,
        layer_count: 1,
    }
}
