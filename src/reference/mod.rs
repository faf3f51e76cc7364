//! The CPU reference: the oracle the GPU output is held to.
//!
//! It renders what the SPEC says a frame is, as directly as it can be said: the light model of
//! SPEC section 3 evaluated term by term ([`mod@light`]) and one primary ray per pixel centre cast
//! against the world triangles ([`mod@render`]), with none of the GPU's shortcuts (no rasteriser, no
//! depth buffer, no interpolators). Everything is computed in `f64`, so its own rounding error is
//! some nine orders of magnitude below the GPU's `f32` and any difference measured against it
//! (SPEC section 5's RMSE, maximum error, PSNR and ꟻLIP) is the GPU's error alone. Every choice
//! the SPEC leaves open for degenerate inputs is made once, here, and documented for the shader
//! to mirror.
//!
//! For the traced modes, [`mod@trace`] is the seed's `Trace` over exact spheres and the world
//! triangles (reflections, refractions with [`mod@fresnel`], shadows), with the same semantics as
//! `shaders/include/trace.glsl`.
//!
//! It knows nothing of Vulkan and is tested without a device. Speed matters only so far as tests
//! stay quick: a bounding-volume hierarchy keeps a small image of a large mesh well under a second.

pub mod exact;
pub mod fresnel;
pub mod light;
pub mod render;
pub mod trace;

pub use exact::{render_exact, ExactOptions, EXACT_SPHERE_TRIANGLE, MAX_SAMPLES_PER_AXIS};
pub use light::{
    attenuation, cos_cutoff, half_vector_cosine, light_contribution, saturate, shade, spot_factor,
    to_light, MIN_ATTENUATION_DENOMINATOR,
};
pub use render::{
    camera_basis, camera_ray, render, CameraBasis, PixelInfo, ReferenceImage, SurfaceHit,
};
pub use trace::{
    offset_ray_origin, sample_offsets, scatter, trace_image, RayCounts, RayTracer, TraceHit,
    TraceOptions, TracedImage,
};

/// A small deterministic generator for the property tests, so failures reproduce.
#[cfg(test)]
pub(crate) mod test_rng {
    use glam::DVec3;

    /// SplitMix64: a small deterministic generator, so failures reproduce.
    pub(crate) struct Rng(u64);

    impl Rng {
        pub(crate) fn new(seed: u64) -> Self {
            Rng(seed)
        }

        pub(crate) fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }

        /// Uniform in [0, 1).
        pub(crate) fn unit(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }

        pub(crate) fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.unit()
        }

        pub(crate) fn colour(&mut self, max: f64) -> DVec3 {
            DVec3::new(
                self.range(0.0, max),
                self.range(0.0, max),
                self.range(0.0, max),
            )
        }

        pub(crate) fn direction(&mut self) -> DVec3 {
            loop {
                let p = DVec3::new(
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                );
                let len = p.length();
                if len > 1e-3 && len <= 1.0 {
                    return p / len;
                }
            }
        }

        /// One of a few values that stress the edges, or a random one in between.
        pub(crate) fn pick(&mut self, specials: &[f64], lo: f64, hi: f64) -> f64 {
            let k = (self.next_u64() % (specials.len() as u64 + 2)) as usize;
            specials
                .get(k)
                .copied()
                .unwrap_or_else(|| self.range(lo, hi))
        }
    }
}
