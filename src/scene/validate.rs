//! [`Scene::validate`]: the scene file's checks, applied to a scene however it was made.
//!
//! The TOML loader checks each value where it reads it, against the bounds of
//! [`format`](super::format). Rather than state those ranges a second time, a typed scene is
//! written back out as the TOML document that would have produced it and read by the same
//! loader: every range, direction, camera and light rule, in the file's wording and with the same
//! dotted key paths (`light[2].cutoff`), applies to scenes built in code too. Only what a file
//! cannot express is checked here directly: indices (materials, triangle vertices), the shape of
//! in-memory meshes, and directions that the loader would have normalised.
//!
//! The written document names material `i` `"i"`, so indices survive the trip, and each mesh
//! `"mesh<i>"`, served to the loader as its bounding box alone: the loader's extent check sees
//! the same box without copying the triangles.

use std::path::{Path, PathBuf};

use glam::DVec3;
use toml_edit::{Array, ArrayOfTables, DocumentMut, InlineTable, Item, Table, Value};

use super::format::{parse_scene, SceneError, SceneErrorKind, MAX_SCENE_TRIANGLES};
use super::mesh::TriangleMesh;
use super::obj::{NormalOptions, ObjError, ObjMesh};
use super::types::*;

/// How far from 1 the length of a direction given in code may be: the loader normalises what it
/// reads, and the renderer and the reference rely on unit vectors, so a scene built in code must
/// hold them normalised (the constructors do). 1e-6 admits every `normalize()` of `f64` values.
const UNIT_TOLERANCE: f64 = 1e-6;

/// The name errors give a scene that came from no file.
const BUILT_IN_CODE: &str = "scene built in code";

impl Scene {
    /// Checks every value of the scene as the scene file's loader checks it, with the same
    /// messages and key paths: a scene built or changed in code is held to the file's rules.
    /// [`Renderer::new`](crate::Renderer::new) calls it, so a bad value is an input error (exit
    /// status 2 through the command line), never a device failure or a silent render.
    ///
    /// The error names the field path (`light[2].cutoff`) and what is allowed; its file is the
    /// scene's [`source`](Scene::source), or "scene built in code", with no line (there is none).
    ///
    /// ```
    /// let mut scene = lampa::Scene::default();
    /// scene.lights.push(lampa::Light::spot([0.0, 4.0, 0.0], [0.0, -1.0, 0.0], 120.0));
    /// let error = scene.validate().unwrap_err();
    /// assert_eq!(error.key(), Some("light[0].cutoff"));
    /// assert!(error.message().contains("allowed 0 to 90 (degrees)"));
    /// ```
    pub fn validate(&self) -> Result<(), SceneError> {
        let file = self
            .source
            .clone()
            .unwrap_or_else(|| PathBuf::from(BUILT_IN_CODE));
        let typed = |key: String, kind: SceneErrorKind, message: String| {
            SceneError::new(kind, &file, None, &key, message)
        };
        self.check_indices(&typed)?;
        let text = to_toml(self).to_string();
        let boxes: Vec<Option<(DVec3, DVec3)>> = self
            .objects
            .iter()
            .map(|o| match &o.geometry {
                Geometry::Mesh { mesh, .. } | Geometry::Triangles(mesh) => bounding_box(mesh),
                _ => None,
            })
            .collect();
        let loader = |path: &Path, _: &NormalOptions| -> Result<ObjMesh, ObjError> {
            let index = path
                .file_name()
                .and_then(|n| n.to_str())
                .and_then(|n| n.strip_prefix("mesh"))
                .and_then(|n| n.parse::<usize>().ok());
            let positions = match index.and_then(|i| boxes.get(i)) {
                Some(Some((lo, hi))) => vec![*lo, *hi],
                _ => Vec::new(),
            };
            Ok(ObjMesh {
                mesh: TriangleMesh {
                    positions,
                    ..TriangleMesh::default()
                },
                materials: Vec::new(),
            })
        };
        parse_scene(&text, Path::new(""), &loader).map_err(|e| e.unlocated(&file))?;
        self.check_units(&typed)?;
        self.check_triangle_count(&typed)
    }

    /// Material indices, mesh shapes: what the file states by name, code states by index.
    fn check_indices(
        &self,
        typed: &dyn Fn(String, SceneErrorKind, String) -> SceneError,
    ) -> Result<(), SceneError> {
        let count = self.materials.len();
        let range = || match count {
            0 => "the scene has no materials".to_string(),
            n => format!("the scene has {n} materials (indices 0 to {})", n - 1),
        };
        let undefined = |key: String, index: usize| {
            let message = format!("{key} = {index} names no material: {}", range());
            typed(
                key,
                SceneErrorKind::UndefinedMaterial { suggestion: None },
                message,
            )
        };
        for (i, m) in self.materials.iter().enumerate() {
            if let Some(back) = m.back.filter(|&b| b >= count) {
                return Err(undefined(format!("material[{i}].back"), back));
            }
        }
        for (i, o) in self.objects.iter().enumerate() {
            if let Some(m) = o.material.filter(|&m| m >= count) {
                return Err(undefined(format!("object[{i}].material"), m));
            }
            let (Geometry::Mesh { mesh, .. } | Geometry::Triangles(mesh)) = &o.geometry else {
                continue;
            };
            let key = |what: &str| format!("object[{i}].{}.{what}", geometry_key(&o.geometry));
            let wrong = |what: &str, message: String| {
                let key = key(what);
                let message = format!("{key}: {message}");
                typed(key, SceneErrorKind::OutOfRange, message)
            };
            if mesh.normals.len() != mesh.positions.len() {
                return Err(wrong(
                    "normals",
                    format!(
                        "{} normals for {} positions: a mesh needs one normal per position",
                        mesh.normals.len(),
                        mesh.positions.len()
                    ),
                ));
            }
            for (what, list) in [("positions", &mesh.positions), ("normals", &mesh.normals)] {
                if let Some(k) = list.iter().position(|p| !p.is_finite()) {
                    return Err(typed(
                        format!("{}[{k}]", key(what)),
                        SceneErrorKind::NonFinite,
                        format!(
                            "{}[{k}] = {} is not finite: nan and inf are not allowed",
                            key(what),
                            list[k]
                        ),
                    ));
                }
            }
            let vertices = mesh.positions.len();
            if let Some((k, t)) = mesh
                .triangles
                .iter()
                .enumerate()
                .find(|(_, t)| t.iter().any(|&v| v as usize >= vertices))
            {
                return Err(wrong(
                    "triangles",
                    format!("triangle {k} = {t:?} names a vertex past the {vertices} positions"),
                ));
            }
            if !mesh.materials.is_empty() && mesh.materials.len() != mesh.triangles.len() {
                return Err(wrong(
                    "materials",
                    format!(
                        "{} entries for {} triangles: one per triangle, or none",
                        mesh.materials.len(),
                        mesh.triangles.len()
                    ),
                ));
            }
            if let Some((k, m)) = mesh
                .materials
                .iter()
                .enumerate()
                .find_map(|(k, m)| m.filter(|&m| m as usize >= count).map(|m| (k, m)))
            {
                return Err(undefined(format!("{}[{k}]", key("materials")), m as usize));
            }
        }
        Ok(())
    }

    /// Directions the loader would have normalised must already be unit length.
    fn check_units(
        &self,
        typed: &dyn Fn(String, SceneErrorKind, String) -> SceneError,
    ) -> Result<(), SceneError> {
        let mut directions: Vec<(String, DVec3)> = Vec::new();
        for (i, l) in self.lights.iter().enumerate() {
            if l.kind != LightKind::Point {
                directions.push((format!("light[{i}].direction"), l.direction));
            }
            match &l.motion {
                Some(Motion::Orbit { axis, .. }) => {
                    directions.push((format!("light[{i}].motion.axis"), *axis))
                }
                Some(Motion::Pendulum { plane_normal, .. }) => {
                    directions.push((format!("light[{i}].motion.plane_normal"), *plane_normal))
                }
                _ => {}
            }
        }
        for (i, o) in self.objects.iter().enumerate() {
            if let Geometry::Plane { normal, .. } = &o.geometry {
                directions.push((format!("object[{i}].plane.normal"), *normal));
            }
        }
        match directions
            .into_iter()
            .find(|(_, d)| (d.length() - 1.0).abs() > UNIT_TOLERANCE)
        {
            Some((key, d)) => {
                let message = format!(
                    "{key} = [{}, {}, {}] has length {}: in a scene built in code directions must \
                     be unit length (normalise it, as the constructors such as Light::spot do)",
                    d.x,
                    d.y,
                    d.z,
                    d.length()
                );
                Err(typed(key, SceneErrorKind::OutOfRange, message))
            }
            None => Ok(()),
        }
    }

    /// The loader's cap on the scene's triangles, meshes included (the written document served
    /// them as boxes without triangles).
    fn check_triangle_count(
        &self,
        typed: &dyn Fn(String, SceneErrorKind, String) -> SceneError,
    ) -> Result<(), SceneError> {
        let mut total: u64 = 0;
        for (i, o) in self.objects.iter().enumerate() {
            let count = match &o.geometry {
                Geometry::Sphere { segments, .. } => {
                    crate::scene::tessellate::sphere_triangle_count(*segments)
                }
                Geometry::Plane { segments, .. } => {
                    crate::scene::tessellate::plane_triangle_count(*segments)
                }
                Geometry::Mesh { mesh, .. } | Geometry::Triangles(mesh) => {
                    mesh.triangles.len() as u64
                }
            };
            total = total.saturating_add(count);
            if total > MAX_SCENE_TRIANGLES {
                let key = format!("object[{i}].{}", geometry_key(&o.geometry));
                let message = format!(
                    "{key}: this object's {count} triangles bring the scene to {total}, more than \
                     the {MAX_SCENE_TRIANGLES} a scene may hold"
                );
                return Err(typed(key, SceneErrorKind::OutOfRange, message));
            }
        }
        Ok(())
    }
}

fn geometry_key(g: &Geometry) -> &'static str {
    match g {
        Geometry::Mesh { .. } => "mesh",
        Geometry::Triangles(_) => "triangles",
        Geometry::Sphere { .. } => "sphere",
        Geometry::Plane { .. } => "plane",
    }
}

fn bounding_box(mesh: &TriangleMesh) -> Option<(DVec3, DVec3)> {
    let lo = mesh.positions.iter().copied().reduce(DVec3::min)?;
    let hi = mesh.positions.iter().copied().reduce(DVec3::max)?;
    Some((lo, hi))
}

fn vec3(v: DVec3) -> Value {
    Value::Array(Array::from_iter([v.x, v.y, v.z]))
}

/// One number where all three are equal (a transparent material's `ior` must be written so).
fn scalar_or_vec3(v: DVec3) -> Value {
    if v.x == v.y && v.y == v.z {
        Value::from(v.x)
    } else {
        vec3(v)
    }
}

fn table(entries: Vec<(&str, Value)>) -> Table {
    let mut t = Table::new();
    for (k, v) in entries {
        t.insert(k, Item::Value(v));
    }
    t
}

fn inline(entries: Vec<(&str, Value)>) -> Value {
    let mut t = InlineTable::new();
    for (k, v) in entries {
        t.insert(k, v);
    }
    Value::InlineTable(t)
}

/// The TOML document the loader would read `scene` from.
fn to_toml(scene: &Scene) -> DocumentMut {
    let mut doc = DocumentMut::new();
    let o = &scene.output;
    let encoding = match o.encoding {
        Encoding::Srgb => "srgb",
        Encoding::Linear => "linear",
    };
    doc["output"] = Item::Table(table(vec![
        ("width", i64::from(o.width).into()),
        ("height", i64::from(o.height).into()),
        ("samples", i64::from(o.samples).into()),
        ("encoding", encoding.into()),
        ("background", vec3(o.background)),
    ]));
    let c = &scene.camera;
    doc["camera"] = Item::Table(table(vec![
        ("eye", vec3(c.eye)),
        ("target", vec3(c.target)),
        ("up", vec3(c.up)),
        ("fov_y", c.fov_y.into()),
        ("near", c.near.into()),
        ("far", c.far.into()),
    ]));
    let l = &scene.lighting;
    doc["lighting"] = Item::Table(table(vec![
        ("ambient", vec3(l.ambient)),
        ("local_viewer", l.local_viewer.into()),
        ("two_side", l.two_side.into()),
    ]));
    let r = &scene.render;
    let mode = match r.mode {
        Mode::Raster => "raster",
        Mode::Hybrid => "hybrid",
        Mode::Raytrace => "raytrace",
        Mode::Auto => "auto",
    };
    let shading = match r.shading {
        Shading::Vertex => "vertex",
        Shading::Pixel => "pixel",
    };
    doc["render"] = Item::Table(table(vec![
        ("mode", mode.into()),
        ("shading", shading.into()),
        ("shadows", r.shadows.into()),
        ("max_depth", i64::from(r.max_depth).into()),
        ("min_weight", r.min_weight.into()),
    ]));
    doc["animation"] = Item::Table(table(vec![
        ("duration", scene.animation.duration.into()),
        ("fps", scene.animation.fps.into()),
    ]));

    let mut lights = ArrayOfTables::new();
    for l in &scene.lights {
        let kind = match l.kind {
            LightKind::Directional => "directional",
            LightKind::Point => "point",
            LightKind::Spot => "spot",
        };
        let mut entries = vec![("type", kind.into())];
        // A motion places its light: the file format refuses a position beside it.
        if l.motion.is_none() {
            entries.push(("position", vec3(l.position)));
        }
        entries.extend([
            ("direction", vec3(l.direction)),
            ("ambient", vec3(l.ambient)),
            ("diffuse", vec3(l.diffuse)),
            ("specular", vec3(l.specular)),
            ("attenuation", vec3(l.attenuation)),
            ("cutoff", l.cutoff.into()),
            ("exponent", l.exponent.into()),
        ]);
        if let Some(aim) = l.aim_at {
            entries.push(("aim_at", vec3(aim)));
        }
        if let Some(m) = &l.motion {
            entries.push(("motion", motion(m)));
        }
        lights.push(table(entries));
    }
    doc["light"] = Item::ArrayOfTables(lights);

    let mut materials = ArrayOfTables::new();
    for (i, m) in scene.materials.iter().enumerate() {
        let fresnel = match m.fresnel {
            Fresnel::Schlick => "schlick",
            Fresnel::Exact => "exact",
        };
        let mut entries = vec![
            ("name", i.to_string().into()),
            ("ambient", vec3(m.ambient)),
            ("diffuse", vec3(m.diffuse)),
            ("specular", vec3(m.specular)),
            ("shininess", m.shininess.into()),
            ("emission", vec3(m.emission)),
            ("transparent", m.transparent.into()),
            ("transmittance", vec3(m.transmittance)),
            ("fresnel", fresnel.into()),
        ];
        if let Some(b) = m.back {
            entries.push(("back", b.to_string().into()));
        }
        if let Some(r) = m.reflectance {
            entries.push(("reflectance", vec3(r)));
        }
        if let Some(n) = m.ior {
            entries.push(("ior", scalar_or_vec3(n)));
        }
        if let Some(k) = m.kappa {
            entries.push(("kappa", scalar_or_vec3(k)));
        }
        materials.push(table(entries));
    }
    doc["material"] = Item::ArrayOfTables(materials);

    let mut objects = ArrayOfTables::new();
    for (i, o) in scene.objects.iter().enumerate() {
        let geometry = match &o.geometry {
            Geometry::Sphere {
                center,
                radius,
                segments,
            } => (
                "sphere",
                inline(vec![
                    ("center", vec3(*center)),
                    ("radius", (*radius).into()),
                    ("segments", i64::from(*segments).into()),
                ]),
            ),
            Geometry::Plane {
                center,
                normal,
                size,
                segments,
            } => (
                "plane",
                inline(vec![
                    ("center", vec3(*center)),
                    ("normal", vec3(*normal)),
                    ("size", Value::Array(Array::from_iter(*size))),
                    ("segments", i64::from(*segments).into()),
                ]),
            ),
            Geometry::Mesh { .. } | Geometry::Triangles(_) => ("mesh", format!("mesh{i}").into()),
        };
        let t = &o.transform;
        let mut entries = vec![
            geometry,
            ("translate", vec3(t.translate)),
            ("rotate", vec3(t.rotate)),
            ("scale", vec3(t.scale)),
        ];
        if let Some(m) = o.material {
            entries.push(("material", m.to_string().into()));
        }
        objects.push(table(entries));
    }
    doc["object"] = Item::ArrayOfTables(objects);
    doc
}

fn motion(m: &Motion) -> Value {
    match m {
        Motion::Orbit {
            center,
            axis,
            radius,
            period,
            phase,
        } => inline(vec![
            ("type", "orbit".into()),
            ("center", vec3(*center)),
            ("axis", vec3(*axis)),
            ("radius", (*radius).into()),
            ("period", (*period).into()),
            ("phase", (*phase).into()),
        ]),
        Motion::Path {
            points,
            period,
            interpolation,
            looped,
        } => inline(vec![
            ("type", "path".into()),
            (
                "points",
                Value::Array(points.iter().map(|p| vec3(*p)).collect()),
            ),
            ("period", (*period).into()),
            (
                "interpolation",
                match interpolation {
                    Interpolation::Linear => "linear",
                    Interpolation::CatmullRom => "catmull-rom",
                }
                .into(),
            ),
            ("loop", (*looped).into()),
        ]),
        Motion::Pendulum {
            pivot,
            length,
            amplitude,
            plane_normal,
            damping,
            gravity,
        } => inline(vec![
            ("type", "pendulum".into()),
            ("pivot", vec3(*pivot)),
            ("length", (*length).into()),
            ("amplitude", (*amplitude).into()),
            ("plane_normal", vec3(*plane_normal)),
            ("damping", (*damping).into()),
            ("gravity", (*gravity).into()),
        ]),
    }
}
