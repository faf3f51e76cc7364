//! `[[object]]` tables: geometry, transform and material, the OBJ cache, the scene's triangle
//! cap and the single-precision extent check.

use std::collections::hash_map::{Entry, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::DVec3;

use crate::scene::mesh::TriangleMesh;
use crate::scene::obj::ObjError;
use crate::scene::types::{Camera, Geometry, Material, Object, Transform};

use super::bounds::Bound;
use super::materials::{check_mtl_material, Materials};
use super::walk::{Ctx, Node, Tbl, Val};
use super::{MeshLoader, Result, SceneErrorKind};

/// The most triangles a scene may hold, all objects together (spheres as tessellated for raster).
/// Two spheres of the largest `segments` (4096: 16,769,024 triangles each) fit; a short file that
/// names one big mesh many times, or many big spheres, cannot ask for gigabytes of geometry.
pub const MAX_SCENE_TRIANGLES: u64 = 1 << 25;

/// Adds an object's `count` triangles to the scene's running total, or says (at `v`) that the
/// scene would exceed [`MAX_SCENE_TRIANGLES`].
fn add_triangles(cx: &Ctx, v: &Node, total: &mut u64, count: u64) -> Result<()> {
    let sum = total.saturating_add(count);
    if sum > MAX_SCENE_TRIANGLES {
        return Err(v.err(
            cx,
            SceneErrorKind::OutOfRange,
            format!(
                "{}: this object's {count} triangles bring the scene to {sum}, more than the \
                 {MAX_SCENE_TRIANGLES} a scene may hold",
                v.path
            ),
        ));
    }
    *total = sum;
    Ok(())
}

const OBJECT_KEYS: &[&str] = &[
    "mesh",
    "sphere",
    "plane",
    "material",
    "translate",
    "rotate",
    "scale",
];
const SPHERE_KEYS: &[&str] = &["center", "radius", "segments"];
const PLANE_KEYS: &[&str] = &["center", "normal", "size", "segments"];

/// Loads each OBJ file once and appends each of its MTL materials to the scene once.
pub(super) struct MeshCache<'a> {
    pub(super) load: MeshLoader<'a>,
    pub(super) folder: PathBuf,
    pub(super) loaded: HashMap<PathBuf, LoadedObj>,
}

pub(super) struct LoadedObj {
    mesh: TriangleMesh,
    mtl: Vec<Material>,
    /// Per MTL material, its index in `Scene::materials` once appended.
    scene_index: Vec<Option<usize>>,
}

pub(super) fn parse_object(
    cx: &Ctx,
    t: &Tbl,
    materials: &mut Materials,
    meshes: &mut MeshCache,
    triangles: &mut u64,
    camera: &Camera,
) -> Result<Object> {
    t.check_keys(cx, OBJECT_KEYS)?;
    let mut geometry_nodes = ["mesh", "sphere", "plane"]
        .iter()
        .filter_map(|&key| t.node(key).map(|n| (key, n)));
    let (geometry_key, geometry_node) = geometry_nodes.next().ok_or_else(|| {
        t.missing(
            cx,
            "",
            "an object needs a geometry: exactly one of mesh = \"file.obj\", sphere = { ... } or \
             plane = { ... }",
        )
    })?;
    if let Some((second_key, second)) = geometry_nodes.next() {
        return Err(second.err(
            cx,
            SceneErrorKind::Conflict,
            format!(
                "{} has both {geometry_key} and {second_key}: an object has exactly one geometry \
                 (use one [[object]] for each)",
                t.path
            ),
        ));
    }
    let material = match t.val_opt(cx, "material")? {
        Some(v) => Some(materials.lookup(cx, v.string(cx)?, &v)?),
        None => None,
    };
    let transform = Transform {
        translate: t.vec3_or(cx, "translate", DVec3::ZERO)?,
        rotate: t.vec3_or(cx, "rotate", DVec3::ZERO)?,
        scale: match t.scalar_or_vec3_opt(cx, "scale", Bound::Open)? {
            Some((s, v)) => {
                if let Some(i) = s.to_array().iter().position(|&c| c == 0.0) {
                    let element = v.element(i).unwrap_or_else(|| v.clone());
                    return Err(element.err(
                        cx,
                        SceneErrorKind::OutOfRange,
                        format!(
                            "{} is zero: scale factors must be non-zero (negative ones \
                             mirror)",
                            element.shown(cx)
                        ),
                    ));
                }
                s
            }
            None => DVec3::ONE,
        },
    };

    let (geometry, material) = match geometry_key {
        "sphere" => {
            let s = geometry_node.table(cx)?;
            s.check_keys(cx, SPHERE_KEYS)?;
            let geometry = Geometry::Sphere {
                center: s.vec3_or(cx, "center", DVec3::ZERO)?,
                radius: s.num_in(cx, "radius", 1.0, Bound::Excl(0.0), Bound::Open, "")?,
                segments: s.int_in(cx, "segments", 64, 3, 4096, "")?,
            };
            if let Geometry::Sphere { segments, .. } = geometry {
                let count = crate::scene::tessellate::sphere_triangle_count(segments);
                add_triangles(cx, &geometry_node, triangles, count)?;
            }
            (
                geometry,
                Some(material.unwrap_or_else(|| materials.default_index())),
            )
        }
        "plane" => {
            let p = geometry_node.table(cx)?;
            p.check_keys(cx, PLANE_KEYS)?;
            let size = match p.val_opt(cx, "size")? {
                None => [10.0, 10.0],
                Some(v) if v.value.is_array() => {
                    let items = v.array(cx, "two numbers [u, v]")?;
                    if items.len() != 2 {
                        return Err(v.err(
                            cx,
                            SceneErrorKind::WrongType,
                            format!(
                                "{}: expected one number or two numbers [u, v], found an array \
                                 of {}",
                                v.path,
                                items.len()
                            ),
                        ));
                    }
                    let mut size = [0.0; 2];
                    for (s, item) in size.iter_mut().zip(&items) {
                        *s = item.in_range(cx, Bound::Excl(0.0), Bound::Open, "")?;
                    }
                    size
                }
                Some(v) => [v.in_range(cx, Bound::Excl(0.0), Bound::Open, "")?; 2],
            };
            let segments = p.int_in(cx, "segments", 1, 1, 1024, "")?;
            add_triangles(
                cx,
                &geometry_node,
                triangles,
                crate::scene::tessellate::plane_triangle_count(segments),
            )?;
            let geometry = Geometry::Plane {
                center: p.vec3_or(cx, "center", DVec3::ZERO)?,
                normal: p.unit(cx, "normal", DVec3::Y)?,
                size,
                segments,
            };
            (
                geometry,
                Some(material.unwrap_or_else(|| materials.default_index())),
            )
        }
        _ => {
            let v = geometry_node.value(cx)?;
            let written = v.string(cx)?;
            let path = meshes.folder.join(written);
            let (mesh, material) =
                meshes.mesh(cx, &v, written, &path, material, materials, &mut |count| {
                    add_triangles(cx, &geometry_node, triangles, count)
                })?;
            (Geometry::Mesh { path, mesh }, material)
        }
    };
    check_world_extent(cx, &geometry_node, &geometry, &transform, camera)?;
    Ok(Object {
        geometry,
        material,
        transform,
    })
}

/// How far geometry may reach from the eye, in units of `camera.near`.
pub const MAX_CLIP_RATIO: f64 = (1u64 << 20) as f64;

/// The renderer narrows world positions to `f32`: an object whose transformed geometry reaches
/// beyond `f32::MAX` (or, in double precision, to infinity) is an error at its geometry key. The
/// bound is conservative: the local bounding box's centre carried by the transform, plus the box's
/// half extent carried by the absolute value of the linear part.
fn check_world_extent(
    cx: &Ctx,
    node: &Node,
    geometry: &Geometry,
    transform: &Transform,
    camera: &Camera,
) -> Result<()> {
    // Local bounding box as (centre, half extent), computed without overflow for finite inputs.
    let (center, extent) = match geometry {
        Geometry::Sphere { center, radius, .. } => (*center, DVec3::splat(*radius)),
        Geometry::Plane {
            center,
            normal,
            size,
            ..
        } => {
            let (u, v) = crate::scene::tessellate::plane_axes(*normal);
            (
                *center,
                u.abs() * (0.5 * size[0]) + v.abs() * (0.5 * size[1]),
            )
        }
        Geometry::Mesh { mesh, .. } | Geometry::Triangles(mesh) => {
            let lo = mesh.positions.iter().copied().reduce(DVec3::min);
            let hi = mesh.positions.iter().copied().reduce(DVec3::max);
            match (lo, hi) {
                (Some(lo), Some(hi)) => (0.5 * lo + 0.5 * hi, 0.5 * hi - 0.5 * lo),
                _ => (DVec3::ZERO, DVec3::ZERO),
            }
        }
    };
    let matrix = transform.matrix();
    let linear = glam::DMat3::from_mat4(matrix);
    let abs = glam::DMat3::from_cols(
        linear.x_axis.abs(),
        linear.y_axis.abs(),
        linear.z_axis.abs(),
    );
    let world_center = matrix.transform_point3(center);
    let reach = world_center.abs() + abs * extent;
    let limit = f64::from(f32::MAX);
    if reach.is_finite() && reach.max_element() <= limit {
        // The GPU clips and rasterises in single precision. Measured on lavapipe with a floor
        // plane: reaching 1e9 times camera.near from the eye it vanished (issue 15: a floor at
        // 1e10 rendered black); where the near plane crosses the visible floor, a reach of 5e4
        // times camera.near was right and 5e5 times lost 2% of the floor's pixels; the same scene
        // scaled by 1e4, near plane included, renders the same. The bound refuses what vanishes
        // or is grossly wrong; it does not promise pixel-exact clipping of every huge triangle
        // below it.
        let from_eye = ((world_center - camera.eye).abs() + abs * extent).max_element();
        let clip_limit = MAX_CLIP_RATIO * camera.near;
        if from_eye <= clip_limit {
            return Ok(());
        }
        return Err(node.err(
            cx,
            SceneErrorKind::OutOfRange,
            format!(
                "{}: the object reaches {from_eye:.3e} from camera.eye, beyond the {clip_limit:.3e} \
                 (2^20 times camera.near = {}) within which the GPU's \
                 single-precision clipping is right: make it smaller or raise camera.near",
                node.path, camera.near
            ),
        ));
    }
    Err(node.err(
        cx,
        SceneErrorKind::OutOfRange,
        format!(
            "{}: with its transform the object reaches a coordinate of {:e}, beyond the {limit:e} \
             that the renderer's single precision can hold",
            node.path,
            reach.max_element()
        ),
    ))
}

impl MeshCache<'_> {
    /// The mesh with its triangle materials remapped into `Scene::materials`, and the object's
    /// material (`Some` when one material covers the mesh). `budget` is told the mesh's triangle
    /// count before the mesh is copied for this object, and may refuse it.
    #[allow(clippy::too_many_arguments)]
    fn mesh(
        &mut self,
        cx: &Ctx,
        v: &Val,
        written: &str,
        path: &Path,
        material: Option<usize>,
        materials: &mut Materials,
        budget: &mut dyn FnMut(u64) -> Result<()>,
    ) -> Result<(Arc<TriangleMesh>, Option<usize>)> {
        let mesh_error = |error: ObjError| {
            let obj_at = match error.line {
                Some(line) => format!("{}:{line}", error.file.display()),
                None => error.file.display().to_string(),
            };
            let message = format!(
                "{}: cannot load the mesh: {obj_at}: {}",
                v.shown(cx),
                error.message
            );
            v.err(cx, SceneErrorKind::Mesh(Box::new(error)), message)
        };
        let load = self.load;
        let obj = match self.loaded.entry(path.to_path_buf()) {
            Entry::Occupied(entry) => entry.into_mut(),
            Entry::Vacant(entry) => {
                let obj = load(path).map_err(mesh_error)?;
                let count = obj.materials.len();
                entry.insert(LoadedObj {
                    mesh: obj.mesh,
                    mtl: obj.materials,
                    scene_index: vec![None; count],
                })
            }
        };
        // Before the copy: every instance of a mesh is a copy, so the budget is what bounds them.
        budget(obj.mesh.triangles.len() as u64)?;
        let mut mesh = obj.mesh.clone();
        let triangle_count = mesh.triangles.len();
        let to_u32 = |index: usize| {
            u32::try_from(index).map_err(|_| {
                mesh_error(ObjError {
                    file: path.to_path_buf(),
                    line: None,
                    message: "too many materials for 32-bit indices".to_string(),
                })
            })
        };
        if let Some(m) = material {
            mesh.materials = vec![Some(to_u32(m)?); triangle_count];
            return Ok((Arc::new(mesh), Some(m)));
        }
        let mut remapped = Vec::with_capacity(triangle_count);
        let mut uses_mtl = false;
        for t in 0..triangle_count {
            let index = match mesh.materials.get(t).copied().flatten() {
                None => materials.default_index(),
                Some(i) => {
                    uses_mtl = true;
                    let i = i as usize;
                    let (Some(slot), Some(source)) = (obj.scene_index.get(i), obj.mtl.get(i))
                    else {
                        return Err(mesh_error(ObjError {
                            file: path.to_path_buf(),
                            line: None,
                            message: format!(
                                "triangle {t} refers to material {i}, but the file has {}",
                                obj.mtl.len()
                            ),
                        }));
                    };
                    match *slot {
                        Some(scene_index) => scene_index,
                        None => {
                            let mut m = source.clone();
                            check_mtl_material(&m).map_err(|problem| {
                                mesh_error(ObjError {
                                    file: path.to_path_buf(),
                                    line: None,
                                    message: format!("MTL material `{}`: {problem}", m.name),
                                })
                            })?;
                            m.name = format!("{written}:{}", m.name);
                            m.back = None;
                            materials.list.push(m);
                            let scene_index = materials.list.len() - 1;
                            obj.scene_index[i] = Some(scene_index);
                            scene_index
                        }
                    }
                }
            };
            remapped.push(Some(to_u32(index)?));
        }
        mesh.materials = remapped;
        let material = if uses_mtl {
            None
        } else {
            Some(materials.default_index())
        };
        Ok((Arc::new(mesh), material))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::format::testing::*;

    #[test]
    fn mtl_materials_are_appended_once_and_every_triangle_has_a_material() {
        let s = parse(&with_camera(
            "[[material]]\nname = \"red\"\n\
             [[object]]\nmesh = \"models/teapot.obj\"\n\
             [[object]]\nmesh = \"models/teapot.obj\"\n\
             [[object]]\nmesh = \"models/plain.obj\"\n\
             [[object]]\nmesh = \"models/plain.obj\"\nmaterial = \"red\"\n",
        ))
        .expect("valid scene");
        let names: Vec<&str> = s.materials.iter().map(|m| m.name.as_str()).collect();
        // Triangle order decides the order: brass (1), then the default (None), then gold (0).
        assert_eq!(
            names,
            [
                "red",
                "models/teapot.obj:brass",
                "default",
                "models/teapot.obj:gold"
            ]
        );
        assert_eq!(s.materials[1].diffuse, DVec3::new(0.5, 0.4, 0.1));
        let mesh_of = |o: &Object| match &o.geometry {
            Geometry::Mesh { mesh, .. } => mesh.materials.clone(),
            other => panic!("expected a mesh, got {other:?}"),
        };
        for teapot in &s.objects[..2] {
            assert_eq!(
                teapot.material, None,
                "the triangles carry their MTL materials"
            );
            assert_eq!(mesh_of(teapot), [Some(1), Some(2), Some(3)]);
        }
        assert_eq!(s.objects[2].material, Some(2));
        assert_eq!(mesh_of(&s.objects[2]), [Some(2), Some(2)]);
        assert_eq!(s.objects[3].material, Some(0));
        assert_eq!(mesh_of(&s.objects[3]), [Some(0), Some(0)]);
    }

    #[test]
    fn mesh_errors_name_both_files() {
        let e = fails(
            &with_camera("[[object]]\nmesh = \"models/broken.obj\"\n"),
            5,
            "object[0].mesh",
            "cannot load the mesh: scenes/models/broken.obj:7: face index 9 is out of range",
        );
        assert_eq!(e.column(), Some(8));
        match e.kind() {
            SceneErrorKind::Mesh(obj) => assert_eq!(obj.line, Some(7)),
            other => panic!("expected a mesh error, got {other:?}"),
        }
    }

    /// Found by the scene fuzz target's invariant check (`build_world` positions finite): every
    /// number was finite, but `scale = 1e300` on a sphere of radius 1e300 put its vertices at
    /// infinity, and planes and meshes could overflow the same way.
    #[test]
    fn regression_fuzz_huge_scale_made_world_positions_infinite() {
        fails(
            &with_camera("[[object]]\nsphere = { radius = 1e300 }\nscale = 1e300\n"),
            5,
            "object[0].sphere",
            "single precision",
        );
        fails(
            &with_camera("[[object]]\nplane = { center = [1e308, 0, 0], size = 1.7e308 }\n"),
            5,
            "object[0].plane",
            "single precision",
        );
        fails(
            &with_camera("[[object]]\nmesh = \"models/plain.obj\"\nscale = [1, 1e300, 1]\n"),
            5,
            "object[0].mesh",
            "single precision",
        );
        // Beyond f32 even without overflowing f64: the renderer could not hold it.
        fails(
            &with_camera("[[object]]\nsphere = { center = [0, 0, 1e39] }\n"),
            5,
            "object[0].sphere",
            "single precision",
        );
        // Since issue 15 geometry may reach only 2^20 times camera.near from the eye (the GPU
        // clips in single precision), so the camera's near plane moves out with the scene.
        let s = parse(
            "[camera]\neye = [0, 1, 5e36]\ntarget = [0, 0, 0]\nnear = 1e31\nfar = 1e38\n\
             [[object]]\nsphere = { radius = 1e18 }\nscale = 1e18\n\
             [[object]]\nmesh = \"models/plain.obj\"\nscale = 1e-300\ntranslate = [-1e37, 0, 0]\n",
        )
        .expect("large but representable");
        let world = crate::scene::tessellate::build_world(&s);
        assert!(world.positions.iter().all(|p| p.is_finite()));
        assert!(world
            .normals
            .iter()
            .all(|n| (n.length() - 1.0).abs() < 1e-9));
    }

    #[test]
    fn scene_triangle_count_is_capped() {
        let sphere = "[[object]]\nsphere = { segments = 4096 }\n";
        assert!(
            parse(&with_camera(&sphere.repeat(2))).is_ok(),
            "two of the largest spheres fit"
        );
        let e = fails(
            &with_camera(&sphere.repeat(3)),
            9,
            "object[2].sphere",
            "more than the 33554432 a scene may hold",
        );
        assert!(matches!(e.kind(), SceneErrorKind::OutOfRange));
    }
}
