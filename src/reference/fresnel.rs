//! Fresnel reflectance in double precision: Schlick's approximation and the exact Fresnel
//! equations, for dielectrics and for conductors with a complex index `n + i kappa`.
//!
//! This file and `shaders/include/fresnel.glsl` are the two statements of it; tests hold them to
//! each other. The relative index `eta` is `n2 / n1`, the medium the light enters over the one it
//! leaves: a ray leaving a transparent object of index `n + i kappa` meets `1 / (n + i kappa)`.

use glam::DVec3;
use num_complex::Complex64;

/// Reflectance at normal incidence of an interface of relative index `n + i kappa`:
/// `((n - 1)^2 + kappa^2) / ((n + 1)^2 + kappa^2)`, per channel. The same for the inverse index,
/// so it serves a ray leaving the medium as well as one entering it.
pub fn f0(n: DVec3, kappa: DVec3) -> DVec3 {
    let k2 = kappa * kappa;
    ((n - 1.0) * (n - 1.0) + k2) / ((n + 1.0) * (n + 1.0) + k2)
}

/// Schlick: `F0 + (1 - F0)(1 - cos)^5`, `cos` clamped to [0, 1]; 0 in a channel whose `F0` is 0
/// (`n = 1`, `kappa = 0`: there is no interface, so nothing reflects, as [`exact`] gives, and an
/// `ior = 1` object is invisible rather than a mirror at grazing angles).
pub fn schlick(f0: DVec3, cos_theta: f64) -> DVec3 {
    let m = 1.0 - cos_theta.clamp(0.0, 1.0);
    let f = f0 + (DVec3::ONE - f0) * m.powi(5);
    DVec3::select(f0.cmpeq(DVec3::ZERO), DVec3::ZERO, f)
}

/// The Fresnel equations for unpolarised light meeting an interface of complex relative index
/// `eta` at `cos_i` (clamped to [0, 1]): the mean of `|r_parallel|^2` and `|r_perpendicular|^2`.
/// Conductors (`kappa > 0`) and dielectrics (`kappa = 0`) alike: for a real `eta < 1` past the
/// critical angle `cos_t` is purely imaginary and both `|r| = 1` (total internal reflection).
/// The 0 / 0 of `eta = 1` at grazing incidence (no interface at all) is 0.
pub fn exact(cos_i: f64, eta: Complex64) -> f64 {
    let cos_i = cos_i.clamp(0.0, 1.0);
    // cos_t^2 = 1 - (1 - cos_i^2) / eta^2, as ((eta - 1)(eta + 1) + cos_i^2) / eta^2, which does
    // not cancel near eta = 1 at grazing incidence (the shader needs that in f32; same form here).
    let one = Complex64::new(1.0, 0.0);
    let cos_t = div((eta - one) * (eta + one) + cos_i * cos_i, eta * eta).sqrt();
    let eta_cos_i = eta * cos_i;
    let eta_cos_t = eta * cos_t;
    let r_parallel = div(eta_cos_i - cos_t, eta_cos_i + cos_t);
    let r_perpendicular = div(cos_i - eta_cos_t, cos_i + eta_cos_t);
    (0.5 * (r_parallel.norm_sqr() + r_perpendicular.norm_sqr())).min(1.0)
}

/// [`exact`] per channel with each channel's own `n + i kappa`, or its inverse when `inverse`.
pub fn exact3(cos_i: f64, n: DVec3, kappa: DVec3, inverse: bool) -> DVec3 {
    let channel = |c: usize| {
        let eta = Complex64::new(n[c], kappa[c]);
        exact(cos_i, if inverse { eta.inv() } else { eta })
    };
    DVec3::new(channel(0), channel(1), channel(2))
}

/// `a / b`, 0 where `b` is 0 (the shader makes the same choice).
fn div(a: Complex64, b: Complex64) -> Complex64 {
    if b.norm_sqr() > 0.0 {
        a / b
    } else {
        Complex64::new(0.0, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::test_rng::Rng;

    fn real(n: f64) -> Complex64 {
        Complex64::new(n, 0.0)
    }

    #[test]
    fn glass_at_normal_incidence_reflects_four_percent() {
        assert!((exact(1.0, real(1.5)) - 0.04).abs() < 1e-15);
        assert!((f0(DVec3::splat(1.5), DVec3::ZERO).x - 0.04).abs() < 1e-15);
        // Leaving the glass: the same at normal incidence.
        assert!((exact(1.0, real(1.5).inv()) - 0.04).abs() < 1e-15);
    }

    #[test]
    fn brewster_angle_has_no_parallel_reflection() {
        // At Brewster's angle tan(theta) = n, r_parallel = 0, so F = |r_perpendicular|^2 / 2 with
        // r_perpendicular = (cos_i - n cos_t) / (cos_i + n cos_t) = -(n^2 - 1) / (n^2 + 1).
        for n in [1.33, 1.5, 2.4] {
            let theta = f64::atan(n);
            let r_perp = (n * n - 1.0) / (n * n + 1.0);
            let want = 0.5 * r_perp * r_perp;
            let got = exact(theta.cos(), real(n));
            assert!((got - want).abs() < 1e-14, "n = {n}: {got} != {want}");
        }
    }

    #[test]
    fn total_internal_reflection_past_the_critical_angle() {
        let n = 1.5;
        let critical = f64::asin(1.0 / n);
        let mut rng = Rng::new(7);
        for _ in 0..1000 {
            let theta = rng.range(critical + 1e-9, std::f64::consts::FRAC_PI_2);
            let f = exact(theta.cos(), real(1.0 / n));
            assert!((f - 1.0).abs() < 1e-12, "theta {theta}: F = {f}");
        }
        // Just inside the critical angle something gets through.
        assert!(exact((critical - 1e-3).cos(), real(1.0 / n)) < 1.0);
    }

    #[test]
    fn schlick_and_exact_agree_at_normal_incidence() {
        let mut rng = Rng::new(11);
        for _ in 0..1000 {
            let n = DVec3::new(
                rng.range(0.05, 10.0),
                rng.range(0.05, 10.0),
                rng.range(0.05, 10.0),
            );
            let kappa = rng.colour(8.0);
            let s = schlick(f0(n, kappa), 1.0);
            let e = exact3(1.0, n, kappa, false);
            assert!(
                (s - e).abs().max_element() < 1e-13,
                "{n} {kappa}: {s} != {e}"
            );
            let e_inverse = exact3(1.0, n, kappa, true);
            assert!((s - e_inverse).abs().max_element() < 1e-13);
        }
    }

    #[test]
    fn reflectance_is_a_fraction_and_one_at_grazing_incidence() {
        let mut rng = Rng::new(13);
        for _ in 0..2000 {
            let n = rng.pick(&[0.5, 1.0, 1.0001, 10.0], 0.05, 10.0);
            let kappa = rng.pick(&[0.0], 0.0, 8.0);
            let cos = rng.pick(&[0.0, 1e-9, 1.0], 0.0, 1.0);
            for eta in [Complex64::new(n, kappa), Complex64::new(n, kappa).inv()] {
                let f = exact(cos, eta);
                assert!((0.0..=1.0).contains(&f), "eta {eta} cos {cos}: {f}");
            }
            let s = schlick(f0(DVec3::splat(n), DVec3::splat(kappa)), cos).x;
            assert!((0.0..=1.0).contains(&s));
        }
        // Grazing incidence reflects everything, except where there is no interface.
        assert!((exact(0.0, real(1.5)) - 1.0).abs() < 1e-15);
        assert!((exact(0.0, Complex64::new(0.2, 3.0)) - 1.0).abs() < 1e-12);
        assert_eq!(exact(0.0, real(1.0)), 0.0);
        assert!(exact(0.3, real(1.0)).abs() < 1e-30);
    }

    #[test]
    fn gold_at_normal_incidence() {
        // n + i kappa of gold at about 650 nm (0.17 + 3.1 i): R = ((n-1)^2 + k^2) / ((n+1)^2 + k^2).
        let f = exact(1.0, Complex64::new(0.17, 3.1));
        let want = (0.83f64.powi(2) + 3.1f64.powi(2)) / (1.17f64.powi(2) + 3.1f64.powi(2));
        assert!((f - want).abs() < 1e-14);
        assert!(f > 0.9);
    }
}
