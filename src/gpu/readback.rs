//! Reading an image back to the host, as a headless renderer must: a copy of the OPTIMAL image
//! into a host buffer with an explicit row pitch, a TRANSFER->HOST barrier (the caller's), an
//! invalidate, then rows read by that pitch.

use super::commands::Recording;
use super::memory::Buffer;
use super::{Image, Result};
use ash::vk;

/// Bytes per RGBA32F texel.
pub const TEXEL_BYTES: u64 = 16;

/// Texels per row in the readback buffer: the width rounded up to 16 texels (256 bytes), the copy
/// alignment real GPUs prefer. Rows are never assumed to be `width * 16` bytes apart.
pub fn row_texels(width: u32) -> u32 {
    width.div_ceil(16) * 16
}

/// Bytes of a readback buffer for an image `width` x `height`: rows padded to [`row_texels`].
pub fn buffer_bytes(width: u32, height: u32) -> u64 {
    u64::from(row_texels(width)) * u64::from(height) * TEXEL_BYTES
}

/// A host-visible buffer of [`buffer_bytes`] for `extent`, for copies outside the renderer (whose
/// readback buffers come from the plan).
pub fn buffer(ctx: &std::sync::Arc<super::Context>, extent: vk::Extent2D) -> Result<Buffer> {
    Buffer::new(
        ctx,
        "readback",
        buffer_bytes(extent.width, extent.height),
        vk::BufferUsageFlags::TRANSFER_DST,
        gpu_allocator::MemoryLocation::GpuToCpu,
    )
}

/// Records the copy of `image` (in TRANSFER_SRC_OPTIMAL) into `buffer` (TRANSFER_DST, at least
/// [`buffer_bytes`]). The caller makes the copy visible to the host before reading.
pub fn record_copy(rec: &mut Recording, image: &Image, buffer: &Buffer) {
    assert!(buffer.size >= buffer_bytes(image.extent.width, image.extent.height));
    let region = vk::BufferImageCopy {
        buffer_offset: 0,
        buffer_row_length: row_texels(image.extent.width),
        buffer_image_height: image.extent.height,
        image_subresource: vk::ImageSubresourceLayers {
            aspect_mask: vk::ImageAspectFlags::COLOR,
            mip_level: 0,
            base_array_layer: 0,
            layer_count: 1,
        },
        image_offset: vk::Offset3D::default(),
        image_extent: vk::Extent3D {
            width: image.extent.width,
            height: image.extent.height,
            depth: 1,
        },
    };
    // SAFETY: the buffer is recording, the image is in TRANSFER_SRC_OPTIMAL (the caller's
    // barrier) and the buffer is large enough for the padded rows (asserted above).
    unsafe {
        buffer.context().device().cmd_copy_image_to_buffer(
            rec.raw(),
            image.raw,
            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
            buffer.raw,
            &[region],
        );
    }
}

/// Reads the RGB of every texel, row by row at the padded pitch, into `out` (top row first).
/// Call only after the fence of the submission that recorded the copy has signalled.
pub fn read_rgb(buffer: &Buffer, extent: vk::Extent2D, out: &mut [glam::Vec3]) -> Result<()> {
    let bytes = buffer.read()?;
    let pitch = row_texels(extent.width) as usize * TEXEL_BYTES as usize;
    let width = extent.width as usize;
    for (y, row_out) in out.chunks_exact_mut(width).enumerate() {
        let row = &bytes[y * pitch..y * pitch + width * TEXEL_BYTES as usize];
        for (texel, px) in row
            .chunks_exact(TEXEL_BYTES as usize)
            .zip(row_out.iter_mut())
        {
            let rgba: [f32; 4] = bytemuck::pod_read_unaligned(texel);
            *px = glam::Vec3::new(rgba[0], rgba[1], rgba[2]);
        }
    }
    Ok(())
}
