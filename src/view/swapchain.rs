//! The window's surface and swapchain on ash: creation for the window's current size, recreation
//! on resize and on `OUT_OF_DATE`/`SUBOPTIMAL`, acquire and present, and the blit of the
//! renderer's finished image into the acquired image (the renderer stays the one source of
//! pixels; this only copies and converts its image).

use crate::gpu::{Context, GpuError, Image, Recording};
use crate::renderer::Present;
use crate::scene::Encoding;
use ash::vk;
use raw_window_handle::{RawDisplayHandle, RawWindowHandle};
use std::sync::Arc;

/// How frames are handed to the display (`--present`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PresentMode {
    /// Waits for vertical blank; every driver has it (the default).
    #[default]
    Fifo,
    /// Replaces the queued image at each frame: no tearing, no waiting.
    Mailbox,
    /// No waiting at all; may tear.
    Immediate,
}

impl PresentMode {
    fn vk(self) -> vk::PresentModeKHR {
        match self {
            PresentMode::Fifo => vk::PresentModeKHR::FIFO,
            PresentMode::Mailbox => vk::PresentModeKHR::MAILBOX,
            PresentMode::Immediate => vk::PresentModeKHR::IMMEDIATE,
        }
    }
}

/// The formats the swapchain may take, best first, for an encoding: an `_SRGB` format makes the
/// blit encode linear radiance to sRGB (as `output.encoding = "srgb"` asks); a `_UNORM` one
/// stores it as computed (`"linear"`).
pub fn preferred_formats(encoding: Encoding) -> [vk::Format; 2] {
    match encoding {
        Encoding::Srgb => [vk::Format::B8G8R8A8_SRGB, vk::Format::R8G8B8A8_SRGB],
        Encoding::Linear => [vk::Format::B8G8R8A8_UNORM, vk::Format::R8G8B8A8_UNORM],
    }
}

/// The surface, destroyed before the context's instance (it holds the context).
pub struct Surface {
    /// Keeps the instance alive until the surface is destroyed.
    _ctx: Arc<Context>,
    loader: ash::khr::surface::Instance,
    raw: vk::SurfaceKHR,
}

impl Surface {
    /// Creates the surface of a window and checks that the context's queue can present to it.
    pub fn new(
        ctx: &Arc<Context>,
        display: RawDisplayHandle,
        window: RawWindowHandle,
    ) -> Result<Surface, GpuError> {
        // SAFETY: the handles come from a live winit window, which outlives the surface (the
        // view drops the surface first); the instance enabled the extensions ash-window asked for.
        let raw = unsafe {
            ash_window::create_surface(ctx.entry(), ctx.instance(), display, window, None)
        }
        .map_err(|e| GpuError::from_vk("vkCreate*SurfaceKHR", e))?;
        let loader = ash::khr::surface::Instance::new(ctx.entry(), ctx.instance());
        let surface = Surface {
            _ctx: ctx.clone(),
            loader,
            raw,
        };
        // SAFETY: the physical device and surface belong to this instance.
        let supported = unsafe {
            surface.loader.get_physical_device_surface_support(
                ctx.physical_device(),
                ctx.queue_family(),
                raw,
            )
        }
        .map_err(|e| GpuError::from_vk("vkGetPhysicalDeviceSurfaceSupportKHR", e))?;
        if !supported {
            return Err(GpuError::MissingFeature {
                device: ctx.info().name.clone(),
                feature: "presentation to this window from its graphics queue".into(),
            });
        }
        Ok(surface)
    }
}

impl Drop for Surface {
    fn drop(&mut self) {
        // SAFETY: the swapchain made from it is gone (it borrows the surface).
        unsafe { self.loader.destroy_surface(self.raw, None) };
    }
}

/// The swapchain, its images and the semaphores of presentation: one acquire semaphore per
/// frame slot of the renderer, one render-finished semaphore per image (a present semaphore can
/// be reused only once its image is acquired again, as the swapchain guide of the Vulkan docs
/// explains). An acquire semaphore belongs to a slot: it is signalled again only after the
/// slot's fence has been waited, which proves the submission that waited on it complete.
pub struct Swapchain {
    ctx: Arc<Context>,
    loader: ash::khr::swapchain::Device,
    raw: vk::SwapchainKHR,
    images: Vec<vk::Image>,
    /// The size of the images.
    pub extent: vk::Extent2D,
    /// Their format.
    pub format: vk::Format,
    /// The encoding the format was chosen for.
    pub encoding: Encoding,
    acquired: Vec<vk::Semaphore>,
    finished: Vec<vk::Semaphore>,
}

/// One acquired image, ready to be written by a frame and then presented.
pub struct Acquired {
    /// Its index among the swapchain's images.
    pub index: u32,
    /// Whether the swapchain no longer matches the surface exactly (recreate after presenting).
    pub suboptimal: bool,
    semaphore: vk::Semaphore,
}

impl Swapchain {
    /// Creates a swapchain of `size` (clamped to what the surface allows), replacing `old`.
    pub fn new(
        ctx: &Arc<Context>,
        surface: &Surface,
        size: (u32, u32),
        mode: PresentMode,
        encoding: Encoding,
        old: Option<Swapchain>,
        frames_in_flight: usize,
    ) -> Result<Swapchain, GpuError> {
        let pd = ctx.physical_device();
        let err = |call| move |e| GpuError::from_vk(call, e);
        // SAFETY: a query of a surface of this instance on its physical device.
        let caps = unsafe {
            surface
                .loader
                .get_physical_device_surface_capabilities(pd, surface.raw)
        }
        .map_err(err("vkGetPhysicalDeviceSurfaceCapabilitiesKHR"))?;
        // SAFETY: as above.
        let formats = unsafe {
            surface
                .loader
                .get_physical_device_surface_formats(pd, surface.raw)
        }
        .map_err(err("vkGetPhysicalDeviceSurfaceFormatsKHR"))?;
        // SAFETY: as above.
        let modes = unsafe {
            surface
                .loader
                .get_physical_device_surface_present_modes(pd, surface.raw)
        }
        .map_err(err("vkGetPhysicalDeviceSurfacePresentModesKHR"))?;
        let blit_dst = |f: vk::Format| {
            // SAFETY: a format query of this physical device.
            let props = unsafe { ctx.instance().get_physical_device_format_properties(pd, f) };
            props
                .optimal_tiling_features
                .contains(vk::FormatFeatureFlags::BLIT_DST)
        };
        let format = preferred_formats(encoding)
            .into_iter()
            .find(|f| {
                formats
                    .iter()
                    .any(|s| s.format == *f && s.color_space == vk::ColorSpaceKHR::SRGB_NONLINEAR)
                    && blit_dst(*f)
            })
            .ok_or_else(|| GpuError::MissingFeature {
                device: ctx.info().name.clone(),
                feature: format!(
                    "a B8G8R8A8 or R8G8B8A8 {} swapchain format that can be blitted to",
                    if encoding == Encoding::Srgb {
                        "SRGB"
                    } else {
                        "UNORM"
                    }
                ),
            })?;
        if !caps
            .supported_usage_flags
            .contains(vk::ImageUsageFlags::TRANSFER_DST)
        {
            return Err(GpuError::MissingFeature {
                device: ctx.info().name.clone(),
                feature: "swapchain images that can be copied into (TRANSFER_DST)".into(),
            });
        }
        // FIFO is always there (VUID-VkSwapchainCreateInfoKHR-presentMode-01281 asks for one of
        // the surface's modes); a mode the surface lacks falls back to it, with a note.
        let present_mode = if modes.contains(&mode.vk()) {
            mode.vk()
        } else {
            log::warn!("present mode {mode:?} is not offered by this surface; using FIFO");
            vk::PresentModeKHR::FIFO
        };
        // A current extent of u32::MAX means the window takes the swapchain's size.
        let extent = if caps.current_extent.width != u32::MAX {
            caps.current_extent
        } else {
            vk::Extent2D {
                width: size
                    .0
                    .clamp(caps.min_image_extent.width, caps.max_image_extent.width),
                height: size
                    .1
                    .clamp(caps.min_image_extent.height, caps.max_image_extent.height),
            }
        };
        let mut count = caps.min_image_count + 1;
        if caps.max_image_count > 0 {
            count = count.min(caps.max_image_count);
        }
        let loader = ash::khr::swapchain::Device::new(ctx.instance(), ctx.device());
        let old_raw = old.as_ref().map_or(vk::SwapchainKHR::null(), |o| o.raw);
        let info = vk::SwapchainCreateInfoKHR::default()
            .surface(surface.raw)
            .min_image_count(count)
            .image_format(format)
            .image_color_space(vk::ColorSpaceKHR::SRGB_NONLINEAR)
            .image_extent(extent)
            .image_array_layers(1)
            .image_usage(vk::ImageUsageFlags::TRANSFER_DST)
            .image_sharing_mode(vk::SharingMode::EXCLUSIVE)
            .pre_transform(caps.current_transform)
            .composite_alpha(vk::CompositeAlphaFlagsKHR::OPAQUE)
            .present_mode(present_mode)
            .clipped(true)
            .old_swapchain(old_raw);
        // SAFETY: the surface is live and supported by the queue family; `old` is idle (the
        // caller waited for the device before recreating).
        let raw =
            unsafe { loader.create_swapchain(&info, None) }.map_err(err("vkCreateSwapchainKHR"))?;
        // The old swapchain retires now; its images and semaphores go with it.
        drop(old);
        let mut swapchain = Swapchain {
            ctx: ctx.clone(),
            loader,
            raw,
            images: Vec::new(),
            extent,
            format,
            encoding,
            acquired: Vec::new(),
            finished: Vec::new(),
        };
        // SAFETY: a swapchain of this device.
        swapchain.images = unsafe { swapchain.loader.get_swapchain_images(raw) }
            .map_err(err("vkGetSwapchainImagesKHR"))?;
        for (i, &image) in swapchain.images.iter().enumerate() {
            ctx.name_object(image, &format!("swapchain image {i}"));
        }
        let semaphore = || {
            // SAFETY: a valid device.
            unsafe {
                ctx.device()
                    .create_semaphore(&vk::SemaphoreCreateInfo::default(), None)
            }
            .map_err(err("vkCreateSemaphore"))
        };
        for _ in 0..frames_in_flight.max(1) {
            let s = semaphore()?;
            swapchain.acquired.push(s);
        }
        for _ in 0..swapchain.images.len() {
            let s = semaphore()?;
            swapchain.finished.push(s);
        }
        Ok(swapchain)
    }

    /// Acquires the next image for the frame that goes into the renderer's frame slot `slot`,
    /// signalling that slot's semaphore. The caller has waited for the slot's previous
    /// submission ([`crate::Renderer::reclaim`]) first. `Ok(None)`: the swapchain is out of
    /// date (recreate it, render nothing this time).
    pub fn acquire(&mut self, slot: usize) -> Result<Option<Acquired>, GpuError> {
        let semaphore = self.acquired[slot % self.acquired.len()];
        let timeout = crate::gpu::commands::fence_timeout();
        let nanos = u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX);
        // SAFETY: the semaphore is unsignalled and no wait on it is pending: the only
        // submission that waits on it is the slot's, whose fence the caller waited (an acquire
        // that failed signalled nothing, and a successful one is always followed by that
        // slot's submission).
        match unsafe {
            self.loader
                .acquire_next_image(self.raw, nanos, semaphore, vk::Fence::null())
        } {
            Ok((index, suboptimal)) => Ok(Some(Acquired {
                index,
                suboptimal,
                semaphore,
            })),
            Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => Ok(None),
            Err(vk::Result::TIMEOUT | vk::Result::NOT_READY) => Err(GpuError::Timeout {
                what: "a swapchain image".into(),
                seconds: timeout.as_secs_f64(),
            }),
            Err(e) => Err(GpuError::from_vk("vkAcquireNextImageKHR", e)),
        }
    }

    /// The blit that a frame records for `acquired`.
    pub fn blit(&self, acquired: &Acquired) -> Blit {
        Blit {
            ctx: self.ctx.clone(),
            image: self.images[acquired.index as usize],
            extent: self.extent,
            wait: acquired.semaphore,
            signal: self.finished[acquired.index as usize],
        }
    }

    /// Presents `acquired` after the frame that blitted into it. `Ok(false)`: out of date or
    /// suboptimal, recreate.
    pub fn present(&self, acquired: &Acquired) -> Result<bool, GpuError> {
        let waits = [self.finished[acquired.index as usize]];
        let swapchains = [self.raw];
        let indices = [acquired.index];
        let info = vk::PresentInfoKHR::default()
            .wait_semaphores(&waits)
            .swapchains(&swapchains)
            .image_indices(&indices);
        match self.ctx.present(&self.loader, &info) {
            Ok(suboptimal) => Ok(!suboptimal && !acquired.suboptimal),
            Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => Ok(false),
            Err(e) => Err(GpuError::from_vk("vkQueuePresentKHR", e)),
        }
    }
}

impl Drop for Swapchain {
    fn drop(&mut self) {
        // SAFETY: nothing of ours is in flight: every drop and recreation follows a device wait
        // (the view waits before dropping; `new` receives an idle old swapchain).
        unsafe {
            let _ = self.ctx.wait_idle();
            for &s in self.acquired.iter().chain(&self.finished) {
                self.ctx.device().destroy_semaphore(s, None);
            }
            self.loader.destroy_swapchain(self.raw, None);
        }
    }
}

/// The copy of a frame's finished image into one swapchain image, recorded by the renderer after
/// the frame's passes (see [`Present`]).
pub struct Blit {
    ctx: Arc<Context>,
    image: vk::Image,
    extent: vk::Extent2D,
    wait: vk::Semaphore,
    signal: vk::Semaphore,
}

fn colour_range() -> vk::ImageSubresourceRange {
    crate::gpu::memory::subresource_range(vk::ImageAspectFlags::COLOR)
}

/// A barrier on the whole colour image `image`: from `(stage, access, layout)` to the second.
fn barrier(
    image: vk::Image,
    (src_stage, src_access, old): (vk::PipelineStageFlags2, vk::AccessFlags2, vk::ImageLayout),
    (dst_stage, dst_access, new): (vk::PipelineStageFlags2, vk::AccessFlags2, vk::ImageLayout),
) -> vk::ImageMemoryBarrier2<'static> {
    vk::ImageMemoryBarrier2::default()
        .src_stage_mask(src_stage)
        .src_access_mask(src_access)
        .dst_stage_mask(dst_stage)
        .dst_access_mask(dst_access)
        .old_layout(old)
        .new_layout(new)
        .image(image)
        .subresource_range(colour_range())
}

impl Present for Blit {
    fn record(&mut self, rec: &mut Recording, source: &Image) {
        use vk::{AccessFlags2 as A, ImageLayout as L, PipelineStageFlags2 as S};
        // The source's last writer (colour attachment or compute) was made visible to the
        // readback's COPY stage only; the blit reads in the BLIT stage, so it gets its own
        // dependency on everything before it. The swapchain image's contents are discarded
        // (UNDEFINED): its wait on the acquire semaphore is at BLIT, which this barrier chains.
        let before = [
            barrier(
                source.raw,
                (S::ALL_COMMANDS, A::MEMORY_WRITE, L::TRANSFER_SRC_OPTIMAL),
                (S::BLIT, A::TRANSFER_READ, L::TRANSFER_SRC_OPTIMAL),
            ),
            barrier(
                self.image,
                (S::BLIT, A::NONE, L::UNDEFINED),
                (S::BLIT, A::TRANSFER_WRITE, L::TRANSFER_DST_OPTIMAL),
            ),
        ];
        rec.barrier(&vk::DependencyInfo::default().image_memory_barriers(&before));
        let layers = vk::ImageSubresourceLayers {
            aspect_mask: vk::ImageAspectFlags::COLOR,
            mip_level: 0,
            base_array_layer: 0,
            layer_count: 1,
        };
        let corner = |e: vk::Extent2D| {
            [
                vk::Offset3D::default(),
                vk::Offset3D {
                    x: e.width as i32,
                    y: e.height as i32,
                    z: 1,
                },
            ]
        };
        let region = vk::ImageBlit2::default()
            .src_subresource(layers)
            .src_offsets(corner(source.extent))
            .dst_subresource(layers)
            .dst_offsets(corner(self.extent));
        let regions = [region];
        // NEAREST: the renderer renders at the swapchain's size, so the blit only converts
        // (float to 8-bit, sRGB-encoding for an _SRGB target); linear filtering of RGBA32F is
        // optional in Vulkan.
        let info = vk::BlitImageInfo2::default()
            .src_image(source.raw)
            .src_image_layout(L::TRANSFER_SRC_OPTIMAL)
            .dst_image(self.image)
            .dst_image_layout(L::TRANSFER_DST_OPTIMAL)
            .regions(&regions)
            .filter(vk::Filter::NEAREST);
        // SAFETY: both images are live until the frame's fence (the renderer's image is its own;
        // the swapchain is not recreated before the device is idle), in the layouts named.
        unsafe { self.ctx.device().cmd_blit_image2(rec.raw(), &info) };
        // The source goes back as it came: the next frame's first write waits on the COPY stage
        // of the readback, and this chains the blit's read into that wait. The swapchain image
        // goes to the presentation engine, ordered by the signalled semaphore.
        let after = [
            barrier(
                source.raw,
                (S::BLIT, A::NONE, L::TRANSFER_SRC_OPTIMAL),
                (S::ALL_COMMANDS, A::NONE, L::TRANSFER_SRC_OPTIMAL),
            ),
            barrier(
                self.image,
                (S::BLIT, A::TRANSFER_WRITE, L::TRANSFER_DST_OPTIMAL),
                (S::NONE, A::NONE, L::PRESENT_SRC_KHR),
            ),
        ];
        rec.barrier(&vk::DependencyInfo::default().image_memory_barriers(&after));
    }

    fn waits(&self) -> Vec<vk::SemaphoreSubmitInfo<'static>> {
        vec![vk::SemaphoreSubmitInfo::default()
            .semaphore(self.wait)
            .stage_mask(vk::PipelineStageFlags2::BLIT)]
    }

    fn signals(&self) -> Vec<vk::SemaphoreSubmitInfo<'static>> {
        vec![vk::SemaphoreSubmitInfo::default()
            .semaphore(self.signal)
            .stage_mask(vk::PipelineStageFlags2::ALL_COMMANDS)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_encoding_picks_the_blit_target() {
        // sRGB encoding is the blit's job on an _SRGB image; linear keeps values as computed.
        assert!(preferred_formats(Encoding::Srgb)
            .iter()
            .all(|f| format!("{f:?}").ends_with("SRGB")));
        assert!(preferred_formats(Encoding::Linear)
            .iter()
            .all(|f| format!("{f:?}").ends_with("UNORM")));
    }
}
