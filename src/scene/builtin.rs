//! The built-in default scene: `assets/scenes/room.toml` with its teapot, both embedded in the
//! binary so `lampa render` needs no file.

use super::format::parse_scene;
use super::obj::{self, NormalOptions, ObjError, ObjMesh};
use super::{Scene, SceneError};
use std::path::{Path, PathBuf};

const ROOM: &str = include_str!("../../assets/scenes/room.toml");
const TEAPOT_OBJ: &str = include_str!("../../assets/models/teapot.obj");

/// The path the embedded room pretends to live at, so messages and relative mesh paths read as
/// they would for the file in the repository.
fn room_path() -> PathBuf {
    PathBuf::from("assets/scenes/room.toml")
}

/// Serves the embedded teapot for the room's one mesh; anything else is an error.
fn embedded_mesh(path: &Path, normals: &NormalOptions) -> Result<ObjMesh, ObjError> {
    if path.file_name().is_some_and(|n| n == "teapot.obj") {
        obj::load_from_str_with_options(TEAPOT_OBJ, path, &|_| None, normals)
    } else {
        Err(ObjError {
            file: path.to_path_buf(),
            line: None,
            message: "the built-in scene embeds only the teapot".into(),
        })
    }
}

/// The embedded room's scene file, as text, and the path it pretends to live at.
pub fn default_scene_text() -> (&'static str, PathBuf) {
    (ROOM, room_path())
}

/// The files the embedded room's meshes name, by file name, with their embedded text.
pub fn embedded_meshes() -> &'static [(&'static str, &'static str)] {
    &[("teapot.obj", TEAPOT_OBJ)]
}

/// The room with the teapot, lit by moving point and spot lights.
pub fn default_scene() -> Result<Scene, SceneError> {
    parse_scene(ROOM, &room_path(), &embedded_mesh)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_default_scene_parses() {
        let scene = super::default_scene().expect("the embedded room is valid");
        assert!(scene.lights.len() >= 2);
        assert!(scene.objects.len() >= 2);
    }
}
