//! The one upload path: every initial buffer's bytes go through one staging buffer, one command
//! buffer and one submission, and the call returns when the copies are visible to all later work.

use super::commands::Commands;
use super::{Buffer, Context, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;
use std::sync::Arc;

/// Copies each `data` into its device-local `buffer` (TRANSFER_DST, at least as large).
pub fn upload_all(ctx: &Arc<Context>, uploads: &[(&Buffer, &[u8])]) -> Result<()> {
    if uploads.is_empty() {
        return Ok(());
    }
    // 16-byte aligned offsets keep every region aligned for any element type.
    let mut offsets = Vec::with_capacity(uploads.len());
    let mut total = 0u64;
    for (_, data) in uploads {
        offsets.push(total);
        total += (data.len() as u64).div_ceil(16) * 16;
    }
    let mut staging = Buffer::new(
        ctx,
        "staging",
        total.max(4),
        vk::BufferUsageFlags::TRANSFER_SRC,
        MemoryLocation::CpuToGpu,
    )?;
    for ((_, data), &offset) in uploads.iter().zip(&offsets) {
        staging.write(offset, data)?;
    }
    let mut commands = Commands::new(ctx, 1)?;
    let mut rec = commands.begin(0)?;
    rec.begin_label("upload");
    for ((buffer, data), &offset) in uploads.iter().zip(&offsets) {
        assert!(
            data.len() as u64 <= buffer.size,
            "upload larger than its buffer"
        );
        if data.is_empty() {
            continue;
        }
        let region = vk::BufferCopy {
            src_offset: offset,
            dst_offset: 0,
            size: data.len() as u64,
        };
        // SAFETY: the buffer is recording; both buffers are alive until the wait below, and the
        // region lies inside both (asserted above, and `staging` was sized from the offsets).
        unsafe {
            ctx.device()
                .cmd_copy_buffer(rec.raw(), staging.raw, buffer.raw, &[region])
        };
    }
    // Later work on the queue reads vertices, indices and storage buffers: make the copies
    // visible to every stage.
    let barrier = [vk::MemoryBarrier2::default()
        .src_stage_mask(vk::PipelineStageFlags2::COPY)
        .src_access_mask(vk::AccessFlags2::TRANSFER_WRITE)
        .dst_stage_mask(vk::PipelineStageFlags2::ALL_COMMANDS)
        .dst_access_mask(vk::AccessFlags2::MEMORY_READ)];
    rec.barrier(&vk::DependencyInfo::default().memory_barriers(&barrier));
    rec.end_label();
    commands.submit(rec)?;
    commands.wait(0, "the upload")?;
    Ok(())
}
