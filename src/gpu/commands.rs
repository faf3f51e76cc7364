//! Command buffers in flight, each with its fence. Waiting on a fence has a time-out: a hung or
//! lost device becomes an error, never a hang.

use super::{vk_err, Context, GpuError, Result};
use ash::vk;
use std::sync::Arc;
use std::time::Duration;

/// How long one submission may take before lampa gives up on the device. Lavapipe renders a
/// large multisampled frame in seconds; two minutes means something is wrong.
pub const DEFAULT_FENCE_TIMEOUT: Duration = Duration::from_secs(120);

/// The environment variable that overrides [`DEFAULT_FENCE_TIMEOUT`], in milliseconds (for very
/// slow devices, or to test the time-out path).
pub const FENCE_TIMEOUT_VAR: &str = "LAMPA_FENCE_TIMEOUT_MS";

/// How long teardown waits for work still in flight after an error (a time-out included) before
/// it gives up and leaks the command buffers rather than free them under the GPU.
const DRAIN_TIMEOUT: Duration = Duration::from_secs(60);

/// The fence time-out in force: `LAMPA_FENCE_TIMEOUT_MS` if set to a number, else the default.
pub fn fence_timeout() -> Duration {
    std::env::var(FENCE_TIMEOUT_VAR)
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
        .map(Duration::from_millis)
        .unwrap_or(DEFAULT_FENCE_TIMEOUT)
}

/// One slot's command buffer while it records: [`Commands::begin`] returns it, passes record into
/// it, [`Commands::submit`] consumes it. Recording into a buffer that was not begun, or submitting
/// one twice, does not compile.
#[must_use = "a recording must be submitted"]
pub struct Recording {
    ctx: Arc<Context>,
    cmd: vk::CommandBuffer,
    slot: usize,
    /// The pool it came from, so `submit` refuses another `Commands`' recording.
    pool: vk::CommandPool,
}

impl Recording {
    /// The raw command buffer, for `vkCmd*` calls (which are unsafe: the caller keeps every
    /// object it records alive until the slot's fence).
    pub fn raw(&self) -> vk::CommandBuffer {
        self.cmd
    }

    /// The frame slot this recording belongs to.
    pub fn slot(&self) -> usize {
        self.slot
    }

    /// Records `dependency` unless it holds no barrier.
    pub fn barrier(&mut self, dependency: &vk::DependencyInfo<'_>) {
        if dependency.memory_barrier_count == 0
            && dependency.buffer_memory_barrier_count == 0
            && dependency.image_memory_barrier_count == 0
        {
            return;
        }
        // SAFETY: `cmd` is recording (a `Recording` exists only between begin and submit), and
        // the barrier's structures are borrowed for the call.
        unsafe {
            self.ctx
                .device()
                .cmd_pipeline_barrier2(self.cmd, dependency)
        };
    }

    /// Opens a debug label (shown in validation messages and captures) when validation is on.
    pub fn begin_label(&mut self, name: &str) {
        if let Some(utils) = self.ctx.debug_utils() {
            let name = std::ffi::CString::new(name).unwrap_or_default();
            let label = vk::DebugUtilsLabelEXT::default().label_name(&name);
            // SAFETY: `cmd` is recording; the label's name lives through the call.
            unsafe { utils.cmd_begin_debug_utils_label(self.cmd, &label) };
        }
    }

    /// Closes the label [`Recording::begin_label`] opened.
    pub fn end_label(&mut self) {
        if let Some(utils) = self.ctx.debug_utils() {
            // SAFETY: `cmd` is recording and a label is open (begin_label was called with the
            // same validation setting, which never changes for a context).
            unsafe { utils.cmd_end_debug_utils_label(self.cmd) };
        }
    }
}

/// A pool with `slots` primary command buffers, each guarded by a fence (created signalled, so
/// the first wait on a slot returns at once).
pub struct Commands {
    ctx: Arc<Context>,
    pool: vk::CommandPool,
    buffers: Vec<vk::CommandBuffer>,
    fences: Vec<vk::Fence>,
    /// Per slot, what was replaced while that slot's last submission may still use it: dropped
    /// once the slot's fence has signalled.
    retired: Vec<Vec<Box<dyn Send>>>,
    /// How long a wait on a slot's fence may take before it fails with [`GpuError::Timeout`] rather
    /// than hanging the process (`LAMPA_FENCE_TIMEOUT_MS`).
    pub timeout: Duration,
}

impl Commands {
    /// Creates a command pool with one primary command buffer and one signalled fence per frame
    /// slot.
    pub fn new(ctx: &Arc<Context>, slots: usize) -> Result<Commands> {
        let info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(ctx.queue_family())
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        // SAFETY: a valid device and create-info.
        let pool = unsafe { ctx.device().create_command_pool(&info, None) }
            .map_err(vk_err("vkCreateCommandPool"))?;
        let mut commands = Commands {
            ctx: ctx.clone(),
            pool,
            buffers: Vec::new(),
            fences: Vec::new(),
            retired: (0..slots).map(|_| Vec::new()).collect(),
            timeout: fence_timeout(),
        };
        let alloc = vk::CommandBufferAllocateInfo::default()
            .command_pool(pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(slots as u32);
        // SAFETY: the pool belongs to this device.
        match unsafe { ctx.device().allocate_command_buffers(&alloc) } {
            Ok(buffers) => {
                for (slot, &buffer) in buffers.iter().enumerate() {
                    ctx.name_object(buffer, &format!("command buffer of frame slot {slot}"));
                }
                commands.buffers = buffers
            }
            Err(e) => return Err(GpuError::from_vk("vkAllocateCommandBuffers", e)),
        }
        for _ in 0..slots {
            let info = vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED);
            // SAFETY: a valid device.
            match unsafe { ctx.device().create_fence(&info, None) } {
                Ok(fence) => commands.fences.push(fence),
                Err(e) => return Err(GpuError::from_vk("vkCreateFence", e)),
            }
        }
        Ok(commands)
    }

    /// Frame slots (frames that may be in flight at once).
    pub fn slots(&self) -> usize {
        self.buffers.len()
    }

    /// Keeps `resource` alive until slot `slot`'s current submission has finished: for a buffer or
    /// image that is replaced while a frame in flight may still read it.
    pub fn retire(&mut self, slot: usize, resource: Box<dyn Send>) {
        self.retired[slot].push(resource);
    }

    /// Waits for slot `slot`'s previous submission, frees what was retired on it, then starts
    /// recording into its buffer.
    pub fn begin(&mut self, slot: usize) -> Result<Recording> {
        self.wait(slot, "the previous frame")?;
        self.retired[slot].clear();
        let ctx = &self.ctx;
        let cmd = self.buffers[slot];
        // SAFETY: the fence wait above guarantees the buffer is no longer pending.
        unsafe {
            ctx.device()
                .reset_command_buffer(cmd, vk::CommandBufferResetFlags::empty())
                .map_err(vk_err("vkResetCommandBuffer"))?;
            let begin = vk::CommandBufferBeginInfo::default()
                .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
            ctx.device()
                .begin_command_buffer(cmd, &begin)
                .map_err(vk_err("vkBeginCommandBuffer"))?;
        }
        Ok(Recording {
            ctx: ctx.clone(),
            cmd,
            slot,
            pool: self.pool,
        })
    }

    /// Ends `recording` and submits it; its slot's fence signals when the GPU is done.
    pub fn submit(&self, recording: Recording) -> Result<()> {
        self.submit_with(recording, &[], &[])
    }

    /// [`Commands::submit`], waiting on `waits` first and signalling `signals` when done (a
    /// window's acquire and present semaphores).
    pub fn submit_with(
        &self,
        recording: Recording,
        waits: &[vk::SemaphoreSubmitInfo<'_>],
        signals: &[vk::SemaphoreSubmitInfo<'_>],
    ) -> Result<()> {
        assert!(
            recording.pool == self.pool,
            "a recording is submitted through the Commands that began it"
        );
        let ctx = &self.ctx;
        let cmd = recording.cmd;
        let fence = self.fences[recording.slot];
        // SAFETY: `cmd` is recording (a `Recording` exists only after begin) and `fence` is
        // signalled (begin waited on it).
        unsafe {
            ctx.device()
                .end_command_buffer(cmd)
                .map_err(vk_err("vkEndCommandBuffer"))?;
            ctx.device()
                .reset_fences(&[fence])
                .map_err(vk_err("vkResetFences"))?;
        }
        let buffers = [vk::CommandBufferSubmitInfo::default().command_buffer(cmd)];
        let submit = vk::SubmitInfo2::default()
            .wait_semaphore_infos(waits)
            .command_buffer_infos(&buffers)
            .signal_semaphore_infos(signals);
        ctx.submit(&[submit], fence)
    }

    /// Waits for slot `slot`'s last submission, or fails after `self.timeout`.
    pub fn wait(&self, slot: usize, what: &str) -> Result<()> {
        self.wait_for(slot, what, self.timeout)
    }

    fn wait_for(&self, slot: usize, what: &str, timeout: Duration) -> Result<()> {
        let ctx = &self.ctx;
        let nanos = u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX);
        // SAFETY: the fence belongs to this device.
        match unsafe {
            ctx.device()
                .wait_for_fences(&[self.fences[slot]], true, nanos)
        } {
            Ok(()) => Ok(()),
            Err(vk::Result::TIMEOUT) => Err(GpuError::Timeout {
                what: what.to_string(),
                seconds: timeout.as_secs_f64(),
            }),
            Err(e) => Err(GpuError::from_vk("vkWaitForFences", e)),
        }
    }

    /// Waits for every slot.
    pub fn wait_all(&self) -> Result<()> {
        (0..self.slots()).try_for_each(|slot| self.wait(slot, "the last frames"))
    }

    /// Waits for every slot with the long teardown time-out: after an error, before anything the
    /// GPU may still read is freed.
    pub fn drain(&self) -> Result<()> {
        (0..self.slots()).try_for_each(|slot| self.wait_for(slot, "teardown", DRAIN_TIMEOUT))
    }
}

impl Drop for Commands {
    fn drop(&mut self) {
        let ctx = &self.ctx;
        // A submission still pending would be freed under the GPU's feet: wait (bounded) first,
        // and if the GPU never finishes, leak the pool rather than free it in use.
        if self.drain().is_err() {
            return;
        }
        // SAFETY: every slot's fence has signalled; nothing is pending.
        unsafe {
            self.retired.clear();
            for fence in &self.fences {
                ctx.device().destroy_fence(*fence, None);
            }
            ctx.device().destroy_command_pool(self.pool, None);
        }
    }
}
