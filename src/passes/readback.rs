//! The copy of the finished image into the slot's host-visible readback buffer, with the padded
//! row pitch `gpu::readback` reads it back by. Its source is whichever image the plan names
//! (the colour target, or the MSAA resolve); the barrier to the host follows from the plan.

use crate::gpu::commands::Recording;
use crate::gpu::readback;
use crate::passes::{FrameInput, Pass, Resources};
use crate::plan::{Access, PassPlan, Plan, ResourceId};

/// Copies the resolved colour image into the host-visible readback buffer of the frame slot, so the
/// host can read the frame once the slot's fence has signalled.
pub struct ReadbackPass {
    source: ResourceId,
    target: ResourceId,
}

impl ReadbackPass {
    /// The pass copies what it declares it reads into what it declares it writes.
    pub fn new(pass: &PassPlan) -> ReadbackPass {
        let find = |access| {
            pass.uses
                .iter()
                .find(|u| u.access == access)
                .map(|u| u.resource)
        };
        ReadbackPass {
            source: find(Access::TransferRead).unwrap_or(ResourceId::Colour),
            target: find(Access::TransferWrite).unwrap_or(ResourceId::Readback),
        }
    }
}

impl Pass for ReadbackPass {
    fn rebind(
        &mut self,
        _plan: &Plan,
        _resources: &Resources,
        _draws: &[crate::plan::Draw],
    ) -> crate::gpu::Result<()> {
        // It looks its image and buffer up while recording: nothing to point anew.
        Ok(())
    }

    fn record(&self, rec: &mut Recording, resources: &Resources, _input: &FrameInput<'_>) {
        let image = resources.image(self.source);
        let buffer = resources.buffer(self.target, rec.slot());
        readback::record_copy(rec, image, buffer);
    }
}
