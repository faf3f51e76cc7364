//! The traced world's primitives in double precision, world space: the world mesh's triangles
//! (meshes, and the triangles given in code), exact spheres with their object transform (an
//! ellipsoid under a non-uniform scale), and plane rectangles (parallelograms under a shear).
//! Tessellated spheres and plane grids of the world mesh are the raster pass's; traced rays see
//! the exact shapes.

use crate::scene::tessellate::{plane_axes, WorldMesh};
use crate::scene::{Geometry, Scene};
use glam::{DMat3, DMat4, DVec3};

/// One traced primitive in world space, as the BVH is built over and the CPU reference intersects.
#[derive(Clone, Debug, PartialEq)]
pub enum Primitive {
    /// Counter-clockwise seen from the front, with one unit shading normal per corner.
    Triangle {
        /// The corners, in world space.
        positions: [DVec3; 3],
        /// Unit shading normals, one per corner.
        normals: [DVec3; 3],
        /// Index into `Scene::materials`.
        material: u32,
    },
    /// The unit sphere carried to the world by `unit_to_world` (affine, invertible).
    Sphere {
        /// Carries the unit sphere to the world.
        unit_to_world: DMat4,
        /// Index into `Scene::materials`.
        material: u32,
    },
    /// The points `center + a * half_u + b * half_v` with `|a|, |b| <= 1`; `normal` is unit, the
    /// plane's normal carried by the object's normal matrix (both faces are the same surface).
    Rectangle {
        /// The rectangle's centre, in world space.
        center: DVec3,
        /// Half the first side: from the centre to the middle of an edge.
        half_u: DVec3,
        /// Half the second side.
        half_v: DVec3,
        /// Unit normal of the rectangle's plane.
        normal: DVec3,
        /// Index into `Scene::materials`.
        material: u32,
    },
}

/// A sphere whose transform squashes it below this fraction of its radius along some axis is
/// dropped: it has no inside a ray could meet (a zero scale), and its world-to-unit matrix would
/// not be finite.
const MIN_RELATIVE_THICKNESS: f64 = 1e-12;

impl Primitive {
    /// The primitive's index into `Scene::materials`.
    pub fn material(&self) -> u32 {
        match self {
            Primitive::Triangle { material, .. }
            | Primitive::Sphere { material, .. }
            | Primitive::Rectangle { material, .. } => *material,
        }
    }

    /// The world-space bounding box, exact in double precision.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        match self {
            Primitive::Triangle { positions: p, .. } => {
                (p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]))
            }
            Primitive::Sphere { unit_to_world, .. } => {
                // The ellipsoid's half-extent along world axis i is the length of row i of the
                // linear part (the support function of the unit sphere).
                let m = DMat3::from_mat4(*unit_to_world).transpose();
                let extent = DVec3::new(m.x_axis.length(), m.y_axis.length(), m.z_axis.length());
                let c = unit_to_world.w_axis.truncate();
                (c - extent, c + extent)
            }
            Primitive::Rectangle {
                center,
                half_u,
                half_v,
                ..
            } => {
                let extent = half_u.abs() + half_v.abs();
                (*center - extent, *center + extent)
            }
        }
    }

    /// A rectangle as the two triangles it is made of (corners `c - u - v`, `c + u - v`,
    /// `c + u + v` and `c - u - v`, `c + u + v`, `c - u + v`), wound counter-clockwise about its
    /// normal, which every corner takes as its shading normal; `None` for the other kinds.
    pub fn rectangle_as_triangles(&self) -> Option<[Primitive; 2]> {
        let Primitive::Rectangle {
            center,
            half_u,
            half_v,
            normal,
            material,
        } = *self
        else {
            return None;
        };
        let corners = [
            center - half_u - half_v,
            center + half_u - half_v,
            center + half_u + half_v,
            center - half_u + half_v,
        ];
        // Under a mirroring transform u x v points against the normal: the other winding.
        let order = if half_u.cross(half_v).dot(normal) >= 0.0 {
            [[0, 1, 2], [0, 2, 3]]
        } else {
            [[0, 2, 1], [0, 3, 2]]
        };
        Some(order.map(|[a, b, c]| Primitive::Triangle {
            positions: [corners[a], corners[b], corners[c]],
            normals: [normal; 3],
            material,
        }))
    }
}

/// The traced primitives of `scene`, in a fixed order: for each object in turn, its triangles (in
/// world-mesh order), its sphere or its rectangle. `world` is `build_world(scene)`.
pub fn primitives(scene: &Scene, world: &WorldMesh) -> Vec<Primitive> {
    primitives_with(scene, world, true)
}

/// As [`primitives`], with spheres as their tessellated triangles where `exact_spheres` is false:
/// hybrid mode traces the surfaces it rasterises, so that a ray spawned from a rasterised facet
/// never starts inside the exact sphere around it (which would shadow and reflect it on itself).
pub fn primitives_with(scene: &Scene, world: &WorldMesh, exact_spheres: bool) -> Vec<Primitive> {
    let mut out = Vec::with_capacity(world.triangles.len());
    let mut next_triangle = 0usize;
    for (index, object) in scene.objects.iter().enumerate() {
        let first = next_triangle;
        while next_triangle < world.object.len() && world.object[next_triangle] as usize == index {
            next_triangle += 1;
        }
        let material = object.material.unwrap_or(0) as u32;
        let matrix = object.transform.matrix();
        let as_triangles = !exact_spheres && matches!(object.geometry, Geometry::Sphere { .. });
        match &object.geometry {
            _ if as_triangles => {
                for t in first..next_triangle {
                    let tri = world.triangles[t];
                    out.push(Primitive::Triangle {
                        positions: tri.map(|i| world.positions[i as usize]),
                        normals: tri.map(|i| world.normals[i as usize]),
                        material: world.triangle_material[t],
                    });
                }
            }
            Geometry::Mesh { .. } | Geometry::Triangles(_) => {
                for t in first..next_triangle {
                    let tri = world.triangles[t];
                    out.push(Primitive::Triangle {
                        positions: tri.map(|i| world.positions[i as usize]),
                        normals: tri.map(|i| world.normals[i as usize]),
                        material: world.triangle_material[t],
                    });
                }
            }
            Geometry::Sphere { center, radius, .. } => {
                let unit_to_world = matrix
                    * DMat4::from_translation(*center)
                    * DMat4::from_scale(DVec3::splat(*radius));
                let linear = DMat3::from_mat4(unit_to_world);
                let scale =
                    linear.x_axis.length() + linear.y_axis.length() + linear.z_axis.length();
                let thin = linear.determinant().abs() <= (MIN_RELATIVE_THICKNESS * scale).powi(3)
                    || !unit_to_world.inverse().is_finite();
                if !thin {
                    out.push(Primitive::Sphere {
                        unit_to_world,
                        material,
                    });
                }
            }
            Geometry::Plane {
                center,
                normal,
                size,
                ..
            } => {
                let (u, v) = plane_axes(*normal);
                let linear = DMat3::from_mat4(matrix);
                let half_u = linear * (0.5 * size[0] * u);
                let half_v = linear * (0.5 * size[1] * v);
                let mut n = half_u.cross(half_v);
                // A mirroring transform turns u x v against the transformed normal; the world
                // mesh's normal matrix keeps the plane's own side, and so does this.
                if linear.determinant() < 0.0 {
                    n = -n;
                }
                if let Some(n) = n.try_normalize() {
                    out.push(Primitive::Rectangle {
                        center: matrix.transform_point3(*center),
                        half_u,
                        half_v,
                        normal: n,
                        material,
                    });
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::tessellate::build_world;
    use crate::scene::{Material, Object, Transform};

    fn scene_with(objects: Vec<Object>) -> Scene {
        let mut scene = crate::scene::fixtures::scene(
            8,
            8,
            vec![Material::opengl_default("a"), Material::opengl_default("b")],
        );
        scene.objects = objects;
        scene
    }

    #[test]
    fn spheres_and_planes_are_exact_and_meshes_keep_their_triangles() {
        let transform = Transform {
            translate: DVec3::new(1.0, 2.0, 3.0),
            rotate: DVec3::new(10.0, 20.0, 30.0),
            scale: DVec3::new(1.0, 2.0, 0.5),
        };
        let scene = scene_with(vec![
            Object {
                geometry: Geometry::Sphere {
                    center: DVec3::new(0.0, 1.0, 0.0),
                    radius: 2.0,
                    segments: 16,
                },
                material: Some(1),
                transform: transform.clone(),
            },
            Object {
                geometry: Geometry::Plane {
                    center: DVec3::ZERO,
                    normal: DVec3::Y,
                    size: [4.0, 2.0],
                    segments: 8,
                },
                material: None,
                transform: Transform::default(),
            },
            Object {
                geometry: Geometry::Triangles(std::sync::Arc::new(
                    crate::scene::tessellate::plane(DVec3::ZERO, DVec3::Z, [1.0, 1.0], 2),
                )),
                material: Some(1),
                transform: Transform::default(),
            },
        ]);
        let world = build_world(&scene);
        let prims = primitives(&scene, &world);
        assert_eq!(prims.len(), 1 + 1 + 8);
        let Primitive::Sphere {
            unit_to_world,
            material,
        } = &prims[0]
        else {
            panic!("{:?}", prims[0]);
        };
        assert_eq!(*material, 1);
        // The sphere's north pole goes where the transform takes the object-space point.
        let north = transform
            .matrix()
            .transform_point3(DVec3::new(0.0, 3.0, 0.0));
        assert!((unit_to_world.transform_point3(DVec3::Y) - north).length() < 1e-12);
        let Primitive::Rectangle {
            center,
            half_u,
            half_v,
            normal,
            ..
        } = &prims[1]
        else {
            panic!("{:?}", prims[1]);
        };
        assert_eq!(*center, DVec3::ZERO);
        assert!((*half_u - DVec3::new(2.0, 0.0, 0.0)).length() < 1e-15);
        assert!((*half_v - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-15);
        assert!((*normal - DVec3::Y).length() < 1e-15);
        assert!(prims[2..]
            .iter()
            .all(|p| matches!(p, Primitive::Triangle { material: 1, .. })));
    }

    #[test]
    fn a_flattened_sphere_is_dropped_and_a_mirrored_plane_keeps_its_side() {
        let flat = Transform {
            scale: DVec3::new(1.0, 0.0, 1.0),
            ..Transform::default()
        };
        let mirrored = Transform {
            scale: DVec3::new(-1.0, 1.0, 1.0),
            ..Transform::default()
        };
        let sphere = Geometry::Sphere {
            center: DVec3::ZERO,
            radius: 1.0,
            segments: 8,
        };
        let plane = Geometry::Plane {
            center: DVec3::ZERO,
            normal: DVec3::Y,
            size: [1.0, 1.0],
            segments: 1,
        };
        let scene = scene_with(vec![
            Object {
                geometry: sphere,
                material: None,
                transform: flat,
            },
            Object {
                geometry: plane,
                material: None,
                transform: mirrored,
            },
        ]);
        let prims = primitives(&scene, &build_world(&scene));
        assert_eq!(prims.len(), 1);
        let Primitive::Rectangle { normal, .. } = prims[0] else {
            panic!("{:?}", prims[0]);
        };
        assert!((normal - DVec3::Y).length() < 1e-15, "{normal}");
    }

    #[test]
    fn bounds_enclose_the_shapes() {
        let unit_to_world = DMat4::from_translation(DVec3::new(1.0, 0.0, 0.0))
            * DMat4::from_rotation_z(0.7)
            * DMat4::from_scale(DVec3::new(3.0, 1.0, 2.0));
        let s = Primitive::Sphere {
            unit_to_world,
            material: 0,
        };
        let (lo, hi) = s.bounds();
        let mut touched = [false; 6];
        for i in 0..20_000 {
            // Fibonacci points on the unit sphere.
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / 20_000.0;
            let phi = i as f64 * 2.399_963_229_728_653;
            let r = (1.0 - z * z).sqrt();
            let p = unit_to_world.transform_point3(DVec3::new(r * phi.cos(), r * phi.sin(), z));
            assert!(p.cmpge(lo - 1e-12).all() && p.cmple(hi + 1e-12).all());
            for k in 0..3 {
                touched[k] |= p[k] - lo[k] < 1e-3;
                touched[3 + k] |= hi[k] - p[k] < 1e-3;
            }
        }
        assert!(touched.iter().all(|&t| t), "the box is tight: {touched:?}");
    }
}
