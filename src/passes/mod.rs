//! The render passes. Each pass is a file here; what it reads and writes is declared in the plan
//! (`plan::PassPlan::uses`), and the [`Tracker`] turns consecutive uses into barriers through the
//! one [`access`] table, so a pass records only its own work. Adding a pass is a new file, a
//! [`PassKind`] arm in [`build`] and an entry in the plan's pass list. Only this module and the
//! renderer join the Vulkan toolkit to the scene side.

pub mod access;
pub mod raster;
pub mod readback;
pub mod trace;

use crate::gpu::commands::Recording;
use crate::gpu::types::GpuFrame;
use crate::gpu::{Buffer, Context, Image, Result};
use crate::plan::{Access, Format, PassKind, PassPlan, Plan, ResourceId, Use};
use ash::vk;
use std::collections::BTreeMap;
use std::sync::Arc;

/// What changes from frame to frame, besides the light buffer.
pub struct FrameInput<'a> {
    /// The GPU frame slot this frame records into and reads back from.
    pub frame: &'a GpuFrame,
    /// Linear RGB the colour image is cleared to where no geometry is hit.
    pub background: [f32; 3],
}

/// One pass of the plan's list, ready to record.
pub trait Pass {
    /// Records the pass's work into `rec`. The barriers its declared uses need have been recorded
    /// before, and the label and timestamps around it.
    fn record(&self, rec: &mut Recording, resources: &Resources, input: &FrameInput<'_>);

    /// Points its descriptor sets at `resources` and takes `plan`'s size and the raster pass's
    /// `draws`, for a re-plan that keeps the pass (its pipeline) while buffers or images it reads
    /// may be new objects and the index buffer new triangles. The GPU is idle: no submission
    /// uses the sets.
    fn rebind(
        &mut self,
        plan: &Plan,
        resources: &Resources,
        draws: &[crate::plan::Draw],
    ) -> Result<()>;
}

/// Builds the implementation of `pass`.
pub fn build(
    ctx: &Arc<Context>,
    plan: &Plan,
    pass: &PassPlan,
    resources: &Resources,
    draws: &[crate::plan::Draw],
) -> Result<Box<dyn Pass>> {
    Ok(match pass.kind {
        PassKind::Raster => Box::new(raster::RasterPass::new(ctx, plan, pass, resources, draws)?),
        PassKind::GBuffer => Box::new(raster::RasterPass::new(ctx, plan, pass, resources, draws)?),
        PassKind::Trace | PassKind::HybridTrace => {
            Box::new(trace::TracePass::new(ctx, plan, pass, resources)?)
        }
        PassKind::Readback => Box::new(readback::ReadbackPass::new(pass)),
    })
}

/// Every buffer and image the plan allocated, by id; per-slot buffers once per frame slot.
#[derive(Default)]
pub struct Resources {
    buffers: BTreeMap<ResourceId, Vec<Buffer>>,
    images: BTreeMap<ResourceId, (Image, Format)>,
}

impl Resources {
    /// Registers the per-slot copies of buffer `id` (one copy if it is shared by all slots).
    pub fn insert_buffers(&mut self, id: ResourceId, copies: Vec<Buffer>) {
        self.buffers.insert(id, copies);
    }

    /// Takes the copies of buffer `id` out, to move them into another renderer's resources.
    pub fn take_buffers(&mut self, id: ResourceId) -> Option<Vec<Buffer>> {
        self.buffers.remove(&id)
    }

    /// Takes image `id` out, with its format (as [`Resources::take_buffers`]).
    pub fn take_image(&mut self, id: ResourceId) -> Option<(Image, Format)> {
        self.images.remove(&id)
    }

    /// Registers image `id` with its format, which decides its aspect and barrier layouts.
    pub fn insert_image(&mut self, id: ResourceId, image: Image, format: Format) {
        self.images.insert(id, (image, format));
    }

    /// Buffer `id` of frame slot `slot` (the one copy of a buffer that is not per slot). The plan
    /// that built the passes allocated every id they use, so a missing one is a bug.
    pub fn buffer(&self, id: ResourceId, slot: usize) -> &Buffer {
        let copies = self
            .buffers
            .get(&id)
            .unwrap_or_else(|| panic!("buffer {id:?} was not planned"));
        &copies[slot % copies.len()]
    }

    /// Buffer `id` of frame slot `slot`, for writing (as [`Resources::buffer`]).
    pub fn buffer_mut(&mut self, id: ResourceId, slot: usize) -> &mut Buffer {
        let copies = self
            .buffers
            .get_mut(&id)
            .unwrap_or_else(|| panic!("buffer {id:?} was not planned"));
        let n = copies.len();
        &mut copies[slot % n]
    }

    /// Image `id`. The plan allocated every image the passes use, so a missing one is a bug.
    pub fn image(&self, id: ResourceId) -> &Image {
        &self
            .images
            .get(&id)
            .unwrap_or_else(|| panic!("image {id:?} was not planned"))
            .0
    }

    /// What was created, as (id, bytes): buffers' sizes over all copies; images' texels as
    /// created (extent, samples, texel size). The device may pad an image's memory to its tiles
    /// ([`Resources::image_memory`]), which a plan made without a device cannot know.
    pub fn allocated(&self) -> Vec<(ResourceId, u64)> {
        let buffers = self
            .buffers
            .iter()
            .map(|(&id, b)| (id, b.iter().map(|b| b.size).sum()));
        let images = self.images.iter().map(|(&id, (i, format))| {
            let texels = u64::from(i.extent.width)
                * u64::from(i.extent.height)
                * u64::from(i.samples.as_raw());
            (id, texels * format.texel_bytes())
        });
        buffers.chain(images).collect()
    }

    /// The device memory each image was given (vkGetImageMemoryRequirements), padding included.
    pub fn image_memory(&self) -> Vec<(ResourceId, u64)> {
        self.images
            .iter()
            .map(|(&id, (i, _))| (id, i.memory_bytes))
            .collect()
    }
}

/// The last access to each resource, turned into barriers before each pass.
///
/// Images keep their state across frames (the next frame's first use waits for this frame's last
/// one on the same queue) but their contents are discarded: every frame writes them anew, so the
/// first write of a frame transitions from UNDEFINED. Buffers start each frame without GPU state:
/// the host's writes before a submission are visible to it, and the host reads per-slot buffers
/// only after the slot's fence.
#[derive(Default)]
pub struct Tracker {
    images: BTreeMap<ResourceId, Access>,
    fresh: Vec<ResourceId>,
    buffers: BTreeMap<ResourceId, Access>,
}

impl Tracker {
    /// Forgets the images not in `kept`, after a re-plan replaced them: a kept image's next
    /// first use still waits for its last use under the old plan.
    pub fn keep_images(&mut self, kept: &[ResourceId]) {
        self.images.retain(|id, _| kept.contains(id));
    }

    /// Starts a frame: every image's previous contents are treated as undefined, so its first
    /// barrier may discard them.
    pub fn begin_frame(&mut self, resources: &Resources) {
        self.fresh = resources.images.keys().copied().collect();
        self.buffers.clear();
    }

    /// Records the barriers `uses` need after what came before, and remembers them as the last.
    pub fn before(&mut self, rec: &mut Recording, resources: &Resources, uses: &[Use]) {
        let mut images = Vec::new();
        let mut buffers = Vec::new();
        for u in uses {
            let next = access::info(u.access);
            if let Some((image, format)) = resources.images.get(&u.resource) {
                let previous = self.images.insert(u.resource, u.access);
                let fresh = self.fresh.contains(&u.resource);
                self.fresh.retain(|&r| r != u.resource);
                let prev = previous.map(access::info);
                let discard = fresh && next.writes;
                let same_layout = prev.is_some_and(|p| p.layout == next.layout);
                if prev.is_some_and(|p| !p.writes) && !next.writes && same_layout {
                    continue; // read after read in the same layout
                }
                let (src_stage, src_access, old_layout) = match prev {
                    Some(p) => (
                        p.stage,
                        if p.writes {
                            p.access
                        } else {
                            vk::AccessFlags2::NONE
                        },
                        if discard {
                            vk::ImageLayout::UNDEFINED
                        } else {
                            p.layout
                        },
                    ),
                    None => (
                        vk::PipelineStageFlags2::NONE,
                        vk::AccessFlags2::NONE,
                        vk::ImageLayout::UNDEFINED,
                    ),
                };
                images.push(
                    vk::ImageMemoryBarrier2::default()
                        .src_stage_mask(src_stage)
                        .src_access_mask(src_access)
                        .dst_stage_mask(next.stage)
                        .dst_access_mask(next.access)
                        .old_layout(old_layout)
                        .new_layout(next.layout)
                        .image(image.raw)
                        .subresource_range(crate::gpu::memory::subresource_range(access::aspect(
                            *format,
                        ))),
                );
            } else {
                let previous = self.buffers.insert(u.resource, u.access);
                if let Some(p) = previous.map(access::info) {
                    if p.writes || next.writes {
                        let buffer = resources.buffer(u.resource, rec.slot());
                        buffers.push(buffer_barrier(buffer, p, next));
                    }
                }
            }
        }
        rec.barrier(
            &vk::DependencyInfo::default()
                .image_memory_barriers(&images)
                .buffer_memory_barriers(&buffers),
        );
    }

    /// After the last pass: makes what the GPU wrote into buffers the host reads visible to it.
    pub fn end_frame(&mut self, rec: &mut Recording, resources: &Resources, plan: &Plan) {
        let host = access::info(Access::HostRead);
        let barriers: Vec<_> = plan
            .buffers
            .iter()
            .filter(|b| b.accesses.contains(&Access::HostRead))
            .filter_map(|b| {
                let last = access::info(*self.buffers.get(&b.id)?);
                last.writes
                    .then(|| buffer_barrier(resources.buffer(b.id, rec.slot()), last, host))
            })
            .collect();
        rec.barrier(&vk::DependencyInfo::default().buffer_memory_barriers(&barriers));
    }
}

fn buffer_barrier(
    buffer: &Buffer,
    prev: access::AccessInfo,
    next: access::AccessInfo,
) -> vk::BufferMemoryBarrier2<'static> {
    vk::BufferMemoryBarrier2::default()
        .src_stage_mask(prev.stage)
        .src_access_mask(if prev.writes {
            prev.access
        } else {
            vk::AccessFlags2::NONE
        })
        .dst_stage_mask(next.stage)
        .dst_access_mask(next.access)
        .buffer(buffer.raw)
        .offset(0)
        .size(vk::WHOLE_SIZE)
}
