//! `[[light]]` tables and the `motion` of a light: orbit, path and pendulum.

use glam::DVec3;

use crate::scene::types::{Interpolation, Light, LightKind, Motion};

use super::bounds::{nonzero, unit_along, Bound};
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

pub(super) fn parse_light(cx: &Ctx, t: &Tbl) -> Result<Light> {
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
    let motion = match t.node("motion") {
        Some(node) => Some((parse_motion(cx, &node)?, node)),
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
    let position = match (kind, position, &motion) {
        // A directional light's motion is refused below, with the reason that applies to it.
        (LightKind::Directional, Some((p, _)), _) => p,
        (LightKind::Directional, None, _) => DVec3::ZERO,
        (_, Some((_, v)), Some((_, motion_node))) => {
            return Err(v.err(
                cx,
                SceneErrorKind::Conflict,
                format!(
                    "{} and {} are both given: the motion places the light, so leave out the \
                     position",
                    v.path, motion_node.path
                ),
            ))
        }
        (_, Some((p, _)), None) => p,
        // Where the motion puts it at time 0: what a renderer that ignores motion would show.
        (_, None, Some((m, _))) => crate::scene::animation::position(m, 0.0),
        (_, None, None) => {
            return Err(t.missing(
                cx,
                "position",
                &format!(
                    "{kind_name} light needs a position [x, y, z], or a motion that places it"
                ),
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

fn parse_motion(cx: &Ctx, node: &Node) -> Result<Motion> {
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
    let positive = |key: &str, why: &str| -> Result<f64> {
        let v = t.required_val(cx, key, why)?;
        v.in_range(cx, Bound::Excl(0.0), Bound::Open, "")
    };
    Ok(match kind {
        Type::Orbit => {
            t.check_keys(cx, ORBIT_KEYS)?;
            let center = t.required_vec3(cx, "center", "an orbit needs a center [x, y, z]")?;
            let axis = t.unit(cx, "axis", DVec3::Y)?;
            let radius = t
                .required_val(cx, "radius", "an orbit needs a radius")?
                .in_range(cx, Bound::Incl(0.0), Bound::Open, "")?;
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
                .map(|p| p.vec3(cx, "[x, y, z]"))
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
            let pivot = t.required_vec3(cx, "pivot", "a pendulum needs a pivot [x, y, z]")?;
            let length = positive("length", "a pendulum needs a rod length")?;
            let amplitude = t
                .required_val(cx, "amplitude", "a pendulum needs an amplitude in degrees")?
                .in_range(cx, Bound::Incl(0.0), Bound::Incl(179.9), "degrees")?;
            let plane_normal = t.unit(cx, "plane_normal", DVec3::Z)?;
            Motion::Pendulum {
                pivot,
                length,
                amplitude,
                plane_normal,
                damping: t.num_in(cx, "damping", 0.0, Bound::Incl(0.0), Bound::Open, "")?,
                gravity: t.num_in(cx, "gravity", 9.81, Bound::Excl(0.0), Bound::Open, "")?,
            }
        }
    })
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
            "[[light]]\ntype = \"spot\"\n\
             motion = { type = \"pendulum\", pivot = [0, 3, 0], length = 2, amplitude = 20 }\n",
        ))
        .expect("valid scene");
        assert_eq!(s.lights[0].direction, DVec3::NEG_Y);
    }

    #[test]
    fn a_moving_light_needs_no_position_and_refuses_one() {
        let orbit = "motion = { type = \"orbit\", center = [0, 2, 0], radius = 3, period = 4 }\n";
        let s = parse(&with_camera(&format!(
            "[[light]]\ntype = \"point\"\n{orbit}\
             [[light]]\ntype = \"spot\"\naim_at = [0, 0, 0]\n{orbit}"
        )))
        .expect("valid scene");
        for light in &s.lights {
            // Stored where the motion puts it at time 0: center + radius * +x.
            assert_eq!(light.position, DVec3::new(3.0, 2.0, 0.0));
        }
        assert!((s.lights[1].direction - DVec3::new(-3.0, -2.0, 0.0).normalize()).length() < 1e-12);
        let e = fails(
            &with_camera(&format!(
                "[[light]]\ntype = \"spot\"\ndirection = [0, -1, 0]\nposition = [1, 2, 3]\n{orbit}"
            )),
            7,
            "light[0].position",
            "light[0].position and light[0].motion are both given",
        );
        assert!(matches!(e.kind(), SceneErrorKind::Conflict));
        // Without a motion, the position is still required, and the message says what else
        // would do.
        fails(
            &with_camera("[[light]]\ntype = \"point\"\n"),
            4,
            "light[0].position",
            "or a motion that places it",
        );
    }
}
