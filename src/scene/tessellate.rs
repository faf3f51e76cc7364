//! Analytic shapes as triangles, and the whole scene flattened into one world-space mesh.
//!
//! Spheres are exact in traced rays; the tessellation here is what the raster pass (and the BVH for
//! the hybrid mode) sees. Everything is in double precision; the GPU upload narrows to `f32`.

use crate::scene::mesh::TriangleMesh;
use crate::scene::types::{Geometry, Scene};
use glam::{DMat3, DVec3};
use std::borrow::Cow;

/// Below this many slices a "sphere" has no volume; the parser is expected to reject such counts,
/// but the tessellator still has to return a valid closed mesh.
const MIN_SLICES: u32 = 3;
/// Two stacks (two cones glued at the equator) is the fewest that keeps both poles apart.
const MIN_STACKS: u32 = 2;

/// A UV sphere with `segments` slices around the y axis and `segments / 2` stacks from pole to
/// pole. Poles are single vertices joined to their neighbouring ring by triangles, so no triangle
/// collapses to zero area there; the seam shares vertices (there are no texture coordinates to
/// split it for). Normals are the exact unit directions from the centre, not averaged faces.
///
/// Vertex count: `2 + (stacks - 1) * slices`; triangles: `2 * slices * (stacks - 1)`.
/// Counts below the minimum (3 slices, 2 stacks) are raised to it rather than producing an empty or
/// degenerate mesh.
/// How many triangles [`sphere`] makes for `segments`, without making them.
pub fn sphere_triangle_count(segments: u32) -> u64 {
    let slices = u64::from(segments.max(MIN_SLICES));
    let stacks = u64::from((segments / 2).max(MIN_STACKS));
    2 * slices * (stacks - 1)
}

/// A UV sphere around `center` of `radius` (scene units), with `segments` slices and half as many
/// stacks (at least the minimum); normals point outward and have unit length.
pub fn sphere(center: DVec3, radius: f64, segments: u32) -> TriangleMesh {
    let slices = segments.max(MIN_SLICES);
    let stacks = (segments / 2).max(MIN_STACKS);
    let rings = stacks - 1;
    let vertex_count = 2 + rings as usize * slices as usize;

    let mut directions = Vec::with_capacity(vertex_count);
    directions.push(DVec3::Y);
    for ring in 1..stacks {
        let theta = std::f64::consts::PI * f64::from(ring) / f64::from(stacks);
        let (sin_theta, cos_theta) = theta.sin_cos();
        for slice in 0..slices {
            let phi = std::f64::consts::TAU * f64::from(slice) / f64::from(slices);
            let (sin_phi, cos_phi) = phi.sin_cos();
            // phi runs from +x towards -z, i.e. counter-clockwise seen from +y.
            let d = DVec3::new(sin_theta * cos_phi, cos_theta, -sin_theta * sin_phi);
            // sin^2 + cos^2 is 1 only up to rounding; renormalise so the normals are unit to the ulp.
            directions.push(d.normalize());
        }
    }
    directions.push(DVec3::NEG_Y);

    let ring_vertex = |ring: u32, slice: u32| 1 + ring * slices + slice % slices;
    let south = vertex_count as u32 - 1;
    let mut triangles = Vec::with_capacity(2 * slices as usize * rings as usize);
    for s in 0..slices {
        // Seen from outside near the north pole, the ring runs counter-clockwise with growing phi.
        triangles.push([0, ring_vertex(0, s), ring_vertex(0, s + 1)]);
    }
    for ring in 0..rings.saturating_sub(1) {
        for s in 0..slices {
            let a = ring_vertex(ring, s);
            let b = ring_vertex(ring + 1, s);
            let c = ring_vertex(ring + 1, s + 1);
            let d = ring_vertex(ring, s + 1);
            triangles.push([a, b, c]);
            triangles.push([a, c, d]);
        }
    }
    for s in 0..slices {
        triangles.push([
            south,
            ring_vertex(rings - 1, s + 1),
            ring_vertex(rings - 1, s),
        ]);
    }

    TriangleMesh {
        positions: directions.iter().map(|&d| center + radius * d).collect(),
        normals: directions,
        triangles,
        materials: Vec::new(),
    }
}

/// The in-plane axes `(u, v)` of a plane with unit `normal`, per SPEC section 2: `u` is the unit
/// projection of world +x onto the plane, or of world +z when the normal is parallel to x; `v` is
/// `normal x u`, so `(u, v, normal)` is right-handed.
pub fn plane_axes(normal: DVec3) -> (DVec3, DVec3) {
    let n = normal.try_normalize().unwrap_or(DVec3::Y);
    let project = |a: DVec3| a - a.dot(n) * n;
    // "Parallel to x" has to allow for rounding in a normal that was itself normalised; 1e-9 is far
    // below any tilt a scene author means and far above the error of a unit vector.
    let u = match project(DVec3::X) {
        p if p.length() > 1e-9 => p.normalize(),
        _ => project(DVec3::Z).try_normalize().unwrap_or(DVec3::Z),
    };
    (u, n.cross(u))
}

/// A finite rectangle: `size[0]` along `u`, `size[1]` along `v` (see [`plane_axes`]), centred on
/// `center`, cut into a `segments` x `segments` grid of quads (two triangles each),
/// counter-clockwise seen from the side `normal` points to. Only one face is emitted: that both
/// faces are the same surface is for the renderer to honour.
pub fn plane(center: DVec3, normal: DVec3, size: [f64; 2], segments: u32) -> TriangleMesh {
    let (u, v) = plane_axes(normal);
    let n = u.cross(v);
    let k = segments.max(1);
    let corner = center - 0.5 * size[0] * u - 0.5 * size[1] * v;
    let mut positions = Vec::with_capacity(((k + 1) * (k + 1)) as usize);
    for j in 0..=k {
        for i in 0..=k {
            let (a, b) = (f64::from(i) / f64::from(k), f64::from(j) / f64::from(k));
            positions.push(corner + a * size[0] * u + b * size[1] * v);
        }
    }
    let index = |i: u32, j: u32| j * (k + 1) + i;
    let mut triangles = Vec::with_capacity((2 * k * k) as usize);
    for j in 0..k {
        for i in 0..k {
            let (p00, p10) = (index(i, j), index(i + 1, j));
            let (p11, p01) = (index(i + 1, j + 1), index(i, j + 1));
            triangles.push([p00, p10, p11]);
            triangles.push([p00, p11, p01]);
        }
    }
    TriangleMesh {
        normals: vec![n; positions.len()],
        positions,
        triangles,
        materials: Vec::new(),
    }
}

/// How many triangles [`plane`] makes for `segments`.
pub fn plane_triangle_count(segments: u32) -> u64 {
    2 * u64::from(segments.max(1)).pow(2)
}

/// Every object of a scene, in world space, in one indexed mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorldMesh {
    /// World-space vertex positions, indexed by the triangles.
    pub positions: Vec<DVec3>,
    /// Unit length, one per position.
    pub normals: Vec<DVec3>,
    /// Counter-clockwise seen from the front, whatever the object's transform.
    pub triangles: Vec<[u32; 3]>,
    /// Per triangle, an index into `Scene::materials`.
    pub triangle_material: Vec<u32>,
    /// Per triangle, the index of the object in `Scene::objects` it came from.
    pub object: Vec<u32>,
}

/// The matrix that carries normals: the cofactor matrix (`det * M^-T`) with the sign of the
/// determinant. It points the same way as the usual inverse-transpose, but needs no division, so it
/// stays finite for a singular or nearly singular `M` (a zero scale flattens an object onto a plane
/// whose normal it still gives).
fn normal_matrix(m: DMat3) -> DMat3 {
    let cofactor = DMat3::from_cols(
        m.y_axis.cross(m.z_axis),
        m.z_axis.cross(m.x_axis),
        m.x_axis.cross(m.y_axis),
    );
    if m.determinant() < 0.0 {
        -cofactor
    } else {
        cofactor
    }
}

/// Flattens the scene: each object's triangles with its transform applied (positions by the full
/// matrix, normals by the inverse-transpose and renormalised), winding reversed under a mirroring
/// transform so front faces stay counter-clockwise. A triangle's material is the object's, else the
/// mesh's own (already an index into `Scene::materials`), else 0.
pub fn build_world(scene: &Scene) -> WorldMesh {
    let mut world = WorldMesh::default();
    for (object_index, object) in scene.objects.iter().enumerate() {
        let local: Cow<'_, TriangleMesh> = match &object.geometry {
            Geometry::Mesh { mesh, .. } | Geometry::Triangles(mesh) => Cow::Borrowed(mesh.as_ref()),
            Geometry::Sphere {
                center,
                radius,
                segments,
            } => Cow::Owned(sphere(*center, *radius, *segments)),
            Geometry::Plane {
                center,
                normal,
                size,
                segments,
            } => Cow::Owned(plane(*center, *normal, *size, *segments)),
        };

        let matrix = object.transform.matrix();
        let linear = DMat3::from_mat4(matrix);
        let normals = normal_matrix(linear);
        let mirrored = linear.determinant() < 0.0;

        // Indices are u32 because that is what the GPU index buffers take; a scene that overflows
        // them would need hundreds of gigabytes of vertices first.
        let base = world.positions.len() as u32;
        world
            .positions
            .extend(local.positions.iter().map(|&p| matrix.transform_point3(p)));
        world
            .normals
            .extend(local.positions.iter().enumerate().map(|(i, _)| {
                let n = local.normals.get(i).copied().unwrap_or(DVec3::ZERO);
                // A normal that the transform annihilates (a zero scale along it) or a mesh that
                // lacks one keeps its local direction rather than becoming NaN.
                (normals * n)
                    .try_normalize()
                    .or_else(|| n.try_normalize())
                    .unwrap_or(DVec3::Y)
            }));

        let object_material = object.material.map(|m| m as u32);
        for (t, tri) in local.triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|i| base + i);
            world
                .triangles
                .push(if mirrored { [a, c, b] } else { [a, b, c] });
            let material = object_material
                .or_else(|| local.materials.get(t).copied().flatten())
                .unwrap_or(0);
            world.triangle_material.push(material);
            world.object.push(object_index as u32);
        }
    }
    world
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::types::{Material, Object, Transform};
    use std::sync::Arc;

    fn triangle_area(m: &TriangleMesh, t: [u32; 3]) -> f64 {
        let [a, b, c] = t.map(|i| m.positions[i as usize]);
        0.5 * (b - a).cross(c - a).length()
    }

    #[test]
    fn sphere_counts_and_unit_outward_normals() {
        let center = DVec3::new(1.0, -2.0, 3.0);
        for segments in [0, 3, 4, 7, 16, 64] {
            let m = sphere(center, 2.0, segments);
            let slices = segments.max(3) as usize;
            let stacks = (segments as usize / 2).max(2);
            assert_eq!(m.positions.len(), 2 + (stacks - 1) * slices, "{segments}");
            assert_eq!(m.normals.len(), m.positions.len());
            assert_eq!(m.triangles.len(), 2 * slices * (stacks - 1));
            for (p, n) in m.positions.iter().zip(&m.normals) {
                assert!((n.length() - 1.0).abs() < 1e-15, "unit normal");
                assert!(
                    (*p - center).normalize().dot(*n) > 1.0 - 1e-12,
                    "radial normal"
                );
                assert!(((*p - center).length() - 2.0).abs() < 1e-12);
            }
            for &t in &m.triangles {
                let [a, b, c] = t.map(|i| m.positions[i as usize]);
                let face = (b - a).cross(c - a);
                assert!(face.length() > 1e-6, "no degenerate triangle ({segments})");
                assert!(face.dot((a + b + c) / 3.0 - center) > 0.0, "CCW outward");
            }
        }
    }

    #[test]
    fn sphere_area_approaches_the_exact_one() {
        let r = 1.5;
        let exact = 4.0 * std::f64::consts::PI * r * r;
        let mut previous_error = f64::INFINITY;
        for segments in [16, 64, 256] {
            let m = sphere(DVec3::ZERO, r, segments);
            let area: f64 = m.triangles.iter().map(|&t| triangle_area(&m, t)).sum();
            let error = (exact - area) / exact;
            assert!(error > 0.0, "an inscribed polyhedron is smaller");
            assert!(error < previous_error / 3.0, "converges quadratically");
            previous_error = error;
        }
        assert!(previous_error < 2e-4, "{previous_error}");
        let m = sphere(DVec3::ZERO, r, 64);
        let area: f64 = m.triangles.iter().map(|&t| triangle_area(&m, t)).sum();
        assert!((area - exact).abs() / exact < 3e-3);
    }

    #[test]
    fn sphere_uses_every_vertex_and_is_closed() {
        let m = sphere(DVec3::ZERO, 1.0, 12);
        let mut used = vec![false; m.positions.len()];
        let mut edges = std::collections::HashMap::new();
        for t in &m.triangles {
            for k in 0..3 {
                used[t[k] as usize] = true;
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        assert!(used.iter().all(|&u| u));
        // Closed and consistently wound: every directed edge once, its reverse once.
        for (&(a, b), &count) in &edges {
            assert_eq!(count, 1);
            assert_eq!(edges.get(&(b, a)), Some(&1));
        }
    }

    fn check_plane(center: DVec3, normal: DVec3, size: [f64; 2], expected_u: DVec3) {
        for segments in [1, 3] {
            check_plane_grid(center, normal, size, expected_u, segments);
        }
    }

    fn check_plane_grid(
        center: DVec3,
        normal: DVec3,
        size: [f64; 2],
        expected_u: DVec3,
        segments: u32,
    ) {
        let m = plane(center, normal, size, segments);
        let n = normal.normalize();
        let (u, v) = plane_axes(normal);
        assert!(
            (u - expected_u).length() < 1e-12,
            "u = {u}, expected {expected_u}"
        );
        assert!((v - n.cross(expected_u)).length() < 1e-12);
        assert_eq!(m.triangles.len() as u64, plane_triangle_count(segments));
        assert_eq!(
            m.positions.len(),
            ((segments + 1) * (segments + 1)) as usize
        );
        // The grid tiles the rectangle: the triangles' areas add up to it.
        let area: f64 = m
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| m.positions[i as usize]);
                0.5 * (b - a).cross(c - a).length()
            })
            .sum();
        assert!((area - size[0] * size[1]).abs() < 1e-9 * size[0] * size[1]);
        for &t in &m.triangles {
            let [a, b, c] = t.map(|i| m.positions[i as usize]);
            let face = (b - a).cross(c - a);
            assert!(
                face.normalize().dot(n) > 1.0 - 1e-12,
                "CCW from the normal side"
            );
        }
        for nn in &m.normals {
            assert!((*nn - n).length() < 1e-15);
        }
        // Extent along u is size[0] and along v is size[1].
        let along = |axis: DVec3| {
            let ds: Vec<f64> = m
                .positions
                .iter()
                .map(|p| (*p - center).dot(axis))
                .collect();
            ds.iter().cloned().fold(f64::MIN, f64::max)
                - ds.iter().cloned().fold(f64::MAX, f64::min)
        };
        assert!((along(u) - size[0]).abs() < 1e-12);
        assert!((along(v) - size[1]).abs() < 1e-12);
        assert!(m
            .positions
            .iter()
            .all(|p| (*p - center).dot(n).abs() < 1e-12));
    }

    #[test]
    fn plane_axes_follow_the_spec() {
        let c = DVec3::new(0.5, 2.0, -1.0);
        // Floor: u = +x, v = y x x = -z.
        check_plane(c, DVec3::Y, [10.0, 4.0], DVec3::X);
        check_plane(c, DVec3::NEG_Y, [10.0, 4.0], DVec3::X);
        check_plane(c, DVec3::Z, [3.0, 1.0], DVec3::X);
        // Normal parallel to x (either sign): u is world +z.
        check_plane(c, DVec3::X, [2.0, 6.0], DVec3::Z);
        check_plane(c, DVec3::NEG_X, [2.0, 6.0], DVec3::Z);
        // Tilted: u is the normalised projection of +x.
        let n = DVec3::new(1.0, 1.0, 0.0).normalize();
        check_plane(c, n, [1.0, 2.0], DVec3::new(1.0, -1.0, 0.0).normalize());
        // A normal that is not unit is normalised first.
        check_plane(c, DVec3::new(0.0, 3.0, 0.0), [1.0, 1.0], DVec3::X);
        // u x v is the normal, so v of the floor is -z as the spec's normal x u says.
        assert!((plane_axes(DVec3::Y).1 - DVec3::NEG_Z).length() < 1e-15);
    }

    fn scene_with(objects: Vec<Object>) -> Scene {
        let materials = vec![Material::opengl_default("a"), Material::opengl_default("b")];
        Scene {
            objects,
            ..crate::scene::fixtures::scene(8, 8, materials)
        }
    }

    /// Every world triangle's CCW face normal agrees with its vertex normals.
    fn assert_fronts_agree(w: &WorldMesh) {
        for &t in &w.triangles {
            let [a, b, c] = t.map(|i| w.positions[i as usize]);
            let face = (b - a).cross(c - a);
            for i in t {
                let n = w.normals[i as usize];
                assert!((n.length() - 1.0).abs() < 1e-12);
                assert!(face.dot(n) > 0.0, "front face CCW along its normals");
            }
        }
    }

    #[test]
    fn build_world_keeps_ccw_fronts_under_mirroring() {
        let sphere_object = |scale: DVec3| Object {
            geometry: Geometry::Sphere {
                center: DVec3::new(0.3, 0.0, 0.0),
                radius: 1.0,
                segments: 16,
            },
            material: Some(1),
            transform: Transform {
                translate: DVec3::new(5.0, 0.0, 0.0),
                rotate: DVec3::new(10.0, 20.0, 30.0),
                scale,
            },
        };
        for scale in [
            DVec3::ONE,
            DVec3::new(-1.0, 1.0, 1.0),
            DVec3::new(2.0, -0.5, 3.0),
            DVec3::splat(-1e-3),
        ] {
            let w = build_world(&scene_with(vec![sphere_object(scale)]));
            assert_fronts_agree(&w);
            // Outward, too: the normals point away from the transformed centre.
            let m = Transform {
                translate: DVec3::new(5.0, 0.0, 0.0),
                rotate: DVec3::new(10.0, 20.0, 30.0),
                scale,
            }
            .matrix();
            let centre = m.transform_point3(DVec3::new(0.3, 0.0, 0.0));
            for (p, n) in w.positions.iter().zip(&w.normals) {
                assert!((*p - centre).dot(*n) > 0.0, "outward under scale {scale}");
            }
            assert!(w.triangle_material.iter().all(|&m| m == 1));
        }
    }

    #[test]
    fn build_world_concatenates_objects_and_materials() {
        let mesh = TriangleMesh {
            positions: vec![DVec3::ZERO, DVec3::X, DVec3::Y],
            normals: vec![DVec3::Z; 3],
            triangles: vec![[0, 1, 2], [0, 1, 2]],
            materials: vec![Some(1), None],
        };
        let objects = vec![
            Object {
                geometry: Geometry::Plane {
                    center: DVec3::ZERO,
                    normal: DVec3::Y,
                    size: [2.0, 2.0],
                    segments: 1,
                },
                material: None,
                transform: Transform::default(),
            },
            Object {
                geometry: Geometry::Triangles(Arc::new(mesh)),
                material: None,
                transform: Transform {
                    scale: DVec3::new(1.0, 1.0, 0.0),
                    ..Transform::default()
                },
            },
        ];
        let w = build_world(&scene_with(objects));
        assert_eq!(w.positions.len(), 7);
        assert_eq!(w.triangles.len(), 4);
        assert_eq!(w.triangles[2], [4, 5, 6]);
        assert_eq!(w.object, vec![0, 0, 1, 1]);
        assert_eq!(w.triangle_material, vec![0, 0, 1, 0]);
        // The zero z scale keeps the in-plane triangle's normal (+z) finite and unit.
        assert!(w.normals.iter().all(|n| (n.length() - 1.0).abs() < 1e-12));
        assert!((w.normals[4] - DVec3::Z).length() < 1e-12);
        assert_fronts_agree(&w);
    }
}
