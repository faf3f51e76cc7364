//! A model file as a scene (SPEC 2): `lampa render bunny.obj` with no scene file.
//!
//! The model is read first, so that its errors name its own file and line. Then the scene around
//! it is written as the scene file a user would write, and parsed as one: the model gets every
//! check a `[[object]]` mesh gets (the triangle cap, the single-precision extent), and `lampa
//! check bunny.obj` prints the plan of exactly that scene.
//!
//! - Camera: it looks at the centre of the bounding box along -z from +z, raised by
//!   [`ELEVATION_DEGREES`], with `fov_y` 40, from the distance at which the box's bounding sphere
//!   fills the height of the view (and so, at any landscape aspect, the width); `near` and `far`
//!   bracket the sphere.
//! - Lights: a headlight, a directional light along the view, so that whatever the camera sees is
//!   lit; and a key light from above, left and in front, which gives the shape its shading.
//!   Directional lights need no attenuation, so the model's size and units do not matter.
//! - Materials: the model's MTL, or OpenGL's default; normals `auto`.

use std::cell::RefCell;
use std::fmt::Write as _;
use std::path::Path;

use glam::DVec3;

use super::format::{parse_scene, SceneError, SceneErrorKind};
use super::obj::{self, NormalOptions, ObjError, ObjMesh};
use super::types::Scene;

/// The camera's vertical field of view, degrees (SPEC 2).
pub const FOV_Y_DEGREES: f64 = 40.0;

/// How far above the horizontal the camera looks down at the model, degrees: "slightly above",
/// enough to see the top of a model standing on its base.
pub const ELEVATION_DEGREES: f64 = 15.0;

/// Whether `path` names a model file rather than a scene file: an `.obj` extension, in any case.
pub fn is_model_file(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("obj"))
}

/// Reads the model file and its MTL libraries, and makes the scene that frames and lights it.
pub fn load_model(path: &Path) -> Result<Scene, SceneError> {
    let model = obj::load(path).map_err(model_error)?;
    model_scene(model, path)
}

/// The scene file [`load_model`] parses for the model at `path`, as text (its mesh path relative
/// to the model's folder): what `lampa view` edits to write a screenshot's scene.
pub fn model_scene_text(path: &Path) -> Result<String, SceneError> {
    let model = obj::load(path).map_err(model_error)?;
    Ok(scene_text(&model.mesh.positions, path))
}

/// The scene around an OBJ already loaded (with the default normals) from `path`.
pub fn model_scene(model: ObjMesh, path: &Path) -> Result<Scene, SceneError> {
    let text = scene_text(&model.mesh.positions, path);
    let model = RefCell::new(Some(model));
    let loader = |_: &Path, _: &NormalOptions| {
        model.borrow_mut().take().ok_or_else(|| ObjError {
            file: path.to_path_buf(),
            line: None,
            message: "the model is read once".to_string(),
        })
    };
    parse_scene(&text, path, &loader).map_err(|e| {
        // The scene's text is lampa's, not the user's: say what is wrong with the model.
        SceneError::in_model(
            SceneErrorKind::OutOfRange,
            path,
            None,
            format!("the model cannot be shown as a scene: {}", e.message()),
        )
    })
}

/// An OBJ or MTL error, located in its own file (the MTL's, where the fault is there).
fn model_error(e: ObjError) -> SceneError {
    let message = e.message.clone();
    SceneError::in_model(
        SceneErrorKind::Mesh(Box::new(e.clone())),
        &e.file,
        e.line,
        message,
    )
}

/// The scene file for a model whose vertices are `positions`.
fn scene_text(positions: &[DVec3], path: &Path) -> String {
    let lo = positions
        .iter()
        .copied()
        .reduce(DVec3::min)
        .unwrap_or(DVec3::ZERO);
    let hi = positions
        .iter()
        .copied()
        .reduce(DVec3::max)
        .unwrap_or(DVec3::ZERO);
    let center = 0.5 * lo + 0.5 * hi;
    // Half the diagonal, without overflow for boxes near f32's range.
    let radius = (0.5 * hi - 0.5 * lo).length();
    let radius = if radius > 0.0 { radius } else { 1.0 };
    let distance = radius / (0.5 * FOV_Y_DEGREES).to_radians().sin();
    let elevation = ELEVATION_DEGREES.to_radians();
    let eye = center + distance * DVec3::new(0.0, elevation.sin(), elevation.cos());
    // The key light comes from above, left and in front, as a photographer's does.
    let key = -DVec3::new(-1.0, 1.5, 1.0).normalize();
    let file_name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();

    let v = |p: DVec3| format!("[{:?}, {:?}, {:?}]", p.x, p.y, p.z);
    let mut text = String::new();
    let _ = write!(
        text,
        "[camera]\neye = {}\ntarget = {}\nfov_y = {FOV_Y_DEGREES:?}\nnear = {:?}\nfar = {:?}\n\n\
         [[light]]\ntype = \"directional\"\ndirection = {}\ndiffuse = [0.2, 0.2, 0.2]\n\
         specular = [0.2, 0.2, 0.2]\n\n\
         [[light]]\ntype = \"directional\"\ndirection = {}\ndiffuse = [0.7, 0.68, 0.64]\n\
         specular = [0.6, 0.6, 0.6]\n\n\
         [[object]]\nmesh = {}\n",
        v(eye),
        v(center),
        0.5 * (distance - radius),
        2.0 * (distance + radius),
        v((center - eye).normalize()),
        v(key),
        toml_edit::Value::from(file_name),
    );
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::types::{Geometry, LightKind, Material};

    fn cube_at(offset: DVec3, size: f64) -> String {
        let mut text = String::new();
        for i in 0..8 {
            let corner = DVec3::new(
                (i & 1) as f64 - 0.5,
                ((i >> 1) & 1) as f64 - 0.5,
                ((i >> 2) & 1) as f64 - 0.5,
            );
            let p = offset + size * corner;
            text += &format!("v {} {} {}\n", p.x, p.y, p.z);
        }
        text + "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n"
    }

    fn scene_of(text: &str, path: &str) -> Scene {
        let model = obj::load_from_str(text, Path::new(path), &|_| None).unwrap();
        model_scene(model, Path::new(path)).unwrap()
    }

    #[test]
    fn the_camera_frames_the_bounding_box_from_above_plus_z() {
        for (offset, size) in [(DVec3::ZERO, 1.0), (DVec3::new(1e4, -3.0, 7.0), 1e-3)] {
            let s = scene_of(&cube_at(offset, size), "models/cube.obj");
            let c = &s.camera;
            assert!((c.target - offset).length() < 1e-9 * (1.0 + offset.length()));
            let view = c.eye - c.target;
            assert!(view.z > 0.0 && view.y > 0.0 && view.x == 0.0, "{view}");
            let elevation = (view.y / view.length()).asin().to_degrees();
            assert!((elevation - ELEVATION_DEGREES).abs() < 1e-9);
            assert_eq!(c.fov_y, 40.0);
            // Every corner is inside the view cone, and between near and far.
            let radius = size * 3f64.sqrt() / 2.0;
            let half = (c.fov_y / 2.0).to_radians();
            assert!((view.length() * half.sin() - radius).abs() < 1e-9 * radius.max(1.0));
            assert!(c.near < view.length() - radius && c.far > view.length() + radius);
        }
    }

    #[test]
    fn a_headlight_a_key_light_and_the_default_material() {
        let s = scene_of(&cube_at(DVec3::ZERO, 2.0), "cube.obj");
        assert_eq!(s.lights.len(), 2);
        assert!(s.lights.iter().all(|l| l.kind == LightKind::Directional));
        let view = (s.camera.target - s.camera.eye).normalize();
        assert!(
            (s.lights[0].direction - view).length() < 1e-12,
            "the headlight"
        );
        let key = s.lights[1].direction;
        assert!(
            key.y < 0.0 && key.x > 0.0 && key.z < 0.0,
            "from above, left, in front"
        );
        assert_eq!(s.materials, vec![Material::opengl_default("default")]);
        assert_eq!(s.objects.len(), 1);
        assert!(
            matches!(&s.objects[0].geometry, Geometry::Mesh { mesh, .. } if mesh.triangles.len() == 12)
        );
        assert_eq!(s.source.as_deref(), Some(Path::new("cube.obj")));
    }

    #[test]
    fn the_mtl_materials_are_used() {
        let text = format!("mtllib m.mtl\nusemtl red\n{}", cube_at(DVec3::ZERO, 1.0));
        let model = obj::load_from_str(&text, Path::new("d/red cube.obj"), &|p| {
            (p == Path::new("d/m.mtl")).then(|| "newmtl red\nKd 1 0 0\n".to_string())
        })
        .unwrap();
        let s = model_scene(model, Path::new("d/red cube.obj")).unwrap();
        assert_eq!(s.materials.len(), 1);
        assert_eq!(s.materials[0].name, "red cube.obj:red");
        assert_eq!(s.materials[0].diffuse, DVec3::X);
    }

    #[test]
    fn errors_name_the_model_file_and_line() {
        let dir = std::env::temp_dir().join(format!("lampa-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("broken.OBJ");
        std::fs::write(&path, "v 0 0 0\nv 1 0 0\nf 1 2 3\n").unwrap();
        assert!(is_model_file(&path));
        let e = crate::scene::load_scene(&path).unwrap_err();
        assert_eq!(e.file(), path);
        assert_eq!((e.line(), e.column(), e.key()), (Some(3), None, None));
        assert!(matches!(e.kind(), SceneErrorKind::Mesh(_)));
        assert_eq!(
            e.to_string(),
            format!(
                "{}:3: `3`: vertex index 3 is out of range (2 defined before this line)",
                path.display()
            )
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
