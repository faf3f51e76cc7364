//! The single tables: `[output]`, `[camera]`, `[lighting]`, `[render]` and `[animation]`.

use glam::DVec3;
use toml_edit::Value;

use crate::scene::types::{
    Animation, Camera, Encoding, LightModel, Mode, Output, RenderSettings, Shading,
};

use super::bounds::{nonzero, unit_along, Bound};
use super::walk::{Ctx, Tbl};
use super::{Result, SceneErrorKind};

const OUTPUT_KEYS: &[&str] = &["width", "height", "samples", "encoding", "background"];
const CAMERA_KEYS: &[&str] = &["eye", "target", "up", "fov_y", "near", "far"];
const LIGHTING_KEYS: &[&str] = &["ambient", "local_viewer", "two_side"];
const RENDER_KEYS: &[&str] = &["mode", "shading", "shadows", "max_depth", "min_weight"];
const ANIMATION_KEYS: &[&str] = &["duration", "fps"];

/// Below this sine of the angle between them two directions count as parallel.
const PARALLEL_SINE: f64 = 1e-6;
/// The narrowest `fov_y` (degrees): below it the single-precision rounding of view coordinates
/// (2^-24 of the distance) reaches a third of a pixel at 1000 pixels' height, and the projection's
/// focal scale `1 / tan(fov_y / 2)` heads for overflow (issue 15: `fov_y = 1e-300` rendered black).
pub const MIN_FOV_Y: f64 = 0.01;

pub(super) fn parse_output(cx: &Ctx, t: &Tbl) -> Result<Output> {
    t.check_keys(cx, OUTPUT_KEYS)?;
    let samples = match t.val_opt(cx, "samples")? {
        None => 1,
        Some(v) => match v.value {
            Value::Integer(n) if [1, 2, 4, 8].contains(n.value()) => *n.value() as u32,
            Value::Integer(_) => {
                return Err(v.err(
                    cx,
                    SceneErrorKind::OutOfRange,
                    format!("{} is not allowed: allowed 1, 2, 4 or 8", v.shown(cx)),
                ))
            }
            _ => return Err(v.wrong_type(cx, "an integer (1, 2, 4 or 8)")),
        },
    };
    Ok(Output {
        width: t.int_in(cx, "width", 800, 1, 65536, "pixels")?,
        height: t.int_in(cx, "height", 600, 1, 65536, "pixels")?,
        samples,
        encoding: t.choice(
            cx,
            "encoding",
            Encoding::Srgb,
            &[("srgb", Encoding::Srgb), ("linear", Encoding::Linear)],
        )?,
        background: t.colour(cx, "background", DVec3::ZERO)?,
    })
}

pub(super) fn parse_camera(cx: &Ctx, t: &Tbl) -> Result<Camera> {
    t.check_keys(cx, CAMERA_KEYS)?;
    let eye = t
        .vec3_opt(cx, "eye")?
        .ok_or_else(|| t.missing(cx, "eye", "the camera needs an eye position [x, y, z]"))?;
    let (target, target_val) = t
        .vec3_opt(cx, "target")?
        .ok_or_else(|| t.missing(cx, "target", "the camera needs a target point [x, y, z]"))?;
    let (eye, eye_val) = eye;
    super::bounds::coordinates_in_range(cx, &eye_val, eye, "camera.eye")?;
    super::bounds::coordinates_in_range(cx, &target_val, target, "camera.target")?;
    let view = target - eye;
    if !view.is_finite() {
        return Err(target_val.err(
            cx,
            SceneErrorKind::OutOfRange,
            format!(
                "{} is too far from camera.eye for double precision",
                target_val.shown(cx)
            ),
        ));
    }
    let scale = eye.abs().max_element().max(target.abs().max_element());
    // Scaled first: the plain length squares the components and underflows to 0 for points
    // 1e-300 apart, which double precision resolves perfectly well (issue 15).
    let largest = view.abs().max_element();
    let distance = if largest > 0.0 {
        largest * (view / largest).length()
    } else {
        0.0
    };
    let view_dir = match unit_along(view) {
        Some(d) if distance > 1e-12 * scale => d,
        _ => {
            // Say which it is: the same point, or two points too close for their magnitude.
            let why = if view == DVec3::ZERO {
                "is the same point as camera.eye".to_string()
            } else {
                format!(
                    "is only {distance:.3e} from camera.eye, less than 1e-12 of their distance \
                     from the origin ({scale:.3e}): the view direction between them would be \
                     mostly rounding error"
                )
            };
            return Err(target_val.err(
                cx,
                SceneErrorKind::EyeIsTarget,
                format!(
                    "{} {why}: the camera needs a clear view direction",
                    target_val.shown(cx)
                ),
            ));
        }
    };
    let up = match t.vec3_opt(cx, "up")? {
        Some((up, v)) => {
            let unit = nonzero(cx, &v, up)?;
            if unit.cross(view_dir).length() < PARALLEL_SINE {
                return Err(v.err(
                    cx,
                    SceneErrorKind::Parallel,
                    format!(
                        "{} is parallel to the view direction (target - eye): \
                         choose an up that is not",
                        v.shown(cx)
                    ),
                ));
            }
            up
        }
        None => {
            let up = DVec3::Y;
            if up.cross(view_dir).length() < PARALLEL_SINE {
                return Err(target_val.err(
                    cx,
                    SceneErrorKind::Parallel,
                    "the camera looks straight up or down, parallel to the default \
                     camera.up = [0, 1, 0]: set camera.up to another direction"
                        .to_string(),
                ));
            }
            up
        }
    };
    let fov_y = t.num_in(
        cx,
        "fov_y",
        45.0,
        Bound::Incl(MIN_FOV_Y),
        Bound::Excl(180.0),
        "degrees; a narrower view is below single precision's resolution",
    )?;
    // The depth of a point at distance z is about near / z in single precision, and the GPU
    // flushes subnormal numbers to zero: near itself and near / far must be normal f32 numbers
    // (issue 15: near = 1e-39 rendered black).
    let min_normal = f64::from(f32::MIN_POSITIVE);
    let near = t.num_in(
        cx,
        "near",
        0.1,
        Bound::Incl(min_normal),
        Bound::Open,
        "the smallest normal single-precision number; a smaller one is flushed to zero",
    )?;
    let far = t.num_in(cx, "far", 100.0, Bound::Excl(0.0), Bound::Open, "")?;
    if near >= far {
        let (v, key) = match t.val_opt(cx, "far")? {
            Some(v) => (Some(v), "far"),
            None => (t.val_opt(cx, "near")?, "near"),
        };
        let message = format!(
            "camera.near = {near} must be less than camera.far = {far}: the view volume would \
             be empty"
        );
        return Err(match v {
            Some(v) => v.err(cx, SceneErrorKind::OutOfRange, message),
            None => cx.error(SceneErrorKind::OutOfRange, None, &t.child(key), message),
        });
    }
    if near / far < min_normal {
        let message = format!(
            "camera.near / camera.far = {:e} is below single precision's smallest normal number \
             ({min_normal:e}): depths near the far plane would be flushed to zero and vanish; \
             raise near or lower far",
            near / far
        );
        return Err(match t.val_opt(cx, "far")? {
            Some(v) => v.err(cx, SceneErrorKind::OutOfRange, message),
            None => cx.error(SceneErrorKind::OutOfRange, None, &t.child("far"), message),
        });
    }
    Ok(Camera {
        eye,
        target,
        up,
        fov_y,
        near,
        far,
    })
}

pub(super) fn parse_lighting(cx: &Ctx, t: &Tbl) -> Result<LightModel> {
    t.check_keys(cx, LIGHTING_KEYS)?;
    Ok(LightModel {
        ambient: t.colour(cx, "ambient", DVec3::splat(0.2))?,
        local_viewer: t.boolean(cx, "local_viewer", false)?,
        two_side: t.boolean(cx, "two_side", false)?,
    })
}

pub(super) fn parse_render(cx: &Ctx, t: &Tbl) -> Result<RenderSettings> {
    t.check_keys(cx, RENDER_KEYS)?;
    Ok(RenderSettings {
        mode: t.choice(
            cx,
            "mode",
            Mode::Auto,
            &[
                ("raster", Mode::Raster),
                ("hybrid", Mode::Hybrid),
                ("raytrace", Mode::Raytrace),
                ("auto", Mode::Auto),
            ],
        )?,
        shading: t.choice(
            cx,
            "shading",
            Shading::Pixel,
            &[("vertex", Shading::Vertex), ("pixel", Shading::Pixel)],
        )?,
        shadows: t.boolean(cx, "shadows", false)?,
        max_depth: t.int_in(cx, "max_depth", 5, 0, 64, "")?,
        min_weight: t.num_in(
            cx,
            "min_weight",
            0.001,
            Bound::Incl(0.0),
            Bound::Incl(1.0),
            "",
        )?,
    })
}

pub(super) fn parse_animation(cx: &Ctx, t: &Tbl) -> Result<Animation> {
    t.check_keys(cx, ANIMATION_KEYS)?;
    Ok(Animation {
        duration: t.num_in(
            cx,
            "duration",
            4.0,
            Bound::Excl(0.0),
            Bound::Incl(86400.0),
            "seconds",
        )?,
        fps: t.num_in(
            cx,
            "fps",
            25.0,
            Bound::Excl(0.0),
            Bound::Incl(1000.0),
            "frames per second",
        )?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::format::testing::*;
    use crate::scene::types::{Geometry, Interpolation, Material, Motion, Transform};

    #[test]
    fn defaults_are_specs() {
        let s = parse(CAMERA).expect("valid scene");
        assert_eq!(
            s.output,
            Output {
                width: 800,
                height: 600,
                samples: 1,
                encoding: Encoding::Srgb,
                background: DVec3::ZERO,
            }
        );
        assert_eq!(s.camera.up, DVec3::Y);
        assert_eq!(
            (s.camera.fov_y, s.camera.near, s.camera.far),
            (45.0, 0.1, 100.0)
        );
        assert_eq!(
            s.lighting,
            LightModel {
                ambient: DVec3::splat(0.2),
                local_viewer: false,
                two_side: false,
            }
        );
        assert_eq!(
            s.render,
            RenderSettings {
                mode: Mode::Auto,
                shading: Shading::Pixel,
                shadows: false,
                max_depth: 5,
                min_weight: 0.001,
            }
        );
        assert_eq!((s.animation.duration, s.animation.fps), (4.0, 25.0));
        assert!(s.lights.is_empty() && s.materials.is_empty() && s.objects.is_empty());

        let s = parse(&with_camera(
            "[[light]]\ntype = \"spot\"\nposition = [0, 1, 0]\ndirection = [0, -1, 0]\n\
             [[light]]\ntype = \"point\"\nposition = [0, 1, 0]\n\
             [[material]]\nname = \"m\"\n\
             [[object]]\nsphere = {}\n\
             [[object]]\nplane = {}\n\
             [[light]]\ntype = \"point\"\nposition = [0, 0, 0]\n\
             motion = { type = \"orbit\", center = [0, 0, 0], radius = 0, period = 1 }\n\
             [[light]]\ntype = \"point\"\nposition = [0, 0, 0]\n\
             motion = { type = \"path\", points = [[0, 0, 0], [1, 1, 1]], period = 1 }\n\
             [[light]]\ntype = \"point\"\nposition = [0, 0, 0]\n\
             motion = { type = \"pendulum\", pivot = [0, 0, 0], length = 1, amplitude = 0 }\n",
        ))
        .expect("valid scene");
        let spot = &s.lights[0];
        assert_eq!(
            (spot.ambient, spot.diffuse, spot.specular),
            (DVec3::ZERO, DVec3::ONE, DVec3::ONE)
        );
        assert_eq!(spot.attenuation, DVec3::X);
        assert_eq!((spot.cutoff, spot.exponent), (30.0, 0.0));
        assert_eq!((spot.aim_at, spot.motion.clone()), (None, None));
        assert_eq!(s.lights[1].direction, DVec3::NEG_Z);
        assert_eq!(
            s.materials,
            [
                Material::opengl_default("m"),
                Material::opengl_default("default")
            ]
        );
        assert_eq!(
            s.objects[0].geometry,
            Geometry::Sphere {
                center: DVec3::ZERO,
                radius: 1.0,
                segments: 64,
            }
        );
        assert_eq!(s.objects[0].transform, Transform::default());
        assert_eq!(
            s.objects[1].geometry,
            Geometry::Plane {
                center: DVec3::ZERO,
                normal: DVec3::Y,
                size: [10.0, 10.0],
                segments: 1,
            }
        );
        assert_eq!(
            (s.objects[0].material, s.objects[1].material),
            (Some(1), Some(1))
        );
        assert_eq!(
            s.lights[2].motion,
            Some(Motion::Orbit {
                center: DVec3::ZERO,
                axis: DVec3::Y,
                radius: 0.0,
                period: 1.0,
                phase: 0.0,
            })
        );
        assert_eq!(
            s.lights[3].motion,
            Some(Motion::Path {
                points: vec![DVec3::ZERO, DVec3::ONE],
                period: 1.0,
                interpolation: Interpolation::Linear,
                looped: true,
            })
        );
        assert_eq!(
            s.lights[4].motion,
            Some(Motion::Pendulum {
                pivot: DVec3::ZERO,
                length: 1.0,
                amplitude: 0.0,
                plane_normal: DVec3::Z,
                damping: 0.0,
                gravity: 9.81,
            })
        );
    }

    #[test]
    fn unknown_enum_strings_list_the_allowed_values() {
        let e = fails(
            &with_camera("[render]\nmode = \"rastr\"\n"),
            5,
            "render.mode",
            "allowed \"raster\", \"hybrid\", \"raytrace\" or \"auto\" (did you mean \"raster\"?)",
        );
        assert!(matches!(e.kind(), SceneErrorKind::UnknownValue { .. }));
        fails(
            &with_camera("[output]\nencoding = \"gamma\"\n"),
            5,
            "output.encoding",
            "\"srgb\" or \"linear\"",
        );
        fails(
            &with_camera("[render]\nshading = \"flat\"\n"),
            5,
            "render.shading",
            "\"vertex\" or \"pixel\"",
        );
        fails(
            &with_camera("[[light]]\ntype = \"area\"\n"),
            5,
            "light[0].type",
            "\"directional\", \"point\" or \"spot\"",
        );
        fails(
            &with_camera("[[material]]\nname = \"m\"\nfresnel = \"exakt\"\n"),
            6,
            "material[0].fresnel",
            "did you mean \"exact\"?",
        );
        fails(
            &with_camera(
                "[[light]]\ntype = \"point\"\nposition = [0, 0, 0]\n\
                 motion = { type = \"path\", points = [[0, 0, 0], [1, 0, 0]], period = 1, interpolation = \"cubic\" }\n",
            ),
            7,
            "light[0].motion.interpolation",
            "\"linear\" or \"catmull-rom\"",
        );
        fails(
            &with_camera(
                "[[light]]\ntype = \"point\"\nposition = [0, 0, 0]\nmotion = { type = \"spin\" }\n",
            ),
            7,
            "light[0].motion.type",
            "\"orbit\", \"path\" or \"pendulum\"",
        );
    }

    #[test]
    fn required_keys_are_demanded() {
        let e = parse("[output]\nwidth = 3\n").expect_err("no camera");
        assert!(matches!(e.kind(), SceneErrorKind::MissingKey));
        assert_eq!((e.line(), e.key()), (None, Some("camera")));
        let e = fails(
            "\n[camera]\neye = [0, 0, 1]\n",
            2,
            "camera.target",
            "camera.target is missing",
        );
        assert!(matches!(e.kind(), SceneErrorKind::MissingKey));
        fails(
            "[camera]\ntarget = [0, 0, 1]\n",
            1,
            "camera.eye",
            "camera.eye is missing",
        );
        fails(
            &with_camera("\n[[light]]\nposition = [0, 0, 0]\n"),
            5,
            "light[0].type",
            "needs a type",
        );
        fails(
            &with_camera("[[light]]\ntype = \"point\"\n"),
            4,
            "light[0].position",
            "needs a position",
        );
        fails(
            &with_camera("[[light]]\ntype = \"spot\"\n"),
            4,
            "light[0].position",
            "needs a position",
        );
        fails(
            &with_camera("[[light]]\ntype = \"directional\"\n"),
            4,
            "light[0].direction",
            "needs a direction",
        );
        fails(
            &with_camera("[[light]]\ntype = \"spot\"\nposition = [0, 0, 0]\n"),
            4,
            "light[0].direction",
            "a direction [x, y, z], an aim_at point or a pendulum motion",
        );
        fails(
            &with_camera("[[material]]\ndiffuse = [1, 1, 1]\n"),
            4,
            "material[0].name",
            "needs a name",
        );
        fails(
            &with_camera("[[object]]\nmaterial = \"m\"\n"),
            4,
            "object[0]",
            "exactly one of mesh",
        );
        let e = fails(
            &with_camera("[[object]]\nsphere = {}\nplane = {}\n"),
            6,
            "object[0].plane",
            "has both sphere and plane",
        );
        assert!(matches!(e.kind(), SceneErrorKind::Conflict));
        fails(
            &with_camera("[[light]]\ntype = \"point\"\nposition = [0, 0, 0]\nmotion = { type = \"orbit\", center = [0, 0, 0], radius = 1 }\n"),
            7,
            "light[0].motion.period",
            "is missing",
        );
        fails(
            &with_camera(
                "[[light]]\ntype = \"point\"\nposition = [0, 0, 0]\nmotion = { radius = 1 }\n",
            ),
            7,
            "light[0].motion.type",
            "needs a type",
        );
    }
}
