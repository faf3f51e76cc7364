//! The one table from a planned [`Access`] to what Vulkan needs to know of it (after wgpu-hal's
//! `conv.rs`): pipeline stage, access mask, image layout and the usage flag the resource must be
//! created with. Barriers ([`super::Tracker`]) and usages are derived from it and nowhere else.

use crate::plan::{Access, Format};
use ash::vk;

/// What one access means to Vulkan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AccessInfo {
    /// The pipeline stages that perform the access (a barrier's stage mask).
    pub stage: vk::PipelineStageFlags2,
    /// The memory accesses made (a barrier's access mask).
    pub access: vk::AccessFlags2,
    /// The layout an image must be in for this access (UNDEFINED for buffer-only accesses).
    pub layout: vk::ImageLayout,
    /// Image usage flags an image needs to allow this access.
    pub image_usage: vk::ImageUsageFlags,
    /// Buffer usage flags a buffer needs to allow this access.
    pub buffer_usage: vk::BufferUsageFlags,
    /// Whether the access writes: a later access must wait for it, and a barrier's source access
    /// mask carries it.
    pub writes: bool,
}

/// The Vulkan stage, access, layout and usage of a planned access: the one table that barriers and
/// resource creation both read, so they cannot disagree.
pub fn info(access: Access) -> AccessInfo {
    use vk::PipelineStageFlags2 as S;
    use vk::{AccessFlags2 as A, BufferUsageFlags as B, ImageLayout as L, ImageUsageFlags as I};
    let (stage, access_mask, layout, image_usage, buffer_usage, writes) = match access {
        Access::VertexInput => (
            S::VERTEX_ATTRIBUTE_INPUT,
            A::VERTEX_ATTRIBUTE_READ,
            L::UNDEFINED,
            I::empty(),
            B::VERTEX_BUFFER,
            false,
        ),
        Access::IndexInput => (
            S::INDEX_INPUT,
            A::INDEX_READ,
            L::UNDEFINED,
            I::empty(),
            B::INDEX_BUFFER,
            false,
        ),
        Access::GraphicsStorageRead => (
            S::VERTEX_SHADER | S::FRAGMENT_SHADER,
            A::SHADER_STORAGE_READ,
            L::GENERAL,
            I::STORAGE,
            B::STORAGE_BUFFER,
            false,
        ),
        Access::GraphicsUniformRead => (
            S::VERTEX_SHADER | S::FRAGMENT_SHADER,
            A::UNIFORM_READ,
            L::UNDEFINED,
            I::empty(),
            B::UNIFORM_BUFFER,
            false,
        ),
        Access::GraphicsTexelRead => (
            S::VERTEX_SHADER | S::FRAGMENT_SHADER,
            A::SHADER_STORAGE_READ,
            L::UNDEFINED,
            I::empty(),
            B::STORAGE_TEXEL_BUFFER,
            false,
        ),
        // Load op CLEAR and the MSAA resolve are attachment writes in this stage too.
        Access::ColourAttachmentWrite => (
            S::COLOR_ATTACHMENT_OUTPUT,
            A::COLOR_ATTACHMENT_WRITE | A::COLOR_ATTACHMENT_READ,
            L::COLOR_ATTACHMENT_OPTIMAL,
            I::COLOR_ATTACHMENT,
            B::empty(),
            true,
        ),
        Access::DepthAttachmentWrite => (
            S::EARLY_FRAGMENT_TESTS | S::LATE_FRAGMENT_TESTS,
            A::DEPTH_STENCIL_ATTACHMENT_READ | A::DEPTH_STENCIL_ATTACHMENT_WRITE,
            L::DEPTH_ATTACHMENT_OPTIMAL,
            I::DEPTH_STENCIL_ATTACHMENT,
            B::empty(),
            true,
        ),
        Access::ComputeStorageRead => (
            S::COMPUTE_SHADER,
            A::SHADER_STORAGE_READ,
            L::GENERAL,
            I::STORAGE,
            B::STORAGE_BUFFER,
            false,
        ),
        Access::ComputeStorageWrite => (
            S::COMPUTE_SHADER,
            A::SHADER_STORAGE_WRITE,
            L::GENERAL,
            I::STORAGE,
            B::STORAGE_BUFFER,
            true,
        ),
        Access::ComputeStorageReadWrite => (
            S::COMPUTE_SHADER,
            A::SHADER_STORAGE_READ | A::SHADER_STORAGE_WRITE,
            L::GENERAL,
            I::STORAGE,
            B::STORAGE_BUFFER,
            true,
        ),
        Access::ComputeSampledRead => (
            S::COMPUTE_SHADER,
            A::SHADER_SAMPLED_READ,
            L::SHADER_READ_ONLY_OPTIMAL,
            I::SAMPLED,
            B::empty(),
            false,
        ),
        Access::ComputeTexelRead => (
            S::COMPUTE_SHADER,
            A::SHADER_STORAGE_READ,
            L::UNDEFINED,
            I::empty(),
            B::STORAGE_TEXEL_BUFFER,
            false,
        ),
        Access::ComputeUniformRead => (
            S::COMPUTE_SHADER,
            A::UNIFORM_READ,
            L::UNDEFINED,
            I::empty(),
            B::UNIFORM_BUFFER,
            false,
        ),
        Access::TransferRead => (
            S::COPY,
            A::TRANSFER_READ,
            L::TRANSFER_SRC_OPTIMAL,
            I::TRANSFER_SRC,
            B::TRANSFER_SRC,
            false,
        ),
        Access::TransferWrite => (
            S::COPY,
            A::TRANSFER_WRITE,
            L::TRANSFER_DST_OPTIMAL,
            I::TRANSFER_DST,
            B::TRANSFER_DST,
            true,
        ),
        Access::HostRead => (
            S::HOST,
            A::HOST_READ,
            L::GENERAL,
            I::empty(),
            B::empty(),
            false,
        ),
        Access::HostWrite => (
            S::HOST,
            A::HOST_WRITE,
            L::GENERAL,
            I::empty(),
            B::empty(),
            true,
        ),
    };
    AccessInfo {
        stage,
        access: access_mask,
        layout,
        image_usage,
        buffer_usage,
        writes,
    }
}

/// The usage flags a buffer needs for `accesses`.
pub fn buffer_usage(accesses: &[Access]) -> vk::BufferUsageFlags {
    accesses
        .iter()
        .fold(vk::BufferUsageFlags::empty(), |u, &a| {
            u | info(a).buffer_usage
        })
}

/// The usage flags an image needs for `accesses`.
pub fn image_usage(accesses: &[Access]) -> vk::ImageUsageFlags {
    accesses.iter().fold(vk::ImageUsageFlags::empty(), |u, &a| {
        u | info(a).image_usage
    })
}

/// The Vulkan format of a planned image format.
pub fn vk_format(format: Format) -> vk::Format {
    match format {
        Format::Rgba32Float => vk::Format::R32G32B32A32_SFLOAT,
        Format::Rgba8Unorm => vk::Format::R8G8B8A8_UNORM,
        Format::Rgba8Srgb => vk::Format::R8G8B8A8_SRGB,
        Format::D32Float => vk::Format::D32_SFLOAT,
        Format::Rgba32Uint => vk::Format::R32G32B32A32_UINT,
        Format::Rg32Uint => vk::Format::R32G32_UINT,
    }
}

/// The image aspect a view or barrier of `format` covers: depth for depth formats, colour
/// otherwise.
pub fn aspect(format: Format) -> vk::ImageAspectFlags {
    if format.is_depth() {
        vk::ImageAspectFlags::DEPTH
    } else {
        vk::ImageAspectFlags::COLOR
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn usages_follow_from_accesses() {
        let colour = [Access::ColourAttachmentWrite, Access::TransferRead];
        assert_eq!(
            image_usage(&colour),
            vk::ImageUsageFlags::COLOR_ATTACHMENT | vk::ImageUsageFlags::TRANSFER_SRC
        );
        let traced = [Access::ComputeStorageWrite, Access::TransferRead];
        assert!(image_usage(&traced).contains(vk::ImageUsageFlags::STORAGE));
        let materials = [Access::TransferWrite, Access::GraphicsStorageRead];
        assert_eq!(
            buffer_usage(&materials),
            vk::BufferUsageFlags::TRANSFER_DST | vk::BufferUsageFlags::STORAGE_BUFFER
        );
        let lights = [Access::HostWrite, Access::GraphicsUniformRead];
        assert_eq!(buffer_usage(&lights), vk::BufferUsageFlags::UNIFORM_BUFFER);
    }

    #[test]
    fn only_writes_are_waited_on() {
        assert!(info(Access::DepthAttachmentWrite).writes);
        assert!(!info(Access::TransferRead).writes);
        assert!(!info(Access::ComputeSampledRead).writes);
    }
}
