//! GPU timestamps: a query pool with a few timestamps per frame slot. The GPU copies a slot's
//! results into that slot's host buffer at the end of its command buffer, and the host reads them
//! after the slot's fence: never `vkGetQueryPoolResults` in the frame loop, which on lavapipe
//! waits for the whole device and so serialises the frame slots.

use super::commands::Recording;
use super::{vk_err, Buffer, Context, Result};
use ash::vk;
use std::sync::Arc;

/// A timestamp query pool, one range of `per_slot` queries per frame slot, so a slot's timings can
/// be read once its fence has signalled without stalling the frames in flight.
pub struct Timestamps {
    ctx: Arc<Context>,
    pool: vk::QueryPool,
    per_slot: u32,
}

/// Bytes of one copied timestamp (`VK_QUERY_RESULT_64_BIT`).
pub const TIMESTAMP_BYTES: u64 = 8;

impl Timestamps {
    /// Creates the pool for `slots` frame slots of `per_slot` timestamps each.
    pub fn new(ctx: &Arc<Context>, slots: usize, per_slot: u32) -> Result<Timestamps> {
        let info = vk::QueryPoolCreateInfo::default()
            .query_type(vk::QueryType::TIMESTAMP)
            .query_count(slots as u32 * per_slot);
        // SAFETY: a valid device and create-info.
        let pool = unsafe { ctx.device().create_query_pool(&info, None) }
            .map_err(vk_err("vkCreateQueryPool"))?;
        ctx.name_object(pool, "timestamps");
        Ok(Timestamps {
            ctx: ctx.clone(),
            pool,
            per_slot,
        })
    }

    /// Timestamps each frame slot holds (two per timed pass: its start and end).
    pub fn per_slot(&self) -> u32 {
        self.per_slot
    }

    fn first(&self, rec: &Recording) -> u32 {
        rec.slot() as u32 * self.per_slot
    }

    /// Resets the recording's slot's queries; recorded first in its command buffer.
    pub fn reset(&self, rec: &mut Recording) {
        // SAFETY: the buffer is recording, outside any render pass; the range is this slot's.
        unsafe {
            self.ctx.device().cmd_reset_query_pool(
                rec.raw(),
                self.pool,
                self.first(rec),
                self.per_slot,
            )
        };
    }

    /// Writes timestamp `index` of the recording's slot once all work before it reached `stage`.
    pub fn write(&self, rec: &mut Recording, index: u32, stage: vk::PipelineStageFlags2) {
        assert!(
            index < self.per_slot,
            "timestamp {index} of {}",
            self.per_slot
        );
        // SAFETY: the buffer is recording and the query was reset earlier in it.
        unsafe {
            self.ctx.device().cmd_write_timestamp2(
                rec.raw(),
                stage,
                self.pool,
                self.first(rec) + index,
            )
        };
    }

    /// Copies the slot's timestamps into `buffer` (at least `per_slot * 8` bytes, TRANSFER_DST,
    /// host-visible) on the GPU, and makes them visible to the host after the fence. Record last.
    pub fn copy(&self, rec: &mut Recording, buffer: &Buffer) {
        assert!(buffer.size >= u64::from(self.per_slot) * TIMESTAMP_BYTES);
        // SAFETY: the buffer is recording, the queries were written earlier in it (WAIT makes the
        // copy wait for them), and `buffer` is large enough for `per_slot` 64-bit results.
        unsafe {
            self.ctx.device().cmd_copy_query_pool_results(
                rec.raw(),
                self.pool,
                self.first(rec),
                self.per_slot,
                buffer.raw,
                0,
                TIMESTAMP_BYTES,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        };
        // The copy is a transfer write (vkCmdCopyQueryPoolResults' synchronisation rules).
        let to_host = [vk::BufferMemoryBarrier2::default()
            .src_stage_mask(vk::PipelineStageFlags2::COPY)
            .src_access_mask(vk::AccessFlags2::TRANSFER_WRITE)
            .dst_stage_mask(vk::PipelineStageFlags2::HOST)
            .dst_access_mask(vk::AccessFlags2::HOST_READ)
            .buffer(buffer.raw)
            .offset(0)
            .size(vk::WHOLE_SIZE)];
        rec.barrier(&vk::DependencyInfo::default().buffer_memory_barriers(&to_host));
    }

    /// The timestamps `copy` put in `buffer`, in milliseconds since the first one. Call only after
    /// the fence of the submission that recorded the copy.
    pub fn read_ms(&self, buffer: &Buffer) -> Result<Vec<f64>> {
        let bytes = buffer.read()?;
        let n = self.per_slot as usize;
        let ticks: Vec<u64> = bytes[..n * TIMESTAMP_BYTES as usize]
            .chunks_exact(TIMESTAMP_BYTES as usize)
            .map(bytemuck::pod_read_unaligned)
            .collect();
        let period_ns = f64::from(self.ctx.limits().timestamp_period);
        Ok(ticks
            .iter()
            .map(|&t| t.wrapping_sub(ticks[0]) as f64 * period_ns * 1e-6)
            .collect())
    }
}

impl Drop for Timestamps {
    fn drop(&mut self) {
        // SAFETY: the owner has waited for every submission that used the pool.
        unsafe { self.ctx.device().destroy_query_pool(self.pool, None) };
    }
}
