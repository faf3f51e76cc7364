//! A small explicit-Vulkan toolkit on `ash`: instance and device, memory, command submission,
//! pipelines and readback. It knows nothing of scenes, lights or materials; `src/passes` and the
//! renderer join it to the scene side.

pub mod commands;
pub mod compute;
pub mod context;
pub mod memory;
pub mod pipeline;
pub mod readback;
pub mod timing;
pub mod types;
pub mod upload;

pub use commands::Recording;
pub use context::{Context, ContextOptions, DeviceInfo};
pub use memory::{Buffer, Image};

use ash::vk;

/// What can go wrong on the device side. Every variant is a runtime failure (exit status 1), and
/// its message says what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// The Vulkan loader library could not be loaded (the loader's reason).
    #[error(
        "cannot load the Vulkan loader: {0}. Install it with \
         `apt-get install libvulkan1 mesa-vulkan-drivers` (Mesa's lavapipe runs on any CPU)"
    )]
    Loader(String),
    /// No device supports Vulkan 1.3.
    #[error(
        "no Vulkan 1.3 device found. For a CPU device install Mesa's lavapipe: \
         `apt-get install mesa-vulkan-drivers`"
    )]
    NoDevice,
    /// [`ContextOptions::device`](crate::gpu::ContextOptions::device) matches no device.
    #[error("no Vulkan device matches `{wanted}`; `lampa info` lists them: {available}")]
    UnknownDevice {
        /// The device asked for.
        wanted: String,
        /// The devices there are, as a list for the message.
        available: String,
    },
    /// The chosen device lacks a feature or extension lampa needs.
    #[error(
        "the device `{device}` lacks {feature}, which lampa needs. Mesa's lavapipe \
         (`apt-get install mesa-vulkan-drivers`) has it"
    )]
    MissingFeature {
        /// The device's name.
        device: String,
        /// The missing feature, as Vulkan names it.
        feature: String,
    },
    /// Validation was asked for but the Khronos layer is not installed.
    #[error("the Khronos validation layer is not installed: `apt-get install vulkan-validationlayers` (asked for by LAMPA_VALIDATION=1)")]
    NoValidationLayer,
    /// On a CPU device such as lavapipe, device memory is host memory too: the message says so.
    #[error("out of device memory while allocating {what} ({bytes} bytes; on a CPU device such as lavapipe this is host memory): try a smaller image, fewer samples or a smaller mesh")]
    OutOfMemory {
        /// What was being allocated.
        what: String,
        /// Bytes asked for (0 when a Vulkan call, not an allocation, ran out).
        bytes: u64,
    },
    /// The driver ran out of host memory in the named call.
    #[error("out of host memory in {0}: try a smaller image, fewer samples or a smaller mesh")]
    OutOfHostMemory(String),
    /// A fence wait took longer than the time-out.
    #[error("the GPU did not finish {what} within {seconds} s (fence time-out); the device may be hung or far too slow for this scene: try a smaller image, or raise LAMPA_FENCE_TIMEOUT_MS")]
    Timeout {
        /// What the GPU was doing.
        what: String,
        /// The time-out that passed, in seconds.
        seconds: f64,
    },
    /// The device was lost during the named call.
    #[error("the Vulkan device was lost during {0} (a driver crash or reset); run again, and report it if it repeats")]
    DeviceLost(String),
    /// Any other failed Vulkan call.
    #[error("{call} failed: {result}")]
    Vulkan {
        /// The Vulkan function that failed.
        call: &'static str,
        /// What it returned.
        result: vk::Result,
    },
    /// gpu-allocator could not place an allocation.
    #[error("memory allocation for {what} failed: {message}")]
    Allocation {
        /// What was being allocated.
        what: String,
        /// gpu-allocator's reason.
        message: String,
    },
}

impl GpuError {
    /// Maps a `VkResult` of `call` to the error a user can act on.
    pub fn from_vk(call: &'static str, result: vk::Result) -> Self {
        match result {
            vk::Result::ERROR_DEVICE_LOST => GpuError::DeviceLost(call.to_string()),
            vk::Result::ERROR_OUT_OF_DEVICE_MEMORY => GpuError::OutOfMemory {
                what: call.to_string(),
                bytes: 0,
            },
            // Issue 15: host exhaustion was reported as device memory.
            vk::Result::ERROR_OUT_OF_HOST_MEMORY => GpuError::OutOfHostMemory(call.to_string()),
            result => GpuError::Vulkan { call, result },
        }
    }
}

/// `map_err` helper: `unsafe { device.create_x(..) }.map_err(vk_err("vkCreateX"))`.
pub(crate) fn vk_err(call: &'static str) -> impl Fn(vk::Result) -> GpuError {
    move |result| GpuError::from_vk(call, result)
}

/// The result of a GPU operation.
pub type Result<T, E = GpuError> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    /// Faults that lavapipe cannot be made to produce still map to messages that say what to do.
    #[test]
    fn device_faults_say_what_to_do() {
        let lost = GpuError::from_vk("vkQueueSubmit2", vk::Result::ERROR_DEVICE_LOST);
        assert!(matches!(lost, GpuError::DeviceLost(_)));
        assert!(lost.to_string().contains("run again"));
        let oom = GpuError::from_vk("vkAllocateMemory", vk::Result::ERROR_OUT_OF_DEVICE_MEMORY);
        assert!(oom.to_string().contains("smaller image"));
        let missing = GpuError::MissingFeature {
            device: "some GPU".into(),
            feature: "dynamicRendering".into(),
        };
        assert!(missing
            .to_string()
            .contains("apt-get install mesa-vulkan-drivers"));
    }
}
