//! The OpenGL light model of SPEC section 3 (Phong-Blinn, `glLightModel`, `glLight`, `glMaterial`),
//! in double precision.
//!
//! This file and `shaders/include/lighting.glsl` are the only two statements of the light model, and
//! tests hold them to each other, so every choice the SPEC leaves open is written down here and the
//! shader makes the same one:
//!
//! - **Vectors are normalised by dividing by their length when that length is `> 0`**
//!   (`len > 0 ? v / len : fallback`), never through a reciprocal, which overflows for tiny lengths.
//! - **A light at `x`** (point or spot, distance `d = |p - x| == 0`, so `L` is undefined):
//!   `L = n`, hence `N.L = |n|^2` (1 for a unit normal, 0 for a zero one), and a spot's cone test
//!   uses `-n . dir`. `d = 0` still enters the attenuation. Otherwise `L = (p - x) / d`.
//! - **Attenuation** is `1 / max(k0 + k1 d + k2 d^2, MIN_ATTENUATION_DENOMINATOR)`: with `k0 = 0`
//!   and `d = 0` (or `d` so small that the denominator underflows) it is `1 / 1e-12 = 1e12`, large
//!   but finite in `f32` as well.
//! - **`H` of opposite `L` and `V`** (`|L + V| == 0`): `N.H = 0`. With shininess 0 the specular term
//!   is then still `ks * S * f` (0^0 = 1); with shininess > 0 it is 0.
//! - **0^0 = 1**, for the specular power and for the spot exponent alike. GLSL leaves `pow(0, 0)`
//!   undefined, so the shader must test the exponent: `s == 0 ? 1 : pow(max(N.H, 0), s)`.
//!   `pow(0, s)` for `s > 0` is 0 and needs no test.
//! - **A zero normal**: `N.L = N.H = 0` and `f = 0`, so only emission and the ambient terms remain
//!   (the global one and each light's `att * spot * ka * A_i`). No special case is needed: it is what
//!   the formula gives.
//! - **Spot cutoff**: the cone test compares `-L.dir >= cos_cutoff(cutoff)`, where [`cos_cutoff`]
//!   returns exactly 0 at 90 degrees (a hemisphere, boundary included) and exactly 1 at 0 degrees
//!   (only points exactly on the axis are lit). The host computes it in `f64` and uploads it;
//!   the shader does not take the cosine of the angle itself (`cos(radians(90.0))` in `f32` is
//!   -4.4e-8, which would let a sliver of the back hemisphere through).
//! - `n` and `v` are used as given: the caller normalises them (and flips `n` on back faces).
//!   Shininess 10000 needs nothing special: `pow` underflows to 0.
//! - **Huge colours saturate** at [`MAX_COLOUR`]: each product of two colours (`ka A`, `kd D`,
//!   `ks S`, `ka A_global`), each light's bracket and its attenuated term, and the running sum are
//!   clamped to it, in this order, so that the shader's single precision never meets infinity
//!   (which a zero cosine would turn into NaN). Below 1e30 nothing changes.

use crate::scene::{LightKind, LightModel, Material, PosedLight, MAX_COLOUR};
use glam::DVec3;

/// The smallest denominator the attenuation divides by, so a light at the surface with `k0 = 0`
/// gives a finite attenuation of `1e12` (representable in `f32` with room to spare for the colour
/// products) instead of infinity.
pub const MIN_ATTENUATION_DENOMINATOR: f64 = 1e-12;

/// The colour of a surface point `x` with unit normal `n` (already flipped for back faces by the
/// caller), unit vector `v` toward the viewer, `material` and `lights`: SPEC section 3.
///
/// Not clamped: vertex shading clamps the result, pixel shading does not.
pub fn shade(
    model: &LightModel,
    material: &Material,
    lights: &[PosedLight],
    x: DVec3,
    n: DVec3,
    v: DVec3,
) -> DVec3 {
    let mut colour = saturate(material.emission + saturate(material.ambient * model.ambient));
    for light in lights {
        colour = saturate(colour + light_contribution(material, light, x, n, v));
    }
    colour
}

/// Each channel clamped to [`MAX_COLOUR`] (see the module notes).
pub fn saturate(c: DVec3) -> DVec3 {
    c.min(DVec3::splat(MAX_COLOUR))
}

/// One light's term of the sum: `att * spot * (ka A + kd D max(N.L, 0) + ks S f max(N.H, 0)^s)`.
pub fn light_contribution(
    material: &Material,
    light: &PosedLight,
    x: DVec3,
    n: DVec3,
    v: DVec3,
) -> DVec3 {
    let (l, d) = to_light(light, x, n);
    let (att, spot) = match light.kind {
        LightKind::Directional => (1.0, 1.0),
        LightKind::Point => (attenuation(light.attenuation, d), 1.0),
        LightKind::Spot => (
            attenuation(light.attenuation, d),
            spot_factor(light.direction, light.cutoff, light.exponent, l),
        ),
    };
    let scale = att * spot;
    // Outside the cone everything, ambient included, is zero; skipping the rest also keeps a huge
    // attenuation from meeting a zero spot factor (0 * 1e12 is fine, but there is no need to ask).
    if scale == 0.0 {
        return DVec3::ZERO;
    }

    let n_dot_l = n.dot(l);
    let diffuse = saturate(material.diffuse * light.diffuse) * n_dot_l.max(0.0);
    let specular = if n_dot_l > 0.0 {
        saturate(material.specular * light.specular)
            * power(half_vector_cosine(n, l, v), material.shininess)
    } else {
        DVec3::ZERO
    };
    saturate(saturate(saturate(material.ambient * light.ambient) + diffuse + specular) * scale)
}

/// The unit vector from `x` to the light and the distance to it.
///
/// Directional lights: `-direction` and an infinite distance (unused: their attenuation is 1).
/// Point and spot lights at `x` itself (`d == 0`): `L = n`, as documented in the module.
pub fn to_light(light: &PosedLight, x: DVec3, n: DVec3) -> (DVec3, f64) {
    match light.kind {
        LightKind::Directional => (-light.direction, f64::INFINITY),
        LightKind::Point | LightKind::Spot => {
            let to = light.position - x;
            let d = to.length();
            if d > 0.0 {
                (to / d, d)
            } else {
                (n, 0.0)
            }
        }
    }
}

/// `1 / (k0 + k1 d + k2 d^2)`, the denominator clamped below at [`MIN_ATTENUATION_DENOMINATOR`].
pub fn attenuation(k: DVec3, d: f64) -> f64 {
    let denominator = k.x + k.y * d + k.z * d * d;
    1.0 / denominator.max(MIN_ATTENUATION_DENOMINATOR)
}

/// The cosine of a spot cutoff in degrees, exact at the ends of lampa's range 0..=90: 1 at 0 and 0
/// at 90 (a hemisphere). This is the value the GPU receives.
pub fn cos_cutoff(cutoff_degrees: f64) -> f64 {
    if cutoff_degrees >= 90.0 {
        0.0
    } else if cutoff_degrees <= 0.0 {
        1.0
    } else {
        cutoff_degrees.to_radians().cos()
    }
}

/// `max(-L.dir, 0)^exponent` inside the cone (`-L.dir >= cos_cutoff(cutoff)`), else 0, with
/// `0^0 = 1`. `l` is the unit vector from the surface to the light, `direction` the way the spot
/// points.
pub fn spot_factor(direction: DVec3, cutoff: f64, exponent: f64, l: DVec3) -> f64 {
    let cos_axis = -l.dot(direction);
    if cos_axis >= cos_cutoff(cutoff) {
        power(cos_axis.max(0.0), exponent)
    } else {
        0.0
    }
}

/// `N.H` with `H = normalize(L + V)`; 0 where `L + V` is the zero vector (opposite `L` and `V`).
pub fn half_vector_cosine(n: DVec3, l: DVec3, v: DVec3) -> f64 {
    let h = l + v;
    let len = h.length();
    if len > 0.0 {
        n.dot(h / len)
    } else {
        0.0
    }
}

/// `max(base, 0)^exponent` with `0^0 = 1` stated rather than left to `powf`, because the shader
/// has to state it too (GLSL's `pow(0, 0)` is undefined).
fn power(base: f64, exponent: f64) -> f64 {
    if exponent == 0.0 {
        1.0
    } else {
        base.max(0.0).powf(exponent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::test_rng::Rng;
    use crate::scene::fixtures::*;

    const EPS: f64 = 1e-12;

    fn model(ambient: f64) -> LightModel {
        LightModel {
            ambient: DVec3::splat(ambient),
            local_viewer: false,
            two_side: false,
        }
    }

    fn spot(position: DVec3, direction: DVec3, cutoff: f64, exponent: f64) -> PosedLight {
        PosedLight {
            kind: LightKind::Spot,
            direction,
            cutoff,
            exponent,
            ..point(position)
        }
    }

    fn close(a: DVec3, b: DVec3) -> bool {
        (a - b).abs().max_element() <= EPS * (1.0 + b.abs().max_element())
    }

    #[track_caller]
    fn assert_close(a: DVec3, b: DVec3) {
        assert!(close(a, b), "{a} != {b}");
    }

    #[test]
    fn point_light_straight_above_lambert_surface() {
        let c = shade(
            &model(0.0),
            &lambert(0.8),
            &[point(DVec3::new(0.0, 3.0, 0.0))],
            DVec3::ZERO,
            DVec3::Y,
            DVec3::Y,
        );
        assert_close(c, DVec3::splat(0.8));
    }

    #[test]
    fn lambert_cosine_at_sixty_degrees() {
        let a = 60f64.to_radians();
        let light = point(DVec3::new(a.sin(), a.cos(), 0.0) * 2.0);
        let c = shade(
            &model(0.0),
            &lambert(0.8),
            &[light],
            DVec3::ZERO,
            DVec3::Y,
            DVec3::Y,
        );
        assert_close(c, DVec3::splat(0.8 * 0.5));
    }

    #[test]
    fn emission_and_global_ambient() {
        let material = Material {
            ambient: DVec3::new(0.1, 0.2, 0.3),
            emission: DVec3::new(0.01, 0.02, 0.03),
            ..lambert(0.8)
        };
        let c = shade(&model(0.5), &material, &[], DVec3::ZERO, DVec3::Y, DVec3::Y);
        assert_close(c, DVec3::new(0.06, 0.12, 0.18));
    }

    #[test]
    fn attenuation_constant_linear_quadratic() {
        let mut light = point(DVec3::new(0.0, 2.0, 0.0));
        light.attenuation = DVec3::new(1.0, 1.0, 1.0);
        light.ambient = DVec3::splat(0.5);
        let material = Material {
            ambient: DVec3::splat(0.4),
            ..lambert(0.7)
        };
        let c = shade(
            &model(0.0),
            &material,
            &[light],
            DVec3::ZERO,
            DVec3::Y,
            DVec3::Y,
        );
        // d = 2: 1 / (1 + 2 + 4); the light's ambient term is attenuated too.
        assert_close(c, DVec3::splat((0.4 * 0.5 + 0.7) / 7.0));
        assert_eq!(attenuation(DVec3::new(0.0, 0.0, 2.0), 0.5), 2.0);
    }

    #[test]
    fn issue15_huge_colours_saturate_and_stay_finite() {
        let big = DVec3::splat(MAX_COLOUR);
        let material = Material {
            ambient: big,
            diffuse: big,
            specular: big,
            emission: big,
            ..lambert(0.8)
        };
        let mut light = point(DVec3::new(0.0, 3.0, 0.0));
        light.ambient = big;
        light.diffuse = big;
        light.specular = big;
        light.attenuation = DVec3::new(0.0, 0.0, 1e-30);
        let lights = vec![light; 50];
        for n in [DVec3::Y, DVec3::NEG_Y, DVec3::ZERO] {
            let c = shade(&model(1e30), &material, &lights, DVec3::ZERO, n, DVec3::Y);
            assert_eq!(c, big, "saturated at the colour bound with normal {n}");
        }
        // Below the bound nothing changes.
        let c = shade(
            &model(0.0),
            &lambert(0.8),
            &[point(DVec3::Y * 2.0)],
            DVec3::ZERO,
            DVec3::Y,
            DVec3::Y,
        );
        assert_close(c, DVec3::splat(0.8));
    }

    #[test]
    fn issue15_a_far_light_lights() {
        for d in [3.5e18, 3.5e19, 1e37] {
            let c = shade(
                &model(0.0),
                &lambert(0.8),
                &[point(DVec3::new(0.0, d, 0.0))],
                DVec3::ZERO,
                DVec3::Y,
                DVec3::Y,
            );
            assert_close(c, DVec3::splat(0.8));
        }
    }

    #[test]
    fn directional_light_is_not_attenuated() {
        let mut light = directional(DVec3::NEG_Y);
        light.attenuation = DVec3::new(0.0, 0.0, 100.0);
        let c = shade(
            &model(0.0),
            &lambert(0.8),
            &[light],
            DVec3::ZERO,
            DVec3::Y,
            DVec3::Y,
        );
        assert_close(c, DVec3::splat(0.8));
    }

    #[test]
    fn spot_inside_and_outside_the_cone() {
        // A spot 1 above the origin pointing down with a 30 degree cutoff; surface points at 20 and
        // 40 degrees off its axis.
        let position = DVec3::new(0.0, 1.0, 0.0);
        let mut light = spot(position, DVec3::NEG_Y, 30.0, 0.0);
        light.ambient = DVec3::splat(1.0);
        let material = Material {
            ambient: DVec3::splat(0.25),
            ..lambert(0.8)
        };
        let at = |deg: f64| DVec3::new(deg.to_radians().tan(), 0.0, 0.0);
        let inside = at(20.0);
        let n_dot_l = 20f64.to_radians().cos();
        let c = shade(
            &model(0.0),
            &material,
            std::slice::from_ref(&light),
            inside,
            DVec3::Y,
            DVec3::Y,
        );
        assert_close(c, DVec3::splat(0.25 + 0.8 * n_dot_l));

        // Outside, the light's ambient term goes too.
        let c = shade(
            &model(0.0),
            &material,
            &[light],
            at(40.0),
            DVec3::Y,
            DVec3::Y,
        );
        assert_eq!(c, DVec3::ZERO);
    }

    #[test]
    fn spot_exponent() {
        let position = DVec3::new(0.0, 1.0, 0.0);
        let light = spot(position, DVec3::NEG_Y, 45.0, 3.0);
        let x = DVec3::new(20f64.to_radians().tan(), 0.0, 0.0);
        let cos = 20f64.to_radians().cos();
        let c = shade(&model(0.0), &lambert(1.0), &[light], x, DVec3::Y, DVec3::Y);
        assert_close(c, DVec3::splat(cos.powi(3) * cos));
    }

    #[test]
    fn specular_blinn_exponent() {
        // L at 45 degrees, V straight up: H at 22.5 degrees.
        let a = 45f64.to_radians();
        let light = directional(-DVec3::new(a.sin(), a.cos(), 0.0));
        let material = Material {
            diffuse: DVec3::ZERO,
            ambient: DVec3::ZERO,
            specular: DVec3::new(0.5, 0.25, 1.0),
            shininess: 20.0,
            ..Material::opengl_default("shiny")
        };
        let c = shade(
            &model(0.0),
            &material,
            &[light],
            DVec3::ZERO,
            DVec3::Y,
            DVec3::Y,
        );
        let expected = 22.5f64.to_radians().cos().powf(20.0);
        assert_close(c, DVec3::new(0.5, 0.25, 1.0) * expected);
    }

    #[test]
    fn no_specular_when_the_light_is_behind_the_surface() {
        let light = directional(DVec3::Y);
        let material = Material {
            specular: DVec3::ONE,
            shininess: 0.0,
            ..lambert(0.8)
        };
        let c = shade(
            &model(0.0),
            &material,
            &[light],
            DVec3::ZERO,
            DVec3::Y,
            DVec3::Y,
        );
        assert_eq!(c, DVec3::ZERO);
    }

    #[test]
    fn zero_to_the_zero_is_one() {
        // N.L > 0 but the viewer below the surface puts H below it too: max(N.H, 0) = 0 and
        // 0^0 = 1, so shininess 0 gives the full ks * S.
        let a = 80f64.to_radians();
        let light = directional(-DVec3::new(a.sin(), a.cos(), 0.0));
        let material = Material {
            diffuse: DVec3::ZERO,
            ambient: DVec3::ZERO,
            specular: DVec3::splat(0.3),
            shininess: 0.0,
            ..Material::opengl_default("flat-specular")
        };
        let v = DVec3::NEG_Y;
        assert!(half_vector_cosine(DVec3::Y, -light.direction, v) < 0.0);
        let c = shade(
            &model(0.0),
            &material,
            std::slice::from_ref(&light),
            DVec3::ZERO,
            DVec3::Y,
            v,
        );
        assert_close(c, DVec3::splat(0.3));

        let material = Material {
            shininess: 1.0,
            ..material
        };
        let c = shade(&model(0.0), &material, &[light], DVec3::ZERO, DVec3::Y, v);
        assert_eq!(c, DVec3::ZERO);

        // The spot exponent follows the same rule on the cone's 90 degree boundary.
        assert_eq!(spot_factor(DVec3::NEG_Y, 90.0, 0.0, DVec3::X), 1.0);
        assert_eq!(spot_factor(DVec3::NEG_Y, 90.0, 2.0, DVec3::X), 0.0);
    }

    #[test]
    fn opposite_light_and_viewer_give_zero_half_vector_cosine() {
        let light = point(DVec3::new(0.0, 1.0, 0.0));
        let shiny = |s: f64| Material {
            diffuse: DVec3::ZERO,
            ambient: DVec3::ZERO,
            specular: DVec3::ONE,
            shininess: s,
            ..Material::opengl_default("shiny")
        };
        let v = DVec3::NEG_Y;
        assert_eq!(half_vector_cosine(DVec3::Y, DVec3::Y, v), 0.0);
        let c = shade(
            &model(0.0),
            &shiny(0.0),
            std::slice::from_ref(&light),
            DVec3::ZERO,
            DVec3::Y,
            v,
        );
        assert_eq!(c, DVec3::ONE);
        let c = shade(&model(0.0), &shiny(5.0), &[light], DVec3::ZERO, DVec3::Y, v);
        assert_eq!(c, DVec3::ZERO);
    }

    #[test]
    fn light_at_the_surface_point() {
        let mut light = point(DVec3::new(1.0, 2.0, 3.0));
        let x = light.position;
        let (l, d) = to_light(&light, x, DVec3::Z);
        assert_eq!((l, d), (DVec3::Z, 0.0));

        // k0 > 0: the plain formula, N.L = 1.
        let c = shade(
            &model(0.0),
            &lambert(0.8),
            std::slice::from_ref(&light),
            x,
            DVec3::Z,
            DVec3::Z,
        );
        assert_close(c, DVec3::splat(0.8));

        // k0 = 0: the clamped denominator.
        light.attenuation = DVec3::new(0.0, 1.0, 1.0);
        let c = shade(&model(0.0), &lambert(0.8), &[light], x, DVec3::Z, DVec3::Z);
        assert_close(c, DVec3::splat(0.8 / MIN_ATTENUATION_DENOMINATOR));
        assert!(c.is_finite());
    }

    #[test]
    fn tiny_distance_with_quadratic_attenuation_is_finite() {
        let mut light = point(DVec3::new(1e-200, 0.0, 0.0));
        light.attenuation = DVec3::new(0.0, 0.0, 1.0);
        let c = shade(
            &model(0.0),
            &lambert(0.8),
            &[light],
            DVec3::ZERO,
            DVec3::X,
            DVec3::X,
        );
        assert!(c.is_finite());
        assert_close(c, DVec3::splat(0.8 / MIN_ATTENUATION_DENOMINATOR));
    }

    #[test]
    fn zero_normal_keeps_only_ambient_and_emission() {
        let mut light = point(DVec3::new(0.0, 1.0, 0.0));
        light.ambient = DVec3::splat(0.5);
        let material = Material {
            ambient: DVec3::splat(0.2),
            emission: DVec3::splat(0.05),
            specular: DVec3::ONE,
            shininess: 0.0,
            ..lambert(0.8)
        };
        let c = shade(
            &model(0.1),
            &material,
            &[light],
            DVec3::ZERO,
            DVec3::ZERO,
            DVec3::Y,
        );
        assert_close(c, DVec3::splat(0.05 + 0.2 * 0.1 + 0.2 * 0.5));
    }

    #[test]
    fn huge_shininess_is_finite() {
        let light = directional(DVec3::new(0.3, -1.0, 0.0).normalize());
        let material = Material {
            specular: DVec3::ONE,
            shininess: 10000.0,
            ..lambert(0.0)
        };
        let c = shade(
            &model(0.0),
            &material,
            &[light],
            DVec3::ZERO,
            DVec3::Y,
            DVec3::Y,
        );
        assert!(c.is_finite() && c.min_element() >= 0.0);
        // Exactly on the mirror direction the highlight is still the full ks * S.
        let light = directional(DVec3::NEG_Y);
        let c = shade(
            &model(0.0),
            &material,
            &[light],
            DVec3::ZERO,
            DVec3::Y,
            DVec3::Y,
        );
        assert_close(c, DVec3::ONE);
    }

    #[test]
    fn cutoff_ninety_is_a_hemisphere_and_zero_is_the_axis() {
        let down = DVec3::NEG_Y;
        assert_eq!(cos_cutoff(90.0), 0.0);
        assert_eq!(cos_cutoff(0.0), 1.0);
        // Boundary of the hemisphere lit (exponent 0), just behind it dark.
        assert_eq!(spot_factor(down, 90.0, 0.0, DVec3::X), 1.0);
        let behind = DVec3::new(1.0, -1e-9, 0.0).normalize();
        assert_eq!(spot_factor(down, 90.0, 0.0, behind), 0.0);
        // Cutoff 0: the axis only.
        assert_eq!(spot_factor(down, 0.0, 5.0, DVec3::Y), 1.0);
        let off = DVec3::new(1e-6, 1.0, 0.0).normalize();
        assert_eq!(spot_factor(down, 0.0, 5.0, off), 0.0);
    }

    #[test]
    fn random_inputs_give_finite_non_negative_colours() {
        let mut rng = Rng::new(0x1a3b_5c7d);
        for case in 0..20_000 {
            let x = DVec3::new(
                rng.range(-10.0, 10.0),
                rng.range(-10.0, 10.0),
                rng.range(-10.0, 10.0),
            );
            let n = match rng.next_u64() % 8 {
                0 => DVec3::ZERO,
                _ => rng.direction(),
            };
            let light_count = (rng.next_u64() % 4) as usize;
            let lights: Vec<PosedLight> = (0..light_count)
                .map(|_| {
                    let kind = match rng.next_u64() % 3 {
                        0 => LightKind::Directional,
                        1 => LightKind::Point,
                        _ => LightKind::Spot,
                    };
                    let position = match rng.next_u64() % 6 {
                        0 => x,
                        1 => x + rng.direction() * 1e-300,
                        _ => x + rng.direction() * rng.range(0.0, 20.0),
                    };
                    let mut attenuation = DVec3::new(
                        rng.pick(&[0.0, 1.0], 0.0, 3.0),
                        rng.pick(&[0.0], 0.0, 3.0),
                        rng.pick(&[0.0], 0.0, 3.0),
                    );
                    if attenuation == DVec3::ZERO {
                        attenuation.z = 1.0;
                    }
                    PosedLight {
                        kind,
                        position,
                        direction: rng.direction(),
                        ambient: rng.colour(2.0),
                        diffuse: rng.colour(2.0),
                        specular: rng.colour(2.0),
                        attenuation,
                        cutoff: rng.pick(&[0.0, 90.0], 0.0, 90.0),
                        exponent: rng.pick(&[0.0, 128.0], 0.0, 128.0),
                    }
                })
                .collect();
            let material = Material {
                ambient: rng.colour(1.0),
                diffuse: rng.colour(1.0),
                specular: rng.colour(1.0),
                emission: rng.colour(1.0),
                shininess: rng.pick(&[0.0, 10000.0, 1.0], 0.0, 200.0),
                ..Material::opengl_default("random")
            };
            let lm = LightModel {
                ambient: rng.colour(1.0),
                local_viewer: false,
                two_side: false,
            };
            // Sometimes the viewer exactly opposite the first light, to reach L + V = 0.
            let v = match (rng.next_u64() % 4, lights.first()) {
                (0, Some(light)) => -to_light(light, x, n).0,
                _ => rng.direction(),
            };
            let c = shade(&lm, &material, &lights, x, n, v);
            assert!(
                c.is_finite() && c.min_element() >= 0.0,
                "case {case}: {c} from x {x} n {n} v {v} lights {lights:?} material {material:?}"
            );
        }
    }
}
