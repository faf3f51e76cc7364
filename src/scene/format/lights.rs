//! `[[light]]` tables and the `motion` of a light: orbit, path and pendulum.

use glam::DVec3;

use crate::scene::animation::{Pendulum, MAX_PENDULUM_STEPS, MIN_PENDULUM_PERIOD};
use crate::scene::types::{Animation, Interpolation, Light, LightKind, Motion};

use super::bounds::{
    components_in, coordinates_in_range, nonzero, unit_along, Bound, MAX_COORDINATE,
};
use super::walk::{Ctx, Node, Tbl, Val};
use super::{Result, SceneErrorKind};

const LIGHT_KEYS: &[&str] = &[
    "type",
    "position",
    "direction",
    "ambient",
    "diffuse",
    "specular",
    "attenuation",
    "cutoff",
    "exponent",
    "aim_at",
    "motion",
];
/// Why orbit radii and rod lengths are bounded, for messages.
const REACH: &str = "the renderer works in single precision";
const ORBIT_KEYS: &[&str] = &["type", "center", "axis", "radius", "period", "phase"];
const PATH_KEYS: &[&str] = &["type", "points", "period", "interpolation", "loop"];
const PENDULUM_KEYS: &[&str] = &[
    "type",
    "pivot",
    "length",
    "amplitude",
    "plane_normal",
    "damping",
    "gravity",
];

/// `animation` is the scene's, already parsed: a damped pendulum must reach its end.
pub(super) fn parse_light(cx: &Ctx, t: &Tbl, animation: &Animation) -> Result<Light> {
    t.check_keys(cx, LIGHT_KEYS)?;
    let kind = match t.val_opt(cx, "type")? {
        Some(v) => v.choice(
            cx,
            "light type",
            &[
                ("directional", LightKind::Directional),
                ("point", LightKind::Point),
                ("spot", LightKind::Spot),
            ],
        )?,
        None => {
            return Err(t.missing(
                cx,
                "type",
                "a light needs a type: \"directional\", \"point\" or \"spot\"",
            ))
        }
    };
    let position = t.vec3_opt(cx, "position")?;
    if let Some((p, v)) = &position {
        coordinates_in_range(cx, v, *p, "a light position")?;
    }
    let direction = match t.vec3_opt(cx, "direction")? {
        Some((d, v)) => Some(nonzero(cx, &v, d)?),
        None => None,
    };
    let ambient = t.colour(cx, "ambient", DVec3::ZERO)?;
    let diffuse = t.colour(cx, "diffuse", DVec3::ONE)?;
    let specular = t.colour(cx, "specular", DVec3::ONE)?;
    let attenuation = match t.vec3_opt(cx, "attenuation")? {
        Some((k, v)) => attenuation(cx, &v, k)?,
        None => DVec3::X,
    };
    let cutoff = t.num_in(
        cx,
        "cutoff",
        30.0,
        Bound::Incl(0.0),
        Bound::Incl(90.0),
        "degrees",
    )?;
    let exponent = t.num_in(
        cx,
        "exponent",
        0.0,
        Bound::Incl(0.0),
        Bound::Incl(128.0),
        "",
    )?;
    let aim_at = t.vec3_opt(cx, "aim_at")?;
    if let Some((p, v)) = &aim_at {
        coordinates_in_range(cx, v, *p, "a point to aim at")?;
    }
    let motion = match t.node("motion") {
        Some(node) => Some((parse_motion(cx, &node, animation)?, node)),
        None => None,
    };

    let kind_name = match kind {
        LightKind::Directional => "a directional",
        LightKind::Point => "a point",
        LightKind::Spot => "a spot",
    };
    if let (Some((_, v)), false) = (&aim_at, kind == LightKind::Spot) {
        return Err(v.err(
            cx,
            SceneErrorKind::MotionNotAllowed,
            format!(
                "{} is not allowed on {kind_name} light: only spot lights can be aimed",
                v.path
            ),
        ));
    }
    let position = match (kind, position) {
        (_, Some((p, _))) => p,
        (LightKind::Directional, None) => DVec3::ZERO,
        (_, None) => {
            return Err(t.missing(
                cx,
                "position",
                &format!("{kind_name} light needs a position [x, y, z]"),
            ))
        }
    };
    let direction = match kind {
        LightKind::Directional => {
            if let Some((_, node)) = &motion {
                return Err(node.err(
                    cx,
                    SceneErrorKind::MotionNotAllowed,
                    format!(
                        "{} is not allowed on a directional light: it has no position to move \
                         (use a point or spot light)",
                        node.path
                    ),
                ));
            }
            direction.ok_or_else(|| {
                t.missing(
                    cx,
                    "direction",
                    "a directional light needs a direction [x, y, z], the way its light travels",
                )
            })?
        }
        LightKind::Point => direction.unwrap_or(DVec3::NEG_Z),
        LightKind::Spot => match (direction, &aim_at) {
            (Some(d), _) => d,
            (None, Some((target, v))) => match unit_along(*target - position) {
                Some(d) => d,
                // A moving spot is re-aimed at every frame, so only a static one is degenerate.
                None if motion.is_some() => DVec3::NEG_Z,
                None => {
                    return Err(v.err(
                        cx,
                        SceneErrorKind::ZeroVector,
                        format!(
                            "{} is the light's own position: a spot needs a point to aim \
                             at that differs from its position",
                            v.shown(cx)
                        ),
                    ))
                }
            },
            // A spot on a pendulum points along the rod (SPEC 2), which hangs down at rest.
            (None, None) if matches!(motion, Some((Motion::Pendulum { .. }, _))) => DVec3::NEG_Y,
            (None, None) => {
                return Err(t.missing(
                    cx,
                    "direction",
                    "a spot light needs a direction [x, y, z], an aim_at point or a pendulum \
                     motion",
                ))
            }
        },
    };
    Ok(Light {
        kind,
        position,
        direction,
        ambient,
        diffuse,
        specular,
        attenuation,
        cutoff,
        exponent,
        aim_at: aim_at.map(|(p, _)| p),
        motion: motion.map(|(m, _)| m),
    })
}

fn attenuation(cx: &Ctx, v: &Val, k: DVec3) -> Result<DVec3> {
    if let Some(i) = k.to_array().iter().position(|&c| c < 0.0) {
        let element = v.element(i).unwrap_or_else(|| v.clone());
        return Err(element.err(
            cx,
            SceneErrorKind::Attenuation,
            format!(
                "{} is negative: attenuation coefficients k0, k1, k2 must be 0 or more",
                element.shown(cx)
            ),
        ));
    }
    // Beyond f32 a coefficient would be infinite on the GPU, and infinity times a zero distance
    // is NaN.
    components_in(
        cx,
        v,
        k,
        Bound::Incl(0.0),
        Bound::Incl(f64::from(f32::MAX)),
        "an attenuation coefficient: the renderer works in single precision",
    )?;
    if k == DVec3::ZERO {
        return Err(v.err(
            cx,
            SceneErrorKind::Attenuation,
            format!(
                "{} is all zero: at least one of k0, k1, k2 must be more than 0 (the \
                 default [1, 0, 0] means no attenuation)",
                v.shown(cx)
            ),
        ));
    }
    Ok(k)
}

fn parse_motion(cx: &Ctx, node: &Node, animation: &Animation) -> Result<Motion> {
    let t = node.table(cx)?;
    #[derive(Clone, Copy)]
    enum Type {
        Orbit,
        Path,
        Pendulum,
    }
    let kind = match t.val_opt(cx, "type")? {
        Some(v) => v.choice(
            cx,
            "motion type",
            &[
                ("orbit", Type::Orbit),
                ("path", Type::Path),
                ("pendulum", Type::Pendulum),
            ],
        )?,
        None => {
            return Err(t.missing(
                cx,
                "type",
                "a motion needs a type: \"orbit\", \"path\" or \"pendulum\"",
            ))
        }
    };
    let point = |t: &Tbl, key: &str, why: &str| -> Result<DVec3> {
        let v = t.required_val(cx, key, why)?;
        let p = v.vec3(cx, "[x, y, z]")?;
        coordinates_in_range(cx, &v, p, "a motion's point")?;
        Ok(p)
    };
    let positive = |key: &str, why: &str| -> Result<f64> {
        let v = t.required_val(cx, key, why)?;
        v.in_range(cx, Bound::Excl(0.0), Bound::Open, "")
    };
    Ok(match kind {
        Type::Orbit => {
            t.check_keys(cx, ORBIT_KEYS)?;
            let center = point(&t, "center", "an orbit needs a center [x, y, z]")?;
            let axis = t.unit(cx, "axis", DVec3::Y)?;
            let radius = t
                .required_val(cx, "radius", "an orbit needs a radius")?
                .in_range(cx, Bound::Incl(0.0), Bound::Incl(MAX_COORDINATE), REACH)?;
            Motion::Orbit {
                center,
                axis,
                radius,
                period: positive("period", "a motion needs a period in seconds")?,
                phase: t.num_in(cx, "phase", 0.0, Bound::Open, Bound::Open, "degrees")?,
            }
        }
        Type::Path => {
            t.check_keys(cx, PATH_KEYS)?;
            let v = t.required_val(
                cx,
                "points",
                "a path needs points = [[x, y, z], ...], at least 2",
            )?;
            let items = v.array(cx, "an array of points [[x, y, z], ...]")?;
            if items.len() < 2 {
                return Err(v.err(
                    cx,
                    SceneErrorKind::OutOfRange,
                    format!(
                        "{} has {} point{}: a path needs at least 2",
                        v.path,
                        items.len(),
                        if items.len() == 1 { "" } else { "s" }
                    ),
                ));
            }
            let points = items
                .iter()
                .map(|p| {
                    let xyz = p.vec3(cx, "[x, y, z]")?;
                    coordinates_in_range(cx, p, xyz, "a path point")?;
                    Ok(xyz)
                })
                .collect::<Result<Vec<_>>>()?;
            Motion::Path {
                points,
                period: positive("period", "a motion needs a period in seconds")?,
                interpolation: t.choice(
                    cx,
                    "interpolation",
                    Interpolation::Linear,
                    &[
                        ("linear", Interpolation::Linear),
                        ("catmull-rom", Interpolation::CatmullRom),
                    ],
                )?,
                looped: t.boolean(cx, "loop", true)?,
            }
        }
        Type::Pendulum => {
            t.check_keys(cx, PENDULUM_KEYS)?;
            let pivot = point(&t, "pivot", "a pendulum needs a pivot [x, y, z]")?;
            let length = t
                .required_val(cx, "length", "a pendulum needs a rod length")?
                .in_range(cx, Bound::Excl(0.0), Bound::Incl(MAX_COORDINATE), REACH)?;
            let amplitude = t
                .required_val(cx, "amplitude", "a pendulum needs an amplitude in degrees")?
                .in_range(cx, Bound::Incl(0.0), Bound::Incl(179.9), "degrees")?;
            let plane_normal = t.unit(cx, "plane_normal", DVec3::Z)?;
            let motion = Motion::Pendulum {
                pivot,
                length,
                amplitude,
                plane_normal,
                damping: t.num_in(cx, "damping", 0.0, Bound::Incl(0.0), Bound::Open, "")?,
                gravity: t.num_in(cx, "gravity", 9.81, Bound::Excl(0.0), Bound::Open, "")?,
            };
            check_pendulum(cx, node, &t, &motion, animation)?;
            motion
        }
    })
}

/// Bounds the simulation's work (issue 15: `length = 1e-300` hung at any time): the small-angle
/// period must be at least [`MIN_PENDULUM_PERIOD`], and a damped pendulum, which is integrated
/// step by step, must reach the end of the animation within [`MAX_PENDULUM_STEPS`] steps.
fn check_pendulum(
    cx: &Ctx,
    node: &Node,
    t: &Tbl,
    motion: &Motion,
    animation: &Animation,
) -> Result<()> {
    let Some(p) = Pendulum::from_motion(motion) else {
        return Ok(());
    };
    let period = p.small_angle_period();
    // NaN (no period) is refused too.
    if period.is_nan() || period < MIN_PENDULUM_PERIOD {
        // Located at the length, as written, since a rod length is the usual slip.
        let length = t.val_opt(cx, "length")?;
        let gravity = match t.val_opt(cx, "gravity")? {
            Some(v) => v.shown(cx),
            None => "the default gravity = 9.81".to_string(),
        };
        let message = format!(
            "{} with {gravity} gives a small-angle period of {period:.3e} s, shorter than the \
             {MIN_PENDULUM_PERIOD:e} s allowed (no frame rate can show it, and gravity / length \
             heads for overflow): use a longer rod or weaker gravity",
            length.as_ref().map_or(node.path.clone(), |v| v.shown(cx)),
        );
        return Err(match length {
            Some(v) => v.err(cx, SceneErrorKind::OutOfRange, message),
            None => node.err(cx, SceneErrorKind::OutOfRange, message),
        });
    }
    let end = animation.duration;
    let steps = end / p.step();
    if steps > MAX_PENDULUM_STEPS as f64 {
        let horizon = p.horizon();
        if horizon < end {
            return Err(node.err(
                cx,
                SceneErrorKind::OutOfRange,
                format!(
                    "{}: a damped pendulum is integrated step by step ({:.3e} s a step, from its \
                     small-angle period of {period:.3e} s), and {MAX_PENDULUM_STEPS} steps \
                     reach {horizon:.6e} s, before the animation ends at {end} s while it still \
                     swings: give it more damping, a longer period or a shorter animation",
                    node.path,
                    p.step()
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::format::testing::*;

    #[test]
    fn attenuation_needs_a_positive_coefficient() {
        let light = |k: &str| {
            with_camera(&format!(
                "[[light]]\ntype = \"point\"\nposition = [0, 0, 0]\nattenuation = {k}\n"
            ))
        };
        let e = fails(
            &light("[0, 0, 0]"),
            7,
            "light[0].attenuation",
            "is all zero",
        );
        assert!(matches!(e.kind(), SceneErrorKind::Attenuation));
        let e = fails(
            &light("[1, -0.5, 0]"),
            7,
            "light[0].attenuation[1]",
            "is negative",
        );
        assert!(matches!(e.kind(), SceneErrorKind::Attenuation));
        assert_eq!(e.column(), Some(19));
    }

    #[test]
    fn motion_and_aim_need_a_light_that_can_use_them() {
        let e = fails(
            &with_camera(
                "[[light]]\ntype = \"directional\"\ndirection = [0, -1, 0]\n\
                 motion = { type = \"orbit\", center = [0, 0, 0], radius = 1, period = 1 }\n",
            ),
            7,
            "light[0].motion",
            "not allowed on a directional light",
        );
        assert!(matches!(e.kind(), SceneErrorKind::MotionNotAllowed));
        fails(
            &with_camera("[[light]]\ntype = \"point\"\nposition = [0, 0, 0]\naim_at = [1, 0, 0]\n"),
            7,
            "light[0].aim_at",
            "only spot lights can be aimed",
        );
        // A sub-table instead of an inline table is located by its header.
        fails(
            &with_camera(
                "[[light]]\ntype = \"directional\"\ndirection = [0, -1, 0]\n\
                 [light.motion]\ntype = \"orbit\"\ncenter = [0, 0, 0]\nradius = 1\nperiod = 1\n",
            ),
            7,
            "light[0].motion",
            "not allowed on a directional light",
        );
    }

    #[test]
    fn a_spot_on_a_pendulum_needs_no_direction() {
        let s = parse(&with_camera(
            "[[light]]\ntype = \"spot\"\nposition = [0, 1, 0]\n\
             motion = { type = \"pendulum\", pivot = [0, 3, 0], length = 2, amplitude = 20 }\n",
        ))
        .expect("valid scene");
        assert_eq!(s.lights[0].direction, DVec3::NEG_Y);
    }
}
