//! What the format's tests share: a scene path, a stand-in OBJ loader and assertions on errors.

use std::path::Path;

use glam::DVec3;

use crate::scene::mesh::TriangleMesh;
use crate::scene::obj::{NormalOptions, ObjError, ObjMesh};
use crate::scene::types::{Material, Scene};

use super::{parse_scene, Result, SceneError};

pub(super) const SCENE_FILE: &str = "scenes/room.toml";
/// Three lines: errors in the text after it start at line 4.
pub(super) const CAMERA: &str = "[camera]\neye = [0, 1, 5]\ntarget = [0, 0, 0]\n";

pub(super) fn triangle_mesh(materials: Vec<Option<u32>>) -> TriangleMesh {
    let n = materials.len();
    TriangleMesh {
        positions: vec![DVec3::ZERO, DVec3::X, DVec3::Y],
        normals: vec![DVec3::Z; 3],
        triangles: vec![[0, 1, 2]; n],
        materials,
    }
}

/// `teapot.obj` has two MTL materials used by two of its three triangles; `plain.obj` has
/// none; anything else fails at OBJ line 7.
pub(super) fn meshes(path: &Path, _: &NormalOptions) -> std::result::Result<ObjMesh, ObjError> {
    let mtl = |name: &str| Material {
        diffuse: DVec3::new(0.5, 0.4, 0.1),
        ..Material::opengl_default(name)
    };
    match path.to_str() {
        Some("scenes/models/teapot.obj") => Ok(ObjMesh {
            mesh: triangle_mesh(vec![Some(1), None, Some(0)]),
            materials: vec![mtl("gold"), mtl("brass")],
        }),
        Some("scenes/models/plain.obj") => Ok(ObjMesh {
            mesh: triangle_mesh(vec![None, None]),
            materials: Vec::new(),
        }),
        _ => Err(ObjError {
            file: path.to_path_buf(),
            line: Some(7),
            message: "face index 9 is out of range".to_string(),
        }),
    }
}

pub(super) fn parse(text: &str) -> Result<Scene> {
    parse_scene(text, Path::new(SCENE_FILE), &meshes)
}

/// Parses `text` expecting an error at `line` for `key` whose message holds `fragment`.
#[track_caller]
pub(super) fn fails(text: &str, line: usize, key: &str, fragment: &str) -> SceneError {
    let e = match parse(text) {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => e,
    };
    assert_eq!(e.line(), Some(line), "line of: {e}");
    assert_eq!(e.key(), Some(key), "key of: {e}");
    assert!(
        e.message().contains(fragment),
        "message {:?} lacks {fragment:?}",
        e.message()
    );
    e
}

pub(super) fn with_camera(rest: &str) -> String {
    format!("{CAMERA}{rest}")
}

pub(super) const FULL: &str = r#"
[output]
width = 320
height = 240
samples = 4
encoding = "linear"
background = [0.1, 0.2, 0.3]

[camera]
eye = [0, 2, 8]
target = [0, 1, 0]
up = [0, 2, 0]
fov_y = 60
near = 0.5
far = 50.0

[lighting]
ambient = [0.1, 0.1, 0.1]
local_viewer = true
two_side = true

[render]
mode = "hybrid"
shading = "vertex"
shadows = true
max_depth = 3
min_weight = 0.01

[animation]
duration = 2
fps = 30

[[light]]
type = "spot"
aim_at = [0, 0, 0]
diffuse = [1, 0.9, 0.8]
attenuation = [1, 0.1, 0.01]
cutoff = 25
exponent = 10
motion = { type = "orbit", center = [0, 4, 0], axis = [0, 2, 0], radius = 3, period = 4, phase = 90 }

[[light]]
type = "directional"
direction = [0, -3, 0]

[[light]]
type = "point"
motion = { type = "path", points = [[0, 0, 0], [1, 0, 0], [1, 1, 0]], period = 3, interpolation = "catmull-rom", loop = false }

[[light]]
type = "point"
motion = { type = "pendulum", pivot = [0, 5, 0], length = 2, amplitude = 30, plane_normal = [2, 0, 0], damping = 0.1 }

[[material]]
name = "gold"
diffuse = [0.8, 0.6, 0.2]
specular = [1, 1, 1]
shininess = 64
back = "glass"
ior = [0.17, 0.35, 1.5]
kappa = [3.1, 2.7, 1.9]
fresnel = "exact"

[[material]]
name = "glass"
ior = 1.5
transparent = true
transmittance = [0.9, 1, 0.9]
reflectance = [0.1, 0.1, 0.1]

[[object]]
mesh = "models/teapot.obj"
material = "gold"
translate = [1, 0, 0]
rotate = [0, 90, 0]
scale = 2

[[object]]
sphere = { center = [0, 1, 0], radius = 1, segments = 16 }
material = "glass"
scale = [1, -2, 3]

[[object]]
plane = { normal = [0, 5, 0], size = [4, 6] }
"#;
