//! Ranges and directions: the bounds a number is checked against, the words that describe them,
//! and unit vectors that refuse a zero length.

use glam::DVec3;

use super::walk::{Ctx, Val};
use super::{Result, SceneErrorKind};

#[derive(Clone, Copy)]
pub(super) enum Bound {
    Open,
    Incl(f64),
    Excl(f64),
}

impl Bound {
    pub(super) fn admits_above(self, x: f64) -> bool {
        match self {
            Bound::Open => true,
            Bound::Incl(b) => x >= b,
            Bound::Excl(b) => x > b,
        }
    }

    pub(super) fn admits_below(self, x: f64) -> bool {
        match self {
            Bound::Open => true,
            Bound::Incl(b) => x <= b,
            Bound::Excl(b) => x < b,
        }
    }
}

/// A bound for messages: plain digits where they read well, else the exponent form (`1e30`, not
/// 31 digits).
struct Shown(f64);

impl std::fmt::Display for Shown {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let x = self.0;
        if x == 0.0 || (1e-4..1e9).contains(&x.abs()) {
            write!(f, "{x}")
        } else {
            write!(f, "{x:e}")
        }
    }
}

/// The largest coordinate a light position, a light's motion or the camera may have (1e37). The
/// renderer works in single precision relative to the camera: positions, their differences from
/// the eye and the differences of those must all stay below `f32::MAX` (3.4e38) with room to
/// spare (issue 15: light positions were not range-checked at all).
pub const MAX_COORDINATE: f64 = 1e37;

/// Checks that each coordinate of a point is within [`MAX_COORDINATE`].
pub(super) fn coordinates_in_range(cx: &Ctx, v: &Val, p: DVec3, what: &str) -> Result<()> {
    components_in(
        cx,
        v,
        p,
        Bound::Incl(-MAX_COORDINATE),
        Bound::Incl(MAX_COORDINATE),
        &format!("{what}: the renderer works in single precision"),
    )
}

/// "allowed 0 to 90 (degrees)" and the like.
pub(super) fn describe_range(lo: Bound, hi: Bound, unit: &str) -> String {
    let text = match (lo, hi) {
        (Bound::Incl(a), Bound::Incl(b)) => format!("allowed {} to {}", Shown(a), Shown(b)),
        (Bound::Excl(a), Bound::Excl(b)) => {
            format!("allowed more than {} and less than {}", Shown(a), Shown(b))
        }
        (Bound::Excl(a), Bound::Incl(b)) => {
            format!("allowed more than {}, up to {}", Shown(a), Shown(b))
        }
        (Bound::Incl(a), Bound::Excl(b)) => {
            format!("allowed {} or more, less than {}", Shown(a), Shown(b))
        }
        (Bound::Excl(a), Bound::Open) => format!("allowed more than {}", Shown(a)),
        (Bound::Incl(a), Bound::Open) => format!("allowed {} or more", Shown(a)),
        (Bound::Open, Bound::Excl(b)) => format!("allowed less than {}", Shown(b)),
        (Bound::Open, Bound::Incl(b)) => format!("allowed up to {}", Shown(b)),
        (Bound::Open, Bound::Open) => "allowed any finite number".to_string(),
    };
    if unit.is_empty() {
        text
    } else {
        format!("{text} ({unit})")
    }
}

/// The unit vector along `d`, or `None` for a zero (or non-finite) one. Dividing by the largest
/// component first keeps tiny and huge vectors from underflowing or overflowing the length.
pub(super) fn unit_along(d: DVec3) -> Option<DVec3> {
    let largest = d.abs().max_element();
    if largest > 0.0 && largest.is_finite() {
        (d / largest).try_normalize()
    } else {
        None
    }
}

/// Normalises a direction, rejecting one of zero length.
pub(super) fn nonzero(cx: &Ctx, v: &Val, d: DVec3) -> Result<DVec3> {
    unit_along(d).ok_or_else(|| {
        v.err(
            cx,
            SceneErrorKind::ZeroVector,
            format!(
                "{} has zero length: a direction needs a non-zero length",
                v.shown(cx)
            ),
        )
    })
}

/// Checks each component of a vector value against a range, naming the offending element.
pub(super) fn components_in(
    cx: &Ctx,
    v: &Val,
    c: DVec3,
    lo: Bound,
    hi: Bound,
    unit: &str,
) -> Result<()> {
    for (i, x) in c.to_array().into_iter().enumerate() {
        if !(lo.admits_above(x) && hi.admits_below(x)) {
            let element = v.element(i).unwrap_or_else(|| v.clone());
            return Err(element.err(
                cx,
                SceneErrorKind::OutOfRange,
                format!(
                    "{} is out of range: {}",
                    element.shown(cx),
                    describe_range(lo, hi, unit)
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
    fn out_of_range_reads_as_one_paragraph() {
        let text = with_camera(
            "\n[[light]]\ntype = \"spot\"\nposition = [0, 1, 0]\ndirection = [0, -1, 0]\n\
             cutoff = 95\n",
        );
        let e = fails(&text, 9, "light[0].cutoff", "");
        assert!(matches!(e.kind(), SceneErrorKind::OutOfRange));
        assert_eq!(
            e.to_string(),
            "scenes/room.toml:9:10: light[0].cutoff = 95 is out of range: allowed 0 to 90 (degrees)"
        );
    }

    #[test]
    fn ranges_are_enforced() {
        let light = |extra: &str| {
            with_camera(&format!(
                "[[light]]\ntype = \"spot\"\nposition = [0, 1, 0]\ndirection = [0, -1, 0]\n{extra}\n"
            ))
        };
        let cases: &[(String, usize, &str, &str)] = &[
            (with_camera("fov_y = 180\n"), 4, "camera.fov_y", "allowed 0.01 or more, less than 180 (degrees"),
            (with_camera("fov_y = 0.001\n"), 4, "camera.fov_y", "below single precision's resolution"),
            (with_camera("near = 1e-39\n"), 4, "camera.near", "allowed 1.1754943508222875e-38 or more"),
            (light("diffuse = [0, 2e30, 0]"), 8, "light[0].diffuse[1]", "allowed 0 to 1e30"),
            (with_camera("[[light]]\ntype = \"point\"\nposition = [0, -2e37, 0]\n"), 6, "light[0].position[1]", "allowed -1e37 to 1e37"),
            (light("attenuation = [1, 1e39, 0]"), 8, "light[0].attenuation[1]", "single precision"),
            (light("motion = { type = \"orbit\", center = [0, 0, 0], radius = 1e38, period = 1 }"), 8, "light[0].motion.radius", "allowed 0 to 1e37"),
            (light("motion = { type = \"path\", points = [[0, 0, 0], [1e38, 0, 0]], period = 1 }"), 8, "light[0].motion.points[1][0]", "allowed -1e37 to 1e37"),
            (with_camera("fov_y = 0\n"), 4, "camera.fov_y", "less than 180"),
            (with_camera("near = 0\n"), 4, "camera.near", "allowed 1.1754943508222875e-38 or more"),
            (with_camera("near = 10\nfar = 10\n"), 5, "camera.far", "must be less than camera.far"),
            (with_camera("near = 200\n"), 4, "camera.near", "must be less than camera.far = 100"),
            (with_camera("[output]\nwidth = 0\n"), 5, "output.width", "allowed 1 to 65536 (pixels)"),
            (with_camera("[output]\nheight = 70000\n"), 5, "output.height", "allowed 1 to 65536"),
            (with_camera("[output]\nwidth = -3\n"), 5, "output.width", "out of range"),
            (with_camera("[output]\nsamples = 3\n"), 5, "output.samples", "allowed 1, 2, 4 or 8"),
            (with_camera("[output]\nbackground = [0, -0.5, 0]\n"), 5, "output.background[1]", "allowed 0 to 1e30"),
            (with_camera("[render]\nmax_depth = 65\n"), 5, "render.max_depth", "allowed 0 to 64"),
            (with_camera("[render]\nmin_weight = 1.5\n"), 5, "render.min_weight", "allowed 0 to 1"),
            (with_camera("[animation]\nduration = 0\n"), 5, "animation.duration", "allowed more than 0"),
            (with_camera("[animation]\nfps = 0\n"), 5, "animation.fps", "allowed more than 0, up to 1000"),
            (with_camera("[animation]\nfps = 1001\n"), 5, "animation.fps", "up to 1000"),
            (light("exponent = 129"), 8, "light[0].exponent", "allowed 0 to 128"),
            (light("cutoff = -1"), 8, "light[0].cutoff", "allowed 0 to 90"),
            (light("diffuse = [1, 1, -1]"), 8, "light[0].diffuse[2]", "allowed 0 to 1e30"),
            (with_camera("[[material]]\nname = \"m\"\nshininess = 10001\n"), 6, "material[0].shininess", "allowed 0 to 10000"),
            (with_camera("[[material]]\nname = \"m\"\nreflectance = [1.1, 0, 0]\n"), 6, "material[0].reflectance[0]", "allowed 0 to 1"),
            (with_camera("[[material]]\nname = \"m\"\nior = 0\n"), 6, "material[0].ior", "allowed more than 0"),
            (with_camera("[[material]]\nname = \"m\"\nkappa = [1, -1, 1]\n"), 6, "material[0].kappa[1]", "allowed 0 or more"),
            (with_camera("[[object]]\nsphere = { radius = 0 }\n"), 5, "object[0].sphere.radius", "allowed more than 0"),
            (with_camera("[[object]]\nsphere = { segments = 2 }\n"), 5, "object[0].sphere.segments", "allowed 3 to 4096"),
            (with_camera("[[object]]\nsphere = { segments = 5000 }\n"), 5, "object[0].sphere.segments", "allowed 3 to 4096"),
            (with_camera("[[object]]\nplane = { size = [1, 0] }\n"), 5, "object[0].plane.size[1]", "allowed more than 0"),
            (with_camera("[[object]]\nplane = { size = -2 }\n"), 5, "object[0].plane.size", "allowed more than 0"),
            (with_camera("[[object]]\nplane = { segments = 0 }\n"), 5, "object[0].plane.segments", "allowed 1 to 1024"),
            (with_camera("[[object]]\nsphere = {}\nscale = [1, 0, 1]\n"), 6, "object[0].scale[1]", "must be non-zero"),
            (with_camera("[[object]]\nsphere = {}\nscale = 0\n"), 6, "object[0].scale", "must be non-zero"),
            (light("motion = { type = \"path\", points = [[0, 0, 0]], period = 1 }"), 8, "light[0].motion.points", "a path needs at least 2"),
            (light("motion = { type = \"path\", points = [[0, 0, 0], [1, 0, 0]], period = 0 }"), 8, "light[0].motion.period", "allowed more than 0"),
            (light("motion = { type = \"orbit\", center = [0, 0, 0], radius = -1, period = 1 }"), 8, "light[0].motion.radius", "allowed 0 to 1e37"),
            (light("motion = { type = \"orbit\", center = [0, 0, 0], radius = 1, period = -1 }"), 8, "light[0].motion.period", "allowed more than 0"),
            (light("motion = { type = \"pendulum\", pivot = [0, 0, 0], length = 0, amplitude = 10 }"), 8, "light[0].motion.length", "allowed more than 0"),
            (light("motion = { type = \"pendulum\", pivot = [0, 0, 0], length = 1, amplitude = 180 }"), 8, "light[0].motion.amplitude", "allowed 0 to 179.9 (degrees)"),
            (light("motion = { type = \"pendulum\", pivot = [0, 0, 0], length = 1, amplitude = 5, gravity = 0 }"), 8, "light[0].motion.gravity", "allowed more than 0"),
            (light("motion = { type = \"pendulum\", pivot = [0, 0, 0], length = 1, amplitude = 5, damping = -1 }"), 8, "light[0].motion.damping", "allowed 0 or more"),
        ];
        for (text, line, key, fragment) in cases {
            let e = fails(text, *line, key, fragment);
            assert!(
                matches!(e.kind(), SceneErrorKind::OutOfRange),
                "kind of {e}"
            );
        }
    }

    #[test]
    fn degenerate_directions_are_rejected() {
        let e = fails(
            &with_camera("[[light]]\ntype = \"directional\"\ndirection = [0, 0, 0]\n"),
            6,
            "light[0].direction",
            "has zero length",
        );
        assert!(matches!(e.kind(), SceneErrorKind::ZeroVector));
        fails(
            &with_camera("up = [0, 0, 0]\n"),
            4,
            "camera.up",
            "has zero length",
        );
        fails(
            &with_camera("[[object]]\nplane = { normal = [0, 0, 0] }\n"),
            5,
            "object[0].plane.normal",
            "has zero length",
        );
        fails(
            &with_camera(
                "[[light]]\ntype = \"point\"\nposition = [0, 0, 0]\n\
                 motion = { type = \"orbit\", center = [0, 0, 0], axis = [0, 0, 0], radius = 1, period = 1 }\n",
            ),
            7,
            "light[0].motion.axis",
            "has zero length",
        );
        fails(
            &with_camera("[[light]]\ntype = \"spot\"\nposition = [1, 1, 1]\naim_at = [1, 1, 1]\n"),
            7,
            "light[0].aim_at",
            "the light's own position",
        );
        let e = fails(
            "[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\nup = [0, 0, -2]\n",
            4,
            "camera.up",
            "parallel to the view direction",
        );
        assert!(matches!(e.kind(), SceneErrorKind::Parallel));
        fails(
            "[camera]\neye = [0, 5, 0]\ntarget = [0, 0, 0]\n",
            3,
            "camera.target",
            "default camera.up",
        );
        let e = fails(
            "[camera]\neye = [1, 2, 3]\ntarget = [1, 2, 3]\n",
            3,
            "camera.target",
            "the same point as camera.eye",
        );
        assert!(matches!(e.kind(), SceneErrorKind::EyeIsTarget));
    }

    #[test]
    fn tiny_and_huge_directions_normalise() {
        let s = parse(&with_camera(
            "[[light]]\ntype = \"directional\"\ndirection = [0, -1e-200, 0]\n\
             [[light]]\ntype = \"directional\"\ndirection = [1e300, 0, 0]\n",
        ))
        .expect("valid scene");
        assert_eq!(s.lights[0].direction, DVec3::NEG_Y);
        assert_eq!(s.lights[1].direction, DVec3::X);
    }
}
