//! The bodies of the fuzz targets in `tests/fuzz/`, kept in the library so that the fuzz targets
//! and the corpus replay (`tests/it/fuzz_replay.rs`) run the same code. Not part of the API.
//!
//! Each function takes arbitrary bytes, feeds them to the parsers, and panics only where a parser
//! broke one of its promises (a panic inside it, or an accepted input whose result breaks a
//! documented invariant).

use std::path::Path;

use crate::scene::obj::{self, ObjError, ObjMesh};
use crate::scene::tessellate::{build_world, plane_triangle_count, sphere_triangle_count};
use crate::scene::{parse_scene, Geometry, Scene};

/// Splits the input at the first NUL byte: what is before it, and what is after (if anything).
/// TOML, OBJ and MTL text never hold a NUL, so the separator does not steal inputs from the parsers.
fn split(data: &[u8]) -> (&[u8], Option<&[u8]>) {
    match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], Some(&data[i + 1..])),
        None => (data, None),
    }
}

/// The OBJ the scene target's meshes load when its input carries none: one quad and a material.
const DEFAULT_OBJ: &str = "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl red\n\
                           s 1\nf 1 2 3 4\n";
const DEFAULT_MTL: &str = "newmtl red\nKd 1 0 0\nillum 3\nNi 1.5\n";

/// Above this many triangles the scene target skips `build_world`: the scene is valid (the parser
/// allows up to [`crate::scene::format::MAX_SCENE_TRIANGLES`]), but flattening it takes longer
/// than a fuzz iteration should, and the work is the same loop as for a small scene.
const WORLD_TRIANGLE_BUDGET: u64 = 1 << 20;

/// Scene text, then (after a NUL) OBJ text, then (after another NUL) MTL text. Every `mesh` of the
/// scene loads that OBJ (or a fixed quad when the input has none); every `mtllib` gets that MTL.
/// An accepted scene is flattened with `build_world`, whose positions and normals must be finite.
pub fn fuzz_scene(data: &[u8]) {
    let (scene_bytes, rest) = split(data);
    let Ok(text) = std::str::from_utf8(scene_bytes) else {
        return;
    };
    let (obj_text, mtl_text) = match rest {
        Some(rest) => {
            let (obj_bytes, mtl_bytes) = split(rest);
            (
                String::from_utf8_lossy(obj_bytes).into_owned(),
                mtl_bytes.map(|b| String::from_utf8_lossy(b).into_owned()),
            )
        }
        None => (DEFAULT_OBJ.to_string(), Some(DEFAULT_MTL.to_string())),
    };
    let loader = |path: &Path| -> Result<ObjMesh, ObjError> {
        obj::load_from_str(&obj_text, path, &|_| mtl_text.clone())
    };
    let Ok(scene) = parse_scene(text, Path::new("fuzz/scene.toml"), &loader) else {
        return;
    };
    check_scene(&scene);
}

/// OBJ text, then (after a NUL) MTL text that every `mtllib` gets. An accepted mesh must keep the
/// promises of [`crate::scene::mesh::TriangleMesh`].
pub fn fuzz_obj(data: &[u8]) {
    let (obj_bytes, mtl_bytes) = split(data);
    let obj_text = String::from_utf8_lossy(obj_bytes);
    let mtl_text = mtl_bytes.map(|b| String::from_utf8_lossy(b).into_owned());
    let Ok(loaded) =
        obj::load_from_str(&obj_text, Path::new("fuzz/mesh.obj"), &|_| mtl_text.clone())
    else {
        return;
    };
    let mesh = &loaded.mesh;
    assert!(!mesh.triangles.is_empty(), "an accepted mesh has triangles");
    assert_eq!(
        mesh.positions.len(),
        mesh.normals.len(),
        "one normal per position"
    );
    assert_eq!(
        mesh.materials.len(),
        mesh.triangles.len(),
        "one material slot per triangle"
    );
    for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
        assert!(p.is_finite(), "finite position {p}");
        assert!((n.length() - 1.0).abs() < 1e-6, "unit normal {n}");
    }
    for t in &mesh.triangles {
        assert!(
            t.iter().all(|&i| (i as usize) < mesh.positions.len()),
            "index in range"
        );
    }
    for m in mesh.materials.iter().flatten() {
        assert!((*m as usize) < loaded.materials.len(), "material in range");
    }
}

/// The invariants of an accepted scene (`scene::format`'s documentation) and of its world mesh.
fn check_scene(scene: &Scene) {
    let mut triangles: u64 = 0;
    for object in &scene.objects {
        triangles += match &object.geometry {
            Geometry::Sphere { segments, .. } => sphere_triangle_count(*segments),
            Geometry::Plane { segments, .. } => plane_triangle_count(*segments),
            Geometry::Mesh { mesh, .. } | Geometry::Triangles(mesh) => {
                for m in &mesh.materials {
                    let m = m.expect("every mesh triangle has a material");
                    assert!((m as usize) < scene.materials.len(), "material in range");
                }
                mesh.triangles.len() as u64
            }
        };
        if let Some(m) = object.material {
            assert!(m < scene.materials.len(), "object material in range");
        }
    }
    for m in &scene.materials {
        if let Some(back) = m.back {
            assert!(back < scene.materials.len(), "back material in range");
        }
    }
    check_light_model_is_finite(scene);
    if triangles > WORLD_TRIANGLE_BUDGET {
        return;
    }
    let world = build_world(scene);
    assert_eq!(world.positions.len(), world.normals.len());
    assert_eq!(world.triangles.len(), world.triangle_material.len());
    for (p, n) in world.positions.iter().zip(&world.normals) {
        assert!(p.is_finite(), "finite world position {p}");
        assert!(n.is_finite(), "finite world normal {n}");
    }
    for (t, &m) in world.triangles.iter().zip(&world.triangle_material) {
        assert!(
            t.iter().all(|&i| (i as usize) < world.positions.len()),
            "index in range"
        );
        assert!(
            (m as usize) < scene.materials.len(),
            "world material in range"
        );
    }
}

/// Finite output from any accepted scene (issue 15: huge colours shaded to NaN, far lights to
/// nothing, huge times hung): every light posed at a few times, including far ones, in bounded
/// time and at a finite place, and the reference light model finite for every material at a few
/// points and normals.
fn check_light_model_is_finite(scene: &Scene) {
    use crate::reference::shade;
    use crate::scene::animation::{check_time, pose};
    use glam::DVec3;
    let times = [0.0, 0.37, scene.animation.duration, 1e300];
    let mut posed = Vec::new();
    for &t in &times {
        if check_time(&scene.lights, t).is_err() {
            continue;
        }
        for light in &scene.lights {
            let p = pose(light, t);
            assert!(p.position.is_finite(), "finite light position at t = {t}");
            assert!(p.direction.is_finite(), "finite light direction at t = {t}");
            posed.push(p);
        }
    }
    // Far from everything, at the eye, and at the first light: each a degenerate case somewhere.
    let mut points = vec![DVec3::ZERO, scene.camera.eye, DVec3::splat(1e30)];
    points.extend(posed.first().map(|l| l.position));
    let normals = [DVec3::Y, DVec3::new(0.6, -0.8, 0.0), DVec3::ZERO];
    for m in scene.materials.iter().take(8) {
        for &x in &points {
            for &n in &normals {
                let v = (scene.camera.eye - x).try_normalize().unwrap_or(DVec3::Z);
                let lights = &posed[..posed.len().min(64)];
                let c = shade(&scene.lighting, m, lights, x, n, v);
                assert!(c.is_finite(), "finite colour {c} at {x} with normal {n}");
            }
        }
    }
}
