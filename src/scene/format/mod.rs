//! The TOML scene format (SPEC section 2): parse, validate, resolve names and load meshes into a
//! [`Scene`] whose every value has been checked, with every error located by file, line, column
//! and dotted key path.
//!
//! The document is walked by hand over `toml_edit`'s spanned tree, rather than deserialised, so
//! that each value's position is known when it is found to be wrong.
//!
//! # Choices where SPEC leaves the range open
//!
//! - Every number must be finite; integers are accepted wherever a float is expected, but a float
//!   is not accepted where an integer is (`width`, `height`, `samples`, `max_depth`, `segments`).
//! - Colours (`background`, `ambient`, `diffuse`, `specular`, `emission`, light colours): three
//!   numbers, each `>= 0`, no upper bound (HDR radiance is fine).
//! - `reflectance` and `transmittance` are fractions of energy: each component `0..=1`.
//! - `ior`: one number or three, each `> 0` (metals have n < 1); `kappa`: one number or three,
//!   each `>= 0`. A transparent material needs `ior` with all three equal.
//! - `output.width`, `output.height`: `1..=65536` (the device limit is checked by the renderer).
//! - `camera.near > 0`, `camera.far > near`, `0 < fov_y < 180`; `up` is kept as written (not
//!   normalised) but must not be parallel to `target - eye` (sine of the angle below 1e-6).
//!   `eye == target` is an error (also when they differ by less than 1e-12 relative).
//! - `animation.duration`: more than 0, up to 86400 s (a day: keeps `frame_count` in `u32`);
//!   `fps`: more than 0, up to 1000.
//! - Light `cutoff` `0..=90`, `exponent` `0..=128`; attenuation: none negative, not all zero.
//!   Keys that a light's type does not use (`position` on a directional light, `direction`,
//!   `cutoff`, `exponent` on a point light, `attenuation` on a directional light) are validated
//!   and then ignored, so a light can switch type without edits. `motion` on a directional
//!   light and `aim_at` on a non-spot are errors: they ask for behaviour that cannot happen.
//! - A point or spot light with a `motion` takes no `position` (both together is an error naming
//!   both keys); it stores where the motion puts it at time 0.
//! - A spot with `aim_at` and no `direction` stores `normalize(aim_at - position)`; without motion
//!   an `aim_at` equal to the position is an error; with motion the animation re-aims each frame
//!   and the stored direction falls back to OpenGL's `[0, 0, -1]` if needed. A spot on a pendulum
//!   needs neither `direction` nor `aim_at` (it points along the rod); without them it stores the
//!   rod's rest direction `[0, -1, 0]`. Lights that have no
//!   use for a direction store `[0, 0, -1]` (OpenGL's `GL_SPOT_DIRECTION`); a directional light
//!   without `position` stores the origin.
//! - Orbit: `radius >= 0` (0 holds the light at the centre), `period > 0`, `phase` any finite
//!   number of degrees, `axis` non-zero (normalised). Path: at least 2 points, `period > 0`.
//!   Pendulum: `length > 0`, `amplitude 0..=179.9` degrees, `plane_normal` non-zero (normalised;
//!   a vertical one is allowed, the animation treats a horizontal swing plane as gravity-free),
//!   `damping >= 0`, `gravity > 0`. Motion keys of another motion type are unknown keys.
//! - Sphere: `center` defaults to the origin, `radius` (default 1) `> 0`, `segments` (default 64)
//!   `3..=4096`. Plane: `center` default origin, `normal` default `[0, 1, 0]` (non-zero,
//!   normalised), `size` default `[10, 10]`, one number (a square) or two, each `> 0`, and
//!   `segments` (default 1, `1..=1024`; an extension of SPEC) divisions along each side, so that
//!   vertex shading has vertices to light.
//! - Mesh objects take `normals` (`"auto"`, `"smooth"` or `"flat"`, default `"auto"`) and
//!   `crease_angle` (degrees, `0..=180`, default 180), as [`crate::scene::obj`] applies them; on a
//!   sphere or plane they are an error (their normals are exact). A file named by several objects
//!   is loaded once for each set of normals they ask for.
//! - A scene holds at most [`MAX_SCENE_TRIANGLES`] triangles (2^25), all objects together, each
//!   mesh counted once per object that names it and each sphere as tessellated for raster; the
//!   object that passes the limit is the error.
//! - An object whose transformed geometry (its bounding box, conservatively) reaches a coordinate
//!   beyond `f32::MAX` is an error at its geometry key: the renderer works in single precision.
//! - `scale`: one number or three, each non-zero (negative mirrors). `rotate`, `translate`: any
//!   finite numbers.
//! - `max_depth 0..=64`, `min_weight 0..=1`, `shininess 0..=10000`, `samples` one of 1, 2, 4, 8.
//! - Tables may be written as headers (`[camera]`), inline tables or dotted keys; `[[light]]`
//!   and friends may also be an array of inline tables.
//!
//! # Invariants of the returned scene
//!
//! - Every triangle has a material. Spheres and planes always have `Object::material = Some`.
//!   A mesh's `TriangleMesh::materials` has one `Some` entry per triangle, each an index into
//!   `Scene::materials`; its `Object::material` is `Some` when one material covers the whole mesh
//!   (the object's `material` key, which overrides the MTL, or no MTL material in use) and `None`
//!   when the triangles carry their MTL materials.
//! - `Scene::materials` holds the `[[material]]` tables in file order, then the MTL materials in
//!   use, named `"<mesh key as written>:<mtl name>"` (each OBJ file's materials appended once),
//!   then at most one `Material::opengl_default("default")` if anything needs it.
//! - `Material::back` indexes `Scene::materials`; MTL materials have no back material.
//! - Light directions, orbit axes, plane normals and pendulum plane normals are unit length.

mod bounds;
mod lights;
mod materials;
mod objects;
mod sections;
#[cfg(test)]
mod testing;
mod walk;

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};

use toml_edit::ImDocument;

use crate::scene::obj::{NormalOptions, ObjError, ObjMesh};
use crate::scene::types::Scene;

use lights::parse_light;
use materials::Materials;
use objects::{parse_object, MeshCache};
use sections::{parse_animation, parse_camera, parse_lighting, parse_output, parse_render};
use walk::{Ctx, Tbl};

pub use objects::MAX_SCENE_TRIANGLES;

type Result<T> = std::result::Result<T, SceneError>;

/// The signature of the OBJ loader `parse_scene` uses for `mesh` keys: the file, and the object's
/// `normals` and `crease_angle` (as [`crate::scene::obj::load_with_options`] takes them).
pub type MeshLoader<'a> =
    &'a dyn Fn(&Path, &NormalOptions) -> std::result::Result<ObjMesh, ObjError>;

/// What class of mistake a [`SceneError`] reports. The payloads keep the underlying errors for
/// callers that want them; the error's `Display` already includes their text.
#[derive(Debug)]
#[non_exhaustive]
pub enum SceneErrorKind {
    /// The scene file is missing or unreadable.
    Io(std::io::Error),
    /// The scene file is not UTF-8 (TOML requires it).
    InvalidUtf8,
    /// The file is not valid TOML (the position is toml_edit's).
    Syntax,
    /// A key the format does not know; `suggestion` is the closest valid key, if any is close.
    UnknownKey {
        /// The closest valid name, if one is close enough to be a likely typo.
        suggestion: Option<String>,
    },
    /// A string that is not one of the allowed values of an enumerated setting.
    UnknownValue {
        /// The closest valid name, if one is close enough to be a likely typo.
        suggestion: Option<String>,
    },
    /// A value of the wrong TOML type or shape (a string for a number, 2 numbers for a vector).
    WrongType,
    /// `nan` or `inf`.
    NonFinite,
    /// A number outside its allowed range (or set, for `samples`), or too few path points.
    OutOfRange,
    /// Two `[[material]]` tables with the same `name`.
    DuplicateMaterial,
    /// A `material` or `back` that names no `[[material]]`.
    UndefinedMaterial {
        /// The closest valid name, if one is close enough to be a likely typo.
        suggestion: Option<String>,
    },
    /// A direction (or an aim) of zero length.
    ZeroVector,
    /// `camera.up` parallel to the view direction.
    Parallel,
    /// `camera.eye` equal to `camera.target`.
    EyeIsTarget,
    /// A light's attenuation with all three coefficients zero, or one negative.
    Attenuation,
    /// A `motion` (or `aim_at`) on a light that cannot use it.
    MotionNotAllowed,
    /// A transparent material without a single scalar `ior`.
    TransparentIor,
    /// A required key (or table) is absent.
    MissingKey,
    /// Keys that exclude each other, such as two geometries on one object.
    Conflict,
    /// An OBJ/MTL file named by `mesh` failed to load or holds invalid values.
    Mesh(Box<ObjError>),
}

/// An error in a scene file. Boxed so that `Result<Scene, SceneError>` stays small.
///
/// `Display` gives one paragraph, `file:line:column: message`, and is complete on its own:
/// `source()` is `None` so that printers of error chains do not repeat the cause.
pub struct SceneError(Box<Inner>);

struct Inner {
    kind: SceneErrorKind,
    file: PathBuf,
    /// Line and column; a model file's errors (OBJ lines) have no column.
    position: Option<(usize, Option<usize>)>,
    key: Option<String>,
    message: String,
}

impl SceneError {
    /// `position` is the 1-based (line, column); `key` the dotted key path, empty for none.
    pub fn new(
        kind: SceneErrorKind,
        file: &Path,
        position: Option<(usize, usize)>,
        key: &str,
        message: String,
    ) -> Self {
        SceneError(Box::new(Inner {
            kind,
            file: file.to_path_buf(),
            position: position.map(|(line, column)| (line, Some(column))),
            key: (!key.is_empty()).then(|| key.to_string()),
            message,
        }))
    }

    /// An error in a model file given as the scene (an OBJ read as a scene): located by the
    /// model file's line, when there is one, without a column or key.
    pub fn in_model(
        kind: SceneErrorKind,
        file: &Path,
        line: Option<usize>,
        message: String,
    ) -> Self {
        SceneError(Box::new(Inner {
            kind,
            file: file.to_path_buf(),
            position: line.map(|line| (line, None)),
            key: None,
            message,
        }))
    }

    /// What went wrong, without the location: for tests and callers that branch on the kind.
    pub fn kind(&self) -> &SceneErrorKind {
        &self.0.kind
    }

    /// The scene file.
    pub fn file(&self) -> &Path {
        &self.0.file
    }

    /// 1-based line in the scene file, when known.
    pub fn line(&self) -> Option<usize> {
        self.0.position.map(|(line, _)| line)
    }

    /// 1-based column (in characters) in the scene file, when known.
    pub fn column(&self) -> Option<usize> {
        self.0.position.and_then(|(_, column)| column)
    }

    /// The dotted key path at fault, such as `light[2].cutoff`, when there is one.
    pub fn key(&self) -> Option<&str> {
        self.0.key.as_deref()
    }

    /// What is wrong and what is allowed, without the location prefix.
    pub fn message(&self) -> &str {
        &self.0.message
    }

    /// The same error told of `file`, with no position: for a scene checked after it was built,
    /// whose written-out text is no file the user has.
    pub(crate) fn unlocated(mut self, file: &Path) -> Self {
        self.0.file = file.to_path_buf();
        self.0.position = None;
        self
    }
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0.file.display())?;
        match self.0.position {
            Some((line, Some(column))) => write!(f, ":{line}:{column}")?,
            Some((line, None)) => write!(f, ":{line}")?,
            None => {}
        }
        write!(f, ": {}", self.0.message)
    }
}

impl fmt::Debug for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SceneError")
            .field("kind", &self.0.kind)
            .field("file", &self.0.file)
            .field("position", &self.0.position)
            .field("key", &self.0.key)
            .field("message", &self.0.message)
            .finish()
    }
}

impl std::error::Error for SceneError {}

/// Reads the scene file at `path`, parses and validates it, and loads its meshes from disk. A
/// model file (`.obj`) is a scene too: see [`crate::scene::model`].
pub fn load_scene(path: &Path) -> std::result::Result<Scene, SceneError> {
    if crate::scene::model::is_model_file(path) {
        return crate::scene::model::load_model(path);
    }
    let bytes =
        crate::scene::read_capped(path, crate::scene::MAX_SCENE_FILE_BYTES).map_err(|e| {
            let message = format!("cannot read the scene file: {e}");
            SceneError::new(SceneErrorKind::Io(e), path, None, "", message)
        })?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let valid_up_to = e.utf8_error().valid_up_to();
        // The prefix before the first bad byte is valid UTF-8 by definition.
        let prefix = e
            .as_bytes()
            .get(..valid_up_to)
            .and_then(|b| std::str::from_utf8(b).ok())
            .unwrap_or("");
        let position = Ctx::new(path, prefix).position(prefix.len());
        SceneError::new(
            SceneErrorKind::InvalidUtf8,
            path,
            Some(position),
            "",
            "the scene file is not valid UTF-8 (TOML files must be UTF-8)".to_string(),
        )
    })?;
    parse_scene(&text, path, &crate::scene::obj::load_with_options)
}

/// Parses and validates the scene in `text`. `path` is the scene file's path: it names the file in
/// errors and relative `mesh` paths are resolved against its folder before they are passed to
/// `meshes`.
pub fn parse_scene(
    text: &str,
    path: &Path,
    meshes: MeshLoader<'_>,
) -> std::result::Result<Scene, SceneError> {
    let cx = Ctx::new(path, text);
    let doc = ImDocument::parse(text).map_err(|e| {
        let position = e.span().map(|s| cx.position(s.start));
        // toml_edit's message spans lines ("invalid array\nexpected `]`"); keep one paragraph.
        let detail: Vec<&str> = e
            .message()
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .collect();
        let message = format!("invalid TOML: {}", detail.join("; "));
        SceneError::new(SceneErrorKind::Syntax, path, position, "", message)
    })?;
    let root = Tbl {
        table: doc.as_table(),
        path: String::new(),
        span: None,
    };
    root.check_keys(&cx, ROOT_KEYS)?;

    let empty = toml_edit::Table::new();
    let section = |key: &str| -> Result<Tbl<'_>> {
        Ok(match root.node(key) {
            Some(node) => node.table(&cx)?,
            None => Tbl {
                table: &empty,
                path: key.to_string(),
                span: None,
            },
        })
    };
    let output = parse_output(&cx, &section("output")?)?;
    let camera = match root.node("camera") {
        Some(node) => parse_camera(&cx, &node.table(&cx)?)?,
        None => {
            return Err(cx.error(
                SceneErrorKind::MissingKey,
                None,
                "camera",
                "the [camera] table is missing: a scene needs at least camera.eye and \
                 camera.target"
                    .to_string(),
            ))
        }
    };
    let lighting = parse_lighting(&cx, &section("lighting")?)?;
    let render = parse_render(&cx, &section("render")?)?;
    let animation = parse_animation(&cx, &section("animation")?)?;

    let lights = root
        .array(&cx, "light")?
        .iter()
        .map(|t| parse_light(&cx, t, &animation))
        .collect::<Result<Vec<_>>>()?;

    let mut materials = Materials::parse(&cx, &root.array(&cx, "material")?)?;

    let mut loader = MeshCache {
        load: meshes,
        folder: path.parent().unwrap_or(Path::new("")).to_path_buf(),
        loaded: HashMap::new(),
    };
    let mut triangles = 0;
    let objects = root
        .array(&cx, "object")?
        .iter()
        .map(|t| parse_object(&cx, t, &mut materials, &mut loader, &mut triangles, &camera))
        .collect::<Result<Vec<_>>>()?;

    Ok(Scene {
        source: Some(path.to_path_buf()),
        output,
        camera,
        lighting,
        render,
        animation,
        lights,
        materials: materials.list,
        objects,
    })
}

const ROOT_KEYS: &[&str] = &[
    "output",
    "camera",
    "lighting",
    "render",
    "animation",
    "light",
    "material",
    "object",
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::format::testing::*;
    use crate::scene::types::{
        Camera, Encoding, Fresnel, Geometry, Interpolation, LightKind, LightModel, Material, Mode,
        Motion, Output, RenderSettings, Shading, Transform,
    };
    use glam::DVec3;

    #[test]
    fn full_scene_parses_into_the_expected_values() {
        let s = parse(FULL).expect("valid scene");
        assert_eq!(s.source.as_deref(), Some(Path::new(SCENE_FILE)));
        assert_eq!(
            s.output,
            Output {
                width: 320,
                height: 240,
                samples: 4,
                encoding: Encoding::Linear,
                background: DVec3::new(0.1, 0.2, 0.3),
            }
        );
        assert_eq!(
            s.camera,
            Camera {
                eye: DVec3::new(0.0, 2.0, 8.0),
                target: DVec3::Y,
                up: DVec3::new(0.0, 2.0, 0.0),
                fov_y: 60.0,
                near: 0.5,
                far: 50.0,
            }
        );
        assert_eq!(
            s.lighting,
            LightModel {
                ambient: DVec3::splat(0.1),
                local_viewer: true,
                two_side: true,
            }
        );
        assert_eq!(
            s.render,
            RenderSettings {
                mode: Mode::Hybrid,
                shading: Shading::Vertex,
                shadows: true,
                max_depth: 3,
                min_weight: 0.01,
            }
        );
        assert_eq!(s.animation.duration, 2.0);
        assert_eq!(s.animation.fps, 30.0);

        assert_eq!(s.lights.len(), 4);
        let spot = &s.lights[0];
        assert_eq!(spot.kind, LightKind::Spot);
        // No position: the orbit places it, a quarter turn (phase 90) from +x about +y.
        assert!((spot.position - DVec3::new(0.0, 4.0, -3.0)).length() < 1e-12);
        assert!(
            (spot.direction - DVec3::new(0.0, -0.8, 0.6)).length() < 1e-12,
            "aimed at the origin"
        );
        assert_eq!(spot.aim_at, Some(DVec3::ZERO));
        assert_eq!(spot.diffuse, DVec3::new(1.0, 0.9, 0.8));
        assert_eq!(spot.specular, DVec3::ONE);
        assert_eq!(spot.attenuation, DVec3::new(1.0, 0.1, 0.01));
        assert_eq!((spot.cutoff, spot.exponent), (25.0, 10.0));
        assert_eq!(
            spot.motion,
            Some(Motion::Orbit {
                center: DVec3::new(0.0, 4.0, 0.0),
                axis: DVec3::Y,
                radius: 3.0,
                period: 4.0,
                phase: 90.0,
            })
        );
        assert_eq!(s.lights[1].kind, LightKind::Directional);
        assert_eq!(s.lights[1].direction, DVec3::NEG_Y, "normalised");
        assert_eq!(s.lights[1].motion, None);
        assert_eq!(
            s.lights[2].motion,
            Some(Motion::Path {
                points: vec![DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0)],
                period: 3.0,
                interpolation: Interpolation::CatmullRom,
                looped: false,
            })
        );
        assert_eq!(
            s.lights[3].motion,
            Some(Motion::Pendulum {
                pivot: DVec3::new(0.0, 5.0, 0.0),
                length: 2.0,
                amplitude: 30.0,
                plane_normal: DVec3::X,
                damping: 0.1,
                gravity: 9.81,
            })
        );

        // Two [[material]]s, then the default for the plane; the teapot's MTL is overridden.
        let names: Vec<&str> = s.materials.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["gold", "glass", "default"]);
        let gold = &s.materials[0];
        assert_eq!(gold.back, Some(1));
        assert_eq!(gold.shininess, 64.0);
        assert_eq!(gold.ior, Some(DVec3::new(0.17, 0.35, 1.5)));
        assert_eq!(gold.kappa, Some(DVec3::new(3.1, 2.7, 1.9)));
        assert_eq!(gold.fresnel, Fresnel::Exact);
        assert_eq!(gold.ambient, DVec3::splat(0.2));
        let glass = &s.materials[1];
        assert_eq!(glass.ior, Some(DVec3::splat(1.5)));
        assert!(glass.transparent);
        assert_eq!(glass.transmittance, DVec3::new(0.9, 1.0, 0.9));
        assert_eq!(glass.reflectance, Some(DVec3::splat(0.1)));
        assert_eq!(s.materials[2], Material::opengl_default("default"));

        assert_eq!(s.objects.len(), 3);
        let teapot = &s.objects[0];
        assert_eq!(teapot.material, Some(0));
        assert_eq!(
            teapot.transform,
            Transform {
                translate: DVec3::X,
                rotate: DVec3::new(0.0, 90.0, 0.0),
                scale: DVec3::splat(2.0),
            }
        );
        match &teapot.geometry {
            Geometry::Mesh { path, mesh } => {
                assert_eq!(path, Path::new("scenes/models/teapot.obj"));
                assert_eq!(mesh.materials, vec![Some(0); 3]);
            }
            other => panic!("expected a mesh, got {other:?}"),
        }
        assert_eq!(
            s.objects[1].geometry,
            Geometry::Sphere {
                center: DVec3::Y,
                radius: 1.0,
                segments: 16,
            }
        );
        assert_eq!(s.objects[1].material, Some(1));
        assert_eq!(s.objects[1].transform.scale, DVec3::new(1.0, -2.0, 3.0));
        assert_eq!(
            s.objects[2].geometry,
            Geometry::Plane {
                center: DVec3::ZERO,
                normal: DVec3::Y,
                size: [4.0, 6.0],
                segments: 1,
            }
        );
        assert_eq!(s.objects[2].material, Some(2));
    }

    #[test]
    fn tables_may_be_inline_or_dotted() {
        let s = parse(
            "camera = { eye = [0, 0, 1], target = [0, 0, 0] }\noutput.width = 10\n\
             light = [{ type = \"point\", position = [1, 1, 1] }]\n",
        )
        .expect("valid scene");
        assert_eq!(s.output.width, 10);
        assert_eq!(s.lights.len(), 1);
        fails(
            "output.widht = 10\n",
            1,
            "output.widht",
            "did you mean `width`?",
        );
    }

    #[test]
    fn io_error_names_the_file() {
        let path = Path::new("/nonexistent/lampa/scene.toml");
        let e = load_scene(path).expect_err("missing file");
        assert!(matches!(e.kind(), SceneErrorKind::Io(_)));
        assert_eq!((e.line(), e.key()), (None, None));
        assert!(e
            .to_string()
            .starts_with("/nonexistent/lampa/scene.toml: cannot read"));
    }

    #[test]
    fn invalid_utf8_is_located() {
        let path =
            std::env::temp_dir().join(format!("lampa-format-utf8-{}.toml", std::process::id()));
        std::fs::write(&path, b"[camera]\neye = \"\xc3\xa9\xff\"\n").expect("temp file");
        let e = load_scene(&path).expect_err("bad UTF-8");
        let _ = std::fs::remove_file(&path);
        assert!(matches!(e.kind(), SceneErrorKind::InvalidUtf8));
        assert_eq!(
            (e.line(), e.column()),
            (Some(2), Some(9)),
            "columns count characters"
        );
        assert!(e.message().contains("not valid UTF-8"));
    }

    #[test]
    fn syntax_errors_carry_toml_edits_position() {
        let e = parse("[camera]\neye = [0, 1,\n").expect_err("bad TOML");
        assert!(matches!(e.kind(), SceneErrorKind::Syntax));
        assert_eq!(e.line(), Some(3));
        assert!(e.message().starts_with("invalid TOML"));
        let e = parse("[camera]\neye = [0, 0, 1]\neye = [0, 0, 2]\n").expect_err("duplicate");
        assert!(matches!(e.kind(), SceneErrorKind::Syntax));
        assert_eq!(e.line(), Some(3));
    }
}
