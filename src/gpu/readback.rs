//! Reading an image back to the host, as a headless renderer must: a copy of the OPTIMAL image
//! into a host buffer with an explicit row pitch, a TRANSFER->HOST barrier (the caller's), an
//! invalidate, then rows read by that pitch.

use super::commands::Recording;
use super::memory::Buffer;
use super::{Image, Result};
use ash::vk;

/// Bytes per RGBA32F texel.
pub const TEXEL_BYTES: u64 = 16;

/// Bytes per texel of the colour formats read back: RGBA32F, or four 8-bit channels
/// (R8G8B8A8_UNORM and _SRGB).
pub fn texel_bytes(format: vk::Format) -> u64 {
    match format {
        vk::Format::R8G8B8A8_UNORM | vk::Format::R8G8B8A8_SRGB => 4,
        _ => TEXEL_BYTES,
    }
}

/// Rows in the readback buffer are padded to a multiple of 256 bytes, the copy alignment real
/// GPUs prefer.
const ROW_ALIGN_BYTES: u64 = 256;

/// Texels per row in the readback buffer for texels of `texel_bytes`: the width rounded up to
/// 256 bytes. Rows are never assumed to be `width * texel_bytes` apart.
pub fn row_texels_of(width: u32, texel_bytes: u64) -> u32 {
    let per_row = (ROW_ALIGN_BYTES / texel_bytes).max(1) as u32;
    width.div_ceil(per_row) * per_row
}

/// Texels per row of an RGBA32F readback: the width rounded up to 16 texels (256 bytes).
pub fn row_texels(width: u32) -> u32 {
    row_texels_of(width, TEXEL_BYTES)
}

/// Bytes of a readback buffer for an image `width` x `height` of `texel_bytes` per texel, rows
/// padded to [`row_texels_of`].
pub fn buffer_bytes(width: u32, height: u32, texel_bytes: u64) -> u64 {
    u64::from(row_texels_of(width, texel_bytes)) * u64::from(height) * texel_bytes
}

/// A host-visible buffer of [`buffer_bytes`] for an RGBA32F image of `extent`, for copies outside
/// the renderer (whose readback buffers come from the plan).
pub fn buffer(ctx: &std::sync::Arc<super::Context>, extent: vk::Extent2D) -> Result<Buffer> {
    Buffer::new(
        ctx,
        "readback",
        buffer_bytes(extent.width, extent.height, TEXEL_BYTES),
        vk::BufferUsageFlags::TRANSFER_DST,
        gpu_allocator::MemoryLocation::GpuToCpu,
    )
}

/// Records the copy of `image` (in TRANSFER_SRC_OPTIMAL) into `buffer` (TRANSFER_DST, at least
/// [`buffer_bytes`] for the image's format). The caller makes the copy visible to the host before reading.
pub fn record_copy(rec: &mut Recording, image: &Image, buffer: &Buffer) {
    let texel = texel_bytes(image.format);
    assert!(buffer.size >= buffer_bytes(image.extent.width, image.extent.height, texel));
    let region = vk::BufferImageCopy {
        buffer_offset: 0,
        buffer_row_length: row_texels_of(image.extent.width, texel),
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

/// Packs the RGB of every texel of an 8-bit RGBA readback (R8G8B8A8_UNORM or _SRGB), row by row
/// at the padded pitch, into tightly packed RGB8 `out` (top row first): the bytes a PNG stores,
/// with no float round trip. Call only after the fence of the submission that recorded the copy.
pub fn read_rgb8(buffer: &Buffer, extent: vk::Extent2D, out: &mut [u8]) -> Result<()> {
    let bytes = buffer.read()?;
    let pitch = row_texels_of(extent.width, 4) as usize * 4;
    let width = extent.width as usize;
    for (y, row_out) in out.chunks_exact_mut(width * 3).enumerate() {
        let row = &bytes[y * pitch..y * pitch + width * 4];
        for (texel, px) in row.chunks_exact(4).zip(row_out.chunks_exact_mut(3)) {
            px.copy_from_slice(&texel[..3]);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_padded_to_256_bytes_for_either_texel_size() {
        assert_eq!(row_texels(1), 16);
        assert_eq!(row_texels_of(1, 4), 64);
        assert_eq!(row_texels_of(1280, 4), 1280);
        assert_eq!(row_texels_of(1281, 4), 1344);
        assert_eq!(buffer_bytes(3, 2, 4), 64 * 2 * 4);
        assert_eq!(buffer_bytes(3, 2, 16), 16 * 2 * 16);
    }
}
