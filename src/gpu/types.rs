//! `#[repr(C)]` mirrors of `shaders/include/types.glsl` (std430). The tests at the bottom check
//! every field offset against the GLSL layout; change both files together.

use bytemuck::{Pod, Zeroable};
use glam::{Mat4, UVec4, Vec4};

/// `GpuLight::kind.x` of a directional light (at infinity, `position` unused).
pub const LIGHT_DIRECTIONAL: u32 = 0;
/// `GpuLight::kind.x` of a point light.
pub const LIGHT_POINT: u32 = 1;
/// `GpuLight::kind.x` of a spot light.
pub const LIGHT_SPOT: u32 = 2;

/// `GpuMaterial::trace.x` flags, as types.glsl's `MATERIAL_*`.
pub const MATERIAL_MIRROR: u32 = 1;
/// Reflectance from the Fresnel equations of `ior` and `kappa`, not a constant.
pub const MATERIAL_FRESNEL: u32 = 2;
/// The material refracts, with `transmittance`.
pub const MATERIAL_TRANSPARENT: u32 = 4;
/// `fresnel = "exact"`: the full Fresnel equations rather than Schlick's approximation.
pub const MATERIAL_EXACT: u32 = 8;

/// One light as the shaders read it (types.glsl's `Light`): per frame, the one buffer written.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct GpuLight {
    /// xyz: position relative to the camera eye.
    pub position: Vec4,
    /// xyz: unit direction; w: cos(cutoff).
    pub direction: Vec4,
    /// xyz: ambient; w: spot exponent.
    pub ambient: Vec4,
    /// xyz: diffuse colour.
    pub diffuse: Vec4,
    /// xyz: specular colour.
    pub specular: Vec4,
    /// xyz: k0, k1, k2.
    pub attenuation: Vec4,
    /// x: `LIGHT_*`.
    pub kind: UVec4,
}

/// One material as the shaders read it (types.glsl's `Material`).
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct GpuMaterial {
    /// xyz: ambient reflectance.
    pub ambient: Vec4,
    /// xyz: diffuse reflectance; w: alpha.
    pub diffuse: Vec4,
    /// xyz: ks; w: shininess.
    pub specular: Vec4,
    /// xyz: emitted colour.
    pub emission: Vec4,
    /// x: the back material's index (its own when it has none).
    pub back: UVec4,
    /// xyz: constant kr (`MATERIAL_MIRROR`).
    pub reflectance: Vec4,
    /// xyz: refractive index per channel (1 where not given).
    pub ior: Vec4,
    /// xyz: extinction coefficient per channel (0 where not given).
    pub kappa: Vec4,
    /// xyz: transmittance per channel (`MATERIAL_TRANSPARENT`).
    pub transmittance: Vec4,
    /// x: `MATERIAL_*` flags.
    pub trace: UVec4,
}

/// The push-constant block `Frame`.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct GpuFrame {
    /// World (camera-relative) to clip space.
    pub view_proj: Mat4,
    /// xyz: the camera's backward axis, the view vector of OpenGL's infinite viewer.
    pub view_back: Vec4,
    /// xyz: the scene's global ambient light.
    pub global_ambient: Vec4,
}

/// One vertex of the raster pass: camera-relative position and normal (the material is per draw,
/// [`crate::plan::Draw`]).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct GpuVertex {
    /// Camera-relative position.
    pub position: [f32; 3],
    /// Unit shading normal.
    pub normal: [f32; 3],
}

/// The trace kernel's `TraceCamera` block (shaders/include/trace_kernel.glsl): the primary
/// rays' basis as src/reference/render.rs's `CameraBasis::ray` uses it, the image size and the
/// sample offsets.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct GpuTraceCamera {
    /// xyz: unit, eye to target.
    pub forward: Vec4,
    /// xyz: unit right times tan(fov_y / 2) times width / height.
    pub right: Vec4,
    /// xyz: unit up times tan(fov_y / 2).
    pub up: Vec4,
    /// xy: width and height in pixels; zw: the camera's near and far planes' distances (the
    /// primary rays are clipped to them, as the raster pass's depth range).
    pub size: Vec4,
    /// xy: each sample's offset from the pixel centre, in pixels.
    pub sample_offsets: [Vec4; 8],
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    /// The byte offsets std430 gives the members of types.glsl's structs (all vec4-sized, so each
    /// member is 16 bytes after the previous one).
    #[test]
    fn light_layout_matches_types_glsl() {
        assert_eq!(offset_of!(GpuLight, position), 0);
        assert_eq!(offset_of!(GpuLight, direction), 16);
        assert_eq!(offset_of!(GpuLight, ambient), 32);
        assert_eq!(offset_of!(GpuLight, diffuse), 48);
        assert_eq!(offset_of!(GpuLight, specular), 64);
        assert_eq!(offset_of!(GpuLight, attenuation), 80);
        assert_eq!(offset_of!(GpuLight, kind), 96);
        assert_eq!(size_of::<GpuLight>(), 112);
    }

    #[test]
    fn material_layout_matches_types_glsl() {
        assert_eq!(offset_of!(GpuMaterial, ambient), 0);
        assert_eq!(offset_of!(GpuMaterial, diffuse), 16);
        assert_eq!(offset_of!(GpuMaterial, specular), 32);
        assert_eq!(offset_of!(GpuMaterial, emission), 48);
        assert_eq!(offset_of!(GpuMaterial, back), 64);
        assert_eq!(offset_of!(GpuMaterial, reflectance), 80);
        assert_eq!(offset_of!(GpuMaterial, ior), 96);
        assert_eq!(offset_of!(GpuMaterial, kappa), 112);
        assert_eq!(offset_of!(GpuMaterial, transmittance), 128);
        assert_eq!(offset_of!(GpuMaterial, trace), 144);
        assert_eq!(size_of::<GpuMaterial>(), 160);
    }

    #[test]
    fn frame_layout_matches_types_glsl() {
        assert_eq!(offset_of!(GpuFrame, view_proj), 0);
        assert_eq!(offset_of!(GpuFrame, view_back), 64);
        assert_eq!(offset_of!(GpuFrame, global_ambient), 80);
        // Vulkan guarantees at least 128 bytes of push constants.
        assert!(size_of::<GpuFrame>() <= 128);
    }

    #[test]
    fn vertex_layout_matches_the_attribute_descriptions() {
        assert_eq!(offset_of!(GpuVertex, position), 0);
        assert_eq!(offset_of!(GpuVertex, normal), 12);
        assert_eq!(size_of::<GpuVertex>(), 24);
    }

    #[test]
    fn trace_camera_layout_matches_trace_comp() {
        assert_eq!(offset_of!(GpuTraceCamera, forward), 0);
        assert_eq!(offset_of!(GpuTraceCamera, right), 16);
        assert_eq!(offset_of!(GpuTraceCamera, up), 32);
        assert_eq!(offset_of!(GpuTraceCamera, size), 48);
        assert_eq!(offset_of!(GpuTraceCamera, sample_offsets), 64);
        assert_eq!(size_of::<GpuTraceCamera>(), 64 + 8 * 16);
    }
}
