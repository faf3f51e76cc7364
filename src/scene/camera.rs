//! Camera conventions, shared by the GPU renderer and the CPU reference: a right-handed look-at,
//! a vertical field of view, image row 0 at the top, pixel centres at +0.5.

use super::Camera;
use glam::{DMat4, DVec3};

/// The camera's unit axes: `forward` (towards the target), `right = normalize(forward x up)` and
/// the true `up = right x forward`. A validated scene never has `target == eye` or `up` parallel
/// to the view; should one arrive anyway (a scene built in code), `forward` falls back to -z and
/// `up` to the world axis least aligned with `forward`, so the frame stays orthonormal.
pub fn basis(camera: &Camera) -> (DVec3, DVec3, DVec3) {
    let forward = (camera.target - camera.eye)
        .try_normalize()
        .unwrap_or(DVec3::NEG_Z);
    let right = forward.cross(camera.up).try_normalize().unwrap_or_else(|| {
        let a = forward.abs();
        let axis = if a.x <= a.y && a.x <= a.z {
            DVec3::X
        } else if a.y <= a.z {
            DVec3::Y
        } else {
            DVec3::Z
        };
        forward.cross(axis).try_normalize().unwrap_or(DVec3::X)
    });
    (forward, right, right.cross(forward))
}

/// World -> clip for positions given relative to the eye (camera-relative rendering keeps f32
/// precise for scenes far from the origin). Reversed Z: the near plane maps to depth 1, the far
/// plane to 0, which spreads float depth precision evenly. Y is flipped for Vulkan's downward
/// framebuffer y, which keeps counter-clockwise fronts counter-clockwise on screen.
///
/// `jitter` (pixels, x right, y down) is the sub-pixel offset from each pixel centre at which the
/// pass samples the scene, as the reference tracer's primary rays through `centre + jitter` do
/// (for jittered anti-aliasing passes).
pub fn view_proj_relative(camera: &Camera, width: u32, height: u32, jitter: (f64, f64)) -> DMat4 {
    let (forward, _, up) = basis(camera);
    let view = glam::dcamera::rh::view::look_to_mat4(DVec3::ZERO, forward, up);
    let aspect = f64::from(width) / f64::from(height);
    // Swapping near and far in glam's 0..1 (Direct3D-convention) projection gives reversed Z.
    let mut proj = glam::dcamera::rh::proj::directx::perspective(
        camera.fov_y.to_radians(),
        aspect,
        camera.far,
        camera.near,
    );
    proj.y_axis.y = -proj.y_axis.y;
    // A shift of one pixel is 2 / size in NDC, applied after the perspective divide. The image
    // moves by minus the offset, so that the point the ray through `centre + jitter` sees lands
    // on the centre (moving it by plus the offset samples at `centre - jitter`).
    let shift = DMat4::from_translation(DVec3::new(
        -2.0 * jitter.0 / f64::from(width),
        -2.0 * jitter.1 / f64::from(height),
        0.0,
    ));
    shift * proj * view
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera {
            eye: DVec3::new(1.0, 2.0, 5.0),
            target: DVec3::new(0.0, 0.5, 0.0),
            up: DVec3::Y,
            fov_y: 45.0,
            near: 0.1,
            far: 100.0,
        }
    }

    #[test]
    fn the_target_projects_to_the_image_centre() {
        let c = camera();
        let m = view_proj_relative(&c, 317, 211, (0.0, 0.0));
        let clip = m * (c.target - c.eye).extend(1.0);
        let ndc = clip / clip.w;
        assert!(ndc.x.abs() < 1e-12 && ndc.y.abs() < 1e-12);
        assert!(ndc.z > 0.0 && ndc.z < 1.0);
    }

    /// Issue 9 point 5: a jittered pass samples at the pixel centre plus the offset, where the
    /// reference's rays go; it sampled at minus the offset.
    #[test]
    fn a_jittered_pass_samples_at_the_centre_plus_the_offset() {
        let c = camera();
        let (w, h) = (64, 48);
        let pixel = |m: DMat4, p: DVec3| {
            let clip = m * p.extend(1.0);
            let ndc = clip / clip.w;
            (
                (ndc.x + 1.0) * 0.5 * f64::from(w),
                (ndc.y + 1.0) * 0.5 * f64::from(h),
            )
        };
        let (forward, right, up) = basis(&c);
        let p = forward * 4.0 + right * 0.3 - up * 0.2;
        let (x0, y0) = pixel(view_proj_relative(&c, w, h, (0.0, 0.0)), p);
        let jitter = (0.3125, -0.1875);
        let (x1, y1) = pixel(view_proj_relative(&c, w, h, jitter), p);
        // The point seen at (x0, y0) unjittered is sampled by the pixel whose centre plus the
        // offset is (x0, y0).
        assert!((x1 - (x0 - jitter.0)).abs() < 1e-9, "{x1} against {x0}");
        assert!((y1 - (y0 - jitter.1)).abs() < 1e-9, "{y1} against {y0}");
    }

    #[test]
    fn reversed_z_maps_near_to_one_and_far_to_zero() {
        let c = camera();
        let (forward, right, up) = basis(&c);
        let m = view_proj_relative(&c, 100, 100, (0.0, 0.0));
        let depth = |d: f64| {
            let clip = m * (forward * d).extend(1.0);
            clip.z / clip.w
        };
        assert!((depth(c.near) - 1.0).abs() < 1e-12);
        assert!(depth(c.far).abs() < 1e-12);
        // World up is screen up: a point above the target lands in the top half (Vulkan NDC y < 0).
        let clip = m * (forward * 5.0 + up).extend(1.0);
        assert!(clip.y / clip.w < 0.0);
        let clip = m * (forward * 5.0 + right).extend(1.0);
        assert!(clip.x / clip.w > 0.0);
    }
}
