//! The reference image: one primary ray per pixel centre, cast in `f64` against the world
//! triangles, shaded with the light model of [`super::light`].
//!
//! The conventions here are the GPU renderer's, stated once:
//!
//! - **Camera** ([`camera_basis`], [`camera_ray`]): right-handed look-at, `forward =
//!   normalize(target - eye)`, `right = normalize(forward x up)`, `up' = right x forward`; vertical
//!   field of view `fov_y` degrees, aspect `width / height`; pixel coordinates with (0, 0) the
//!   top-left corner of the image, pixel centres at +0.5, row 0 at the top.
//! - **Visibility**: the nearest hit whose view-space depth `z = (x - eye) . forward` satisfies
//!   `near <= z <= far`, as the GPU's clip volume and depth test give. The triangle test is
//!   watertight (Woop, Benthin and Wald 2013), so a ray through a shared edge or vertex always hits
//!   one of the triangles there and a pixel centre on a quad's diagonal is never a hole.
//! - **Face**: front when the triangle is counter-clockwise on screen, `dot((p1 - p0) x (p2 - p0),
//!   dir) < 0`. With `lighting.two_side`, back faces negate the normal and use the material's
//!   `back` material (the same material if it has none); without it, back faces use the front
//!   material and the unflipped normal, as OpenGL does.
//! - **Pixel shading**: `N` is the barycentric interpolation of the vertex normals, renormalised;
//!   where it is the zero vector, the triangle's geometric normal (its front side) instead. The
//!   result is not clamped.
//! - **Vertex shading** (Gouraud): each of the triangle's three vertices is lit with its own normal
//!   (renormalised; a zero one stays zero and gives the ambient and emission terms only) and its
//!   own `V`, each channel clamped to [0, 1], and the three colours interpolated with the hit's
//!   barycentrics. Ray barycentrics are the world-space ones, which are exactly the
//!   perspective-correct weights the GPU interpolates with.
//! - **Viewer**: `V = normalize(eye - x)` with `lighting.local_viewer` (the zero vector if `x` is
//!   the eye), otherwise the camera's backward axis `-forward` (OpenGL's infinite viewer).
//! - **Misses** are `output.background`. No encoding is applied here.

use super::light::shade;
use crate::frame::Frame;
use crate::scene::tessellate::WorldMesh;
use crate::scene::{Camera, Material, PosedLight, Scene, Shading};
use glam::DVec3;

/// The camera's orthonormal frame and field of view, as both the reference and the GPU's view and
/// projection matrices use them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraBasis {
    /// The camera position, in world space.
    pub eye: DVec3,
    /// Unit, from the eye toward the target.
    pub forward: DVec3,
    /// Unit, `normalize(forward x up)`.
    pub right: DVec3,
    /// Unit, `right x forward`: the true up, perpendicular to `forward`.
    pub up: DVec3,
    /// `tan(fov_y / 2)`.
    pub tan_half_fov_y: f64,
}

impl CameraBasis {
    /// The primary ray through pixel coordinates (`px`, `py`) of a `width` x `height` image: its
    /// origin (the eye) and unit direction. (0, 0) is the image's top-left corner, pixel centres
    /// are at +0.5.
    pub fn ray(&self, width: u32, height: u32, px: f64, py: f64) -> (DVec3, DVec3) {
        let w = f64::from(width.max(1));
        let h = f64::from(height.max(1));
        let sx = (2.0 * px / w - 1.0) * self.tan_half_fov_y * (w / h);
        let sy = (1.0 - 2.0 * py / h) * self.tan_half_fov_y;
        let dir = self.forward + self.right * sx + self.up * sy;
        (self.eye, unit_or(dir, self.forward))
    }

    /// View-space depth of a world point: its distance in front of the eye along `forward`.
    pub fn depth(&self, x: DVec3) -> f64 {
        (x - self.eye).dot(self.forward)
    }
}

/// The camera's frame (see [`crate::scene::camera::basis`] for the degenerate cases).
pub fn camera_basis(camera: &Camera) -> CameraBasis {
    // One statement of the camera's axes, for the GPU's matrices and the reference's rays alike.
    let (forward, right, up) = crate::scene::camera::basis(camera);
    CameraBasis {
        eye: camera.eye,
        forward,
        right,
        up,
        tan_half_fov_y: (camera.fov_y.to_radians() * 0.5).tan(),
    }
}

/// The primary ray through pixel coordinates (`px`, `py`): see [`CameraBasis::ray`].
pub fn camera_ray(camera: &Camera, width: u32, height: u32, px: f64, py: f64) -> (DVec3, DVec3) {
    camera_basis(camera).ray(width, height, px, py)
}

/// What a pixel's centre ray found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceHit {
    /// Index into `WorldMesh::triangles`; [`super::EXACT_SPHERE_TRIANGLE`] for an exact sphere
    /// of [`super::render_exact`].
    pub triangle: u32,
    /// `WorldMesh::object` of that triangle.
    pub object: u32,
    /// Whether the triangle is counter-clockwise on screen.
    pub front: bool,
    /// View-space depth of the hit.
    pub depth: f64,
}

/// Per pixel: the hit (or `None` for a miss) and whether the pixel is near an edge, so
/// comparisons can leave out the pixels where a rasteriser's coverage may legitimately differ
/// from one centre ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelInfo {
    /// The first surface the pixel's centre ray hits, or `None` for a miss (background).
    pub hit: Option<SurfaceHit>,
    /// One of the eight neighbouring centre rays misses where this one hits (or hits where it
    /// misses), hits another object, hits the other face, or hits a surface at a depth the plane
    /// of this pixel's triangle does not predict (a self-occluding silhouette, or a surface so
    /// steep to the view that neighbouring pixels are far apart on it).
    pub near_edge: bool,
}

/// A reference image: linear radiance, row-major, top row first.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceImage {
    /// Pixels per row.
    pub width: u32,
    /// Rows of pixels.
    pub height: u32,
    /// Linear RGB radiance, `width * height` entries.
    pub radiance: Vec<DVec3>,
    /// Per pixel, the hit and its edge flag, same order as `radiance`.
    pub coverage: Vec<PixelInfo>,
}

impl ReferenceImage {
    /// The image narrowed to the `f32` frame the encoders and comparisons take.
    pub fn to_frame(&self) -> Frame {
        Frame::from_pixels(
            self.width,
            self.height,
            self.radiance.iter().map(|c| c.as_vec3()).collect(),
        )
    }

    /// Radiance at pixel (`x`, `y`), `None` outside the image.
    pub fn radiance_at(&self, x: u32, y: u32) -> Option<DVec3> {
        self.index(x, y).and_then(|i| self.radiance.get(i).copied())
    }

    /// Coverage of pixel (`x`, `y`), `None` outside the image.
    pub fn info_at(&self, x: u32, y: u32) -> Option<&PixelInfo> {
        self.index(x, y).and_then(|i| self.coverage.get(i))
    }

    fn index(&self, x: u32, y: u32) -> Option<usize> {
        (x < self.width && y < self.height).then(|| y as usize * self.width as usize + x as usize)
    }
}

/// The reference image of `scene` with `world` (its triangles in world space) lit by `lights`
/// (posed at the frame's time), at `scene.output`'s size, one ray per pixel centre.
///
/// Triangles with a vertex index out of range are left out; a material index out of range falls
/// back to the OpenGL default material; missing normals fall back to the geometric normal.
pub fn render(
    scene: &Scene,
    world: &WorldMesh,
    lights: &[PosedLight],
    shading: Shading,
) -> ReferenceImage {
    let width = scene.output.width;
    let height = scene.output.height;
    let basis = camera_basis(&scene.camera);
    let bvh = Bvh::build(world);
    let fallback_material = Material::opengl_default("default");
    let shader = HitShader {
        scene,
        world,
        lights,
        shading,
        basis: &basis,
        fallback_material: &fallback_material,
    };

    let count = width as usize * height as usize;
    let mut radiance = Vec::with_capacity(count);
    let mut hits = Vec::with_capacity(count);
    for py in 0..height {
        for px in 0..width {
            let (origin, dir) = basis.ray(width, height, f64::from(px) + 0.5, f64::from(py) + 0.5);
            // Depth grows along the ray by dir . forward per unit of t; that is positive for every
            // pixel because fov_y < 180.
            let cos = dir.dot(basis.forward);
            let hit = if cos > 0.0 {
                bvh.intersect(
                    world,
                    &Ray::new(origin, dir),
                    scene.camera.near / cos,
                    scene.camera.far / cos,
                )
            } else {
                None
            };
            match hit {
                Some(hit) => {
                    radiance.push(shader.shade(&hit));
                    hits.push(Some(hit));
                }
                None => {
                    radiance.push(scene.output.background);
                    hits.push(None);
                }
            }
        }
    }

    let centres: Vec<Option<CentreHit>> = hits
        .iter()
        .map(|h| h.as_ref().map(|h| CentreHit::of_triangle(world, h)))
        .collect();
    let coverage = coverage(&basis, width, height, &centres);
    ReferenceImage {
        width,
        height,
        radiance,
        coverage,
    }
}

/// What shading a hit needs besides the hit.
pub(super) struct HitShader<'a> {
    pub(super) scene: &'a Scene,
    pub(super) world: &'a WorldMesh,
    pub(super) lights: &'a [PosedLight],
    pub(super) shading: Shading,
    pub(super) basis: &'a CameraBasis,
    pub(super) fallback_material: &'a Material,
}

impl HitShader<'_> {
    /// The material a face is lit with and the sign its normal takes: with two-sided lighting a
    /// back face uses the front material's `back` (or the front material itself) and the negated
    /// normal; otherwise every face uses the front material and the unflipped normal. An index
    /// out of range is the OpenGL default material.
    pub(super) fn face_material(&self, front_material: usize, front: bool) -> (&Material, f64) {
        let back_face_lit = self.scene.lighting.two_side && !front;
        let material_index = if back_face_lit {
            self.scene
                .materials
                .get(front_material)
                .and_then(|m| m.back)
                .unwrap_or(front_material)
        } else {
            front_material
        };
        let material = self
            .scene
            .materials
            .get(material_index)
            .unwrap_or(self.fallback_material);
        (material, if back_face_lit { -1.0 } else { 1.0 })
    }

    pub(super) fn shade(&self, hit: &Hit) -> DVec3 {
        let Some(tri) = Triangle::get(self.world, hit.triangle) else {
            return self.scene.output.background;
        };
        let model = &self.scene.lighting;
        let front_material = self
            .world
            .triangle_material
            .get(hit.triangle as usize)
            .map_or(usize::MAX, |&m| m as usize);
        let (material, sign) = self.face_material(front_material, hit.front);
        let normal = |k: usize| {
            self.world
                .normals
                .get(tri.index[k] as usize)
                .copied()
                .unwrap_or(DVec3::ZERO)
        };
        let b = hit.barycentrics;

        match self.shading {
            Shading::Pixel => {
                let x = hit.point;
                let interpolated = normal(0) * b[0] + normal(1) * b[1] + normal(2) * b[2];
                let n = nonzero_unit(interpolated)
                    .unwrap_or_else(|| unit_or(tri.geometric_normal(), DVec3::ZERO));
                shade(model, material, self.lights, x, n * sign, self.viewer(x))
            }
            Shading::Vertex => (0..3)
                .map(|k| {
                    let n = unit_or(normal(k), DVec3::ZERO) * sign;
                    let x = tri.p[k];
                    let c = shade(model, material, self.lights, x, n, self.viewer(x));
                    c.clamp(DVec3::ZERO, DVec3::ONE) * b[k]
                })
                .sum(),
        }
    }

    pub(super) fn viewer(&self, x: DVec3) -> DVec3 {
        if self.scene.lighting.local_viewer {
            unit_or(self.basis.eye - x, DVec3::ZERO)
        } else {
            -self.basis.forward
        }
    }
}

/// How far (as a fraction of the neighbour's ray length) a neighbour's hit may lie off the plane
/// of this pixel's triangle before the pair counts as a depth discontinuity. Curved tessellated
/// surfaces stay far below it between adjacent pixels; an occluding silhouette jumps past it.
const DEPTH_JUMP: f64 = 0.05;

/// What [`coverage`] needs of a pixel's centre hit, whatever the surface: a triangle of the
/// world, or (for [`super::exact`]) an analytic sphere.
#[derive(Clone, Copy, Debug)]
pub(super) struct CentreHit {
    pub(super) triangle: u32,
    pub(super) object: u32,
    pub(super) front: bool,
    /// Ray length of the hit (unit direction).
    pub(super) t: f64,
    pub(super) point: DVec3,
    /// A normal of the plane the neighbours' hits are expected near (the triangle's plane, or
    /// a curved surface's tangent plane); `None` when it is unknown, which makes every
    /// neighbour an edge.
    pub(super) plane_normal: Option<DVec3>,
}

impl CentreHit {
    pub(super) fn of_triangle(world: &WorldMesh, hit: &Hit) -> CentreHit {
        CentreHit {
            triangle: hit.triangle,
            object: hit.object,
            front: hit.front,
            t: hit.t,
            point: hit.point,
            plane_normal: Triangle::get(world, hit.triangle).map(|t| t.geometric_normal()),
        }
    }
}

pub(super) fn coverage(
    basis: &CameraBasis,
    width: u32,
    height: u32,
    hits: &[Option<CentreHit>],
) -> Vec<PixelInfo> {
    let at = |x: i64, y: i64| -> Option<Option<&CentreHit>> {
        if x < 0 || y < 0 || x >= i64::from(width) || y >= i64::from(height) {
            return None;
        }
        hits.get(y as usize * width as usize + x as usize)
            .map(Option::as_ref)
    };
    let mut out = Vec::with_capacity(hits.len());
    for py in 0..i64::from(height) {
        for px in 0..i64::from(width) {
            let this = at(px, py).flatten();
            let surface = this.and_then(|h| Some((h, h.plane_normal?)));
            let mut near_edge = false;
            for (dx, dy) in NEIGHBOURS {
                let Some(other) = at(px + dx, py + dy) else {
                    continue;
                };
                near_edge |= match (surface, other) {
                    (None, None) => false,
                    (Some((h, plane_normal)), Some(o)) => {
                        h.object != o.object
                            || h.front != o.front
                            || off_plane(
                                basis,
                                width,
                                height,
                                (px + dx, py + dy),
                                plane_normal,
                                h.point,
                                o.t,
                            )
                    }
                    _ => true,
                };
            }
            out.push(PixelInfo {
                hit: this.map(|h| SurfaceHit {
                    triangle: h.triangle,
                    object: h.object,
                    front: h.front,
                    depth: basis.depth(h.point),
                }),
                near_edge,
            });
        }
    }
    out
}

const NEIGHBOURS: [(i64, i64); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// Whether the neighbour pixel's hit at ray length `t_other` lies off the plane with normal `g`
/// through `point` by more than [`DEPTH_JUMP`] of its ray length.
fn off_plane(
    basis: &CameraBasis,
    width: u32,
    height: u32,
    (qx, qy): (i64, i64),
    g: DVec3,
    point: DVec3,
    t_other: f64,
) -> bool {
    let (origin, dir) = basis.ray(width, height, qx as f64 + 0.5, qy as f64 + 0.5);
    let denominator = dir.dot(g);
    if denominator == 0.0 {
        return true;
    }
    let t_plane = (point - origin).dot(g) / denominator;
    // Written so that a NaN (a ray nearly parallel to the plane) counts as off the plane.
    let on_plane = (t_plane - t_other).abs() <= DEPTH_JUMP * t_other;
    !on_plane
}

/// `v / |v|`, or `fallback` where `|v|` is 0. Dividing by the length (never multiplying by its
/// reciprocal) keeps tiny vectors finite; the shaders normalise the same way.
pub(super) fn unit_or(v: DVec3, fallback: DVec3) -> DVec3 {
    nonzero_unit(v).unwrap_or(fallback)
}

pub(super) fn nonzero_unit(v: DVec3) -> Option<DVec3> {
    let len = v.length();
    (len > 0.0 && len.is_finite()).then(|| v / len)
}

/// One world triangle, its vertex indices checked.
#[derive(Clone, Copy, Debug)]
struct Triangle {
    index: [u32; 3],
    p: [DVec3; 3],
}

impl Triangle {
    fn get(world: &WorldMesh, triangle: u32) -> Option<Triangle> {
        let index = *world.triangles.get(triangle as usize)?;
        let vertex = |k: usize| world.positions.get(index[k] as usize).copied();
        Some(Triangle {
            index,
            p: [vertex(0)?, vertex(1)?, vertex(2)?],
        })
    }

    /// Not normalised; points out of the front (counter-clockwise) side.
    fn geometric_normal(&self) -> DVec3 {
        (self.p[1] - self.p[0]).cross(self.p[2] - self.p[0])
    }

    fn is_front(&self, dir: DVec3) -> bool {
        self.geometric_normal().dot(dir) < 0.0
    }
}

/// A ray with what the watertight test precomputes: the axis the direction is largest along (`kz`)
/// and the shear that maps the direction onto it.
pub(super) struct Ray {
    origin: DVec3,
    dir: DVec3,
    inv_dir: DVec3,
    k: [usize; 3],
    shear: DVec3,
}

impl Ray {
    pub(super) fn new(origin: DVec3, dir: DVec3) -> Ray {
        let a = dir.abs();
        let kz = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        // Swapping keeps the triangles' winding, so the edge functions keep their signs.
        if dir[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        Ray {
            origin,
            dir,
            inv_dir: DVec3::ONE / dir,
            k: [kx, ky, kz],
            shear: DVec3::new(dir[kx] / dir[kz], dir[ky] / dir[kz], 1.0 / dir[kz]),
        }
    }

    /// The watertight ray-triangle test: `(t, barycentrics)` for a hit with `t` in
    /// [`t_min`, `t_max`]. Edges are inclusive: shared edges compute the same edge function with
    /// opposite sign, so a ray exactly on one is accepted by at least one of its triangles.
    fn hit_triangle(&self, p: &[DVec3; 3], t_min: f64, t_max: f64) -> Option<(f64, [f64; 3])> {
        let [kx, ky, kz] = self.k;
        let s = self.shear;
        let a = p[0] - self.origin;
        let b = p[1] - self.origin;
        let c = p[2] - self.origin;
        let (ax, ay) = (a[kx] - s.x * a[kz], a[ky] - s.y * a[kz]);
        let (bx, by) = (b[kx] - s.x * b[kz], b[ky] - s.y * b[kz]);
        let (cx, cy) = (c[kx] - s.x * c[kz], c[ky] - s.y * c[kz]);
        let u = cx * by - cy * bx;
        let v = ax * cy - ay * cx;
        let w = bx * ay - by * ax;
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let t = (u * s.z * a[kz] + v * s.z * b[kz] + w * s.z * c[kz]) / det;
        if !(t >= t_min && t <= t_max) {
            return None;
        }
        Some((t, [u / det, v / det, w / det]))
    }

    /// Slab test against a box, conservative: the far distance is widened by a few ulps so
    /// rounding never culls a box the triangle test would hit, and an undefined slab (0 * inf,
    /// origin on a face plane of a box the ray runs parallel to) is ignored.
    fn hits_box(&self, min: DVec3, max: DVec3, t_min: f64, t_max: f64) -> bool {
        const WIDEN: f64 = 1.0 + 4.0 * f64::EPSILON;
        let mut t0 = t_min;
        let mut t1 = t_max;
        for axis in 0..3 {
            let mut near = (min[axis] - self.origin[axis]) * self.inv_dir[axis];
            let mut far = (max[axis] - self.origin[axis]) * self.inv_dir[axis];
            if near > far {
                std::mem::swap(&mut near, &mut far);
            }
            far *= WIDEN;
            if near > t0 {
                t0 = near;
            }
            if far < t1 {
                t1 = far;
            }
            if t0 > t1 {
                return false;
            }
        }
        true
    }
}

/// The nearest hit along a primary ray.
#[derive(Clone, Copy, Debug)]
pub(super) struct Hit {
    pub(super) triangle: u32,
    pub(super) object: u32,
    pub(super) front: bool,
    pub(super) t: f64,
    pub(super) point: DVec3,
    pub(super) barycentrics: [f64; 3],
}

/// A bounding-volume hierarchy over the world triangles, split at the centroid median of the
/// longest axis: quick to build and good enough for test scenes.
pub(super) struct Bvh {
    nodes: Vec<Node>,
    /// Triangle indices, leaf by leaf.
    order: Vec<u32>,
}

#[derive(Clone, Copy, Debug)]
struct Node {
    min: DVec3,
    max: DVec3,
    /// A leaf: `order[start..start + count]`. An inner node (`count == 0`): children at the next
    /// index and at `right`.
    start: u32,
    count: u32,
    right: u32,
}

#[derive(Clone, Copy)]
struct Primitive {
    triangle: u32,
    min: DVec3,
    max: DVec3,
    centroid: DVec3,
}

const LEAF_SIZE: usize = 4;

impl Bvh {
    pub(super) fn build(world: &WorldMesh) -> Bvh {
        let mut primitives: Vec<Primitive> = (0..world.triangles.len())
            .filter_map(|i| {
                let triangle = u32::try_from(i).ok()?;
                let tri = Triangle::get(world, triangle)?;
                let min = tri.p[0].min(tri.p[1]).min(tri.p[2]);
                let max = tri.p[0].max(tri.p[1]).max(tri.p[2]);
                (min.is_finite() && max.is_finite()).then_some(Primitive {
                    triangle,
                    min,
                    max,
                    centroid: (min + max) * 0.5,
                })
            })
            .collect();
        let mut nodes = Vec::with_capacity(2 * primitives.len() / LEAF_SIZE + 1);
        if !primitives.is_empty() {
            build_node(&mut primitives, 0, &mut nodes);
        }
        Bvh {
            nodes,
            order: primitives.iter().map(|p| p.triangle).collect(),
        }
    }

    pub(super) fn intersect(
        &self,
        world: &WorldMesh,
        ray: &Ray,
        t_min: f64,
        t_max: f64,
    ) -> Option<Hit> {
        let mut best: Option<(u32, f64, [f64; 3], Triangle)> = None;
        let mut best_t = t_max;
        let mut stack = Vec::with_capacity(64);
        if !self.nodes.is_empty() {
            stack.push(0usize);
        }
        while let Some(i) = stack.pop() {
            let Some(node) = self.nodes.get(i) else {
                continue;
            };
            if !ray.hits_box(node.min, node.max, t_min, best_t) {
                continue;
            }
            if node.count == 0 {
                stack.push(node.right as usize);
                stack.push(i + 1);
                continue;
            }
            let start = node.start as usize;
            let leaf = self
                .order
                .get(start..start + node.count as usize)
                .unwrap_or(&[]);
            for &triangle in leaf {
                let Some(tri) = Triangle::get(world, triangle) else {
                    continue;
                };
                if let Some((t, b)) = ray.hit_triangle(&tri.p, t_min, best_t) {
                    // Strictly nearer only: of two triangles meeting at the hit (a shared edge),
                    // the first found keeps it, so the choice is deterministic.
                    if best.is_none() || t < best_t {
                        best_t = t;
                        best = Some((triangle, t, b, tri));
                    }
                }
            }
        }
        best.map(|(triangle, t, b, tri)| Hit {
            triangle,
            object: world.object.get(triangle as usize).copied().unwrap_or(0),
            front: tri.is_front(ray.dir),
            t,
            point: tri.p[0] * b[0] + tri.p[1] * b[1] + tri.p[2] * b[2],
            barycentrics: b,
        })
    }
}

/// Builds the subtree over `primitives` (which start at `offset` in the final order) and returns
/// its root's index. Median splits halve the count at every level, so the depth is log2 of the
/// triangle count whatever the geometry.
fn build_node(primitives: &mut [Primitive], offset: usize, nodes: &mut Vec<Node>) -> usize {
    let (min, max) = primitives.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(p.min), hi.max(p.max)),
    );
    let index = nodes.len();
    nodes.push(Node {
        min,
        max,
        start: offset as u32,
        count: primitives.len() as u32,
        right: 0,
    });
    if primitives.len() <= LEAF_SIZE {
        return index;
    }
    let (cmin, cmax) = primitives.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(p.centroid), hi.max(p.centroid)),
    );
    let extent = cmax - cmin;
    let axis = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    let mid = primitives.len() / 2;
    primitives.select_nth_unstable_by(mid, |a, b| a.centroid[axis].total_cmp(&b.centroid[axis]));
    let (left, right) = primitives.split_at_mut(mid);
    build_node(left, offset, nodes);
    let right_index = build_node(right, offset + mid, nodes);
    if let Some(node) = nodes.get_mut(index) {
        node.count = 0;
        node.right = right_index as u32;
    }
    index
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::test_rng::Rng;
    use crate::scene::fixtures::*;

    /// A square of half-size `half` centred at `center`, spanned by unit `u` and `v`, counter-
    /// clockwise (front) seen from `u x v`, with that as its vertex normal.
    fn quad(world: &mut WorldMesh, center: DVec3, u: DVec3, v: DVec3, half: f64, material: u32) {
        let n = u.cross(v).normalize();
        let base = world.positions.len() as u32;
        let object = world.object.iter().copied().max().map_or(0, |o| o + 1);
        for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            world.positions.push(center + (u * a + v * b) * half);
            world.normals.push(n);
        }
        for t in [[0, 1, 2], [0, 2, 3]] {
            world.triangles.push(t.map(|k| base + k));
            world.triangle_material.push(material);
            world.object.push(object);
        }
    }

    /// Built field by field: the real `WorldMesh` need not implement `Default`.
    fn empty_world() -> WorldMesh {
        WorldMesh {
            positions: Vec::new(),
            normals: Vec::new(),
            triangles: Vec::new(),
            triangle_material: Vec::new(),
            object: Vec::new(),
        }
    }

    fn facing_quad(half: f64) -> WorldMesh {
        let mut world = empty_world();
        quad(&mut world, DVec3::ZERO, DVec3::X, DVec3::Y, half, 0);
        world
    }

    #[track_caller]
    fn assert_close(a: DVec3, b: DVec3, tol: f64) {
        assert!((a - b).abs().max_element() <= tol, "{a} != {b}");
    }

    #[test]
    fn centre_pixel_ray_points_at_the_target_for_odd_sizes() {
        let cameras = [
            Camera {
                eye: DVec3::new(0.0, 1.0, 5.0),
                target: DVec3::ZERO,
                up: DVec3::Y,
                fov_y: 45.0,
                near: 0.1,
                far: 100.0,
            },
            Camera {
                eye: DVec3::new(3.0, -2.0, 7.5),
                target: DVec3::new(-1.0, 4.0, 0.5),
                up: DVec3::new(0.2, 0.1, 1.0),
                fov_y: 120.0,
                near: 0.1,
                far: 100.0,
            },
        ];
        for camera in &cameras {
            for (w, h) in [(1, 1), (33, 17), (161, 121)] {
                let (origin, dir) =
                    camera_ray(camera, w, h, f64::from(w) / 2.0, f64::from(h) / 2.0);
                let expected = (camera.target - camera.eye).normalize();
                assert_eq!(origin, camera.eye);
                assert_close(dir, expected, 1e-14);
                // The centre of the middle pixel is the image centre.
                let centre = f64::from(w / 2) + 0.5;
                assert_eq!(centre, f64::from(w) / 2.0);
            }
        }
    }

    #[test]
    fn camera_frame_orientation_and_field_of_view() {
        let camera = scene(40, 20, vec![]).camera;
        let basis = camera_basis(&camera);
        assert_close(basis.forward, DVec3::NEG_Z, 1e-15);
        assert_close(basis.right, DVec3::X, 1e-15);
        assert_close(basis.up, DVec3::Y, 1e-15);
        // Row 0 is the top: the middle of the top edge is fov_y / 2 above the axis.
        let (_, top) = camera_ray(&camera, 40, 20, 20.0, 0.0);
        assert!(top.y > 0.0);
        assert!((top.dot(basis.forward).acos().to_degrees() - 22.5).abs() < 1e-12);
        // Column 0 is the left, at the horizontal half-angle the aspect gives.
        let (_, left) = camera_ray(&camera, 40, 20, 0.0, 10.0);
        assert!(left.x < 0.0);
        let expected = (2.0 * 22.5f64.to_radians().tan()).atan();
        assert!((left.dot(basis.forward).acos() - expected).abs() < 1e-12);
    }

    #[test]
    fn degenerate_camera_gives_an_orthonormal_frame() {
        let mut camera = scene(8, 8, vec![]).camera;
        camera.up = DVec3::new(0.0, 0.0, 2.0);
        let b = camera_basis(&camera);
        for v in [b.forward, b.right, b.up] {
            assert!((v.length() - 1.0).abs() < 1e-12);
        }
        assert!(b.forward.dot(b.right).abs() < 1e-12 && b.forward.dot(b.up).abs() < 1e-12);
        camera.target = camera.eye;
        assert!(camera_basis(&camera).forward.is_finite());
    }

    #[test]
    fn facing_quad_centre_is_the_analytic_lambert_value() {
        let mut s = scene(33, 33, vec![lambert(0.8)]);
        s.lighting.ambient = DVec3::splat(0.5);
        s.materials[0].ambient = DVec3::splat(0.1);
        let mut light = point(DVec3::new(0.0, 0.0, 3.0));
        light.attenuation = DVec3::new(0.5, 0.25, 0.125);
        let world = facing_quad(10.0);
        // d = 3: 1 / (0.5 + 0.75 + 1.125), N.L = 1.
        let expected = DVec3::splat(0.1 * 0.5 + 0.8 / 2.375);
        for shading in [Shading::Pixel, Shading::Vertex] {
            let image = render(&s, &world, &[light.clone()], shading);
            if shading == Shading::Pixel {
                assert_close(image.radiance_at(16, 16).unwrap(), expected, 1e-12);
            }
            let info = image.info_at(16, 16).unwrap();
            let hit = info.hit.expect("centre pixel hits the quad");
            assert!(hit.front && !info.near_edge);
            assert!((hit.depth - 5.0).abs() < 1e-12);
        }
        // Lambert falls off away from the centre: check one more pixel against the formula.
        let image = render(&s, &world, &[light.clone()], Shading::Pixel);
        let (o, d) = camera_ray(&s.camera, 33, 33, 25.5, 10.5);
        let x = o + d * (-o.z / d.z);
        let to = light.position - x;
        let dist = to.length();
        let att = 1.0 / (0.5 + 0.25 * dist + 0.125 * dist * dist);
        let expected = DVec3::splat(0.05 + att * 0.8 * to.z / dist);
        assert_close(image.radiance_at(25, 10).unwrap(), expected, 1e-12);
    }

    #[test]
    fn misses_are_the_background_and_quad_borders_are_edges() {
        let s = scene(32, 32, vec![lambert(0.8)]);
        let world = facing_quad(1.0);
        let image = render(&s, &world, &[directional(DVec3::NEG_Z)], Shading::Pixel);
        assert_eq!(image.radiance_at(0, 0), Some(s.output.background));
        assert_eq!(image.info_at(0, 0).unwrap().hit, None);
        assert!(!image.info_at(0, 0).unwrap().near_edge);
        assert!(!image.info_at(16, 16).unwrap().near_edge);
        // Every hit pixel with a missing neighbour, and every miss with a hit neighbour, is an
        // edge; the quad's interior is not.
        let mut edges = 0;
        for y in 0..32 {
            for x in 0..32 {
                let info = image.info_at(x, y).unwrap();
                let mut differs = false;
                for (dx, dy) in NEIGHBOURS {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    if let Some(other) = (nx >= 0 && ny >= 0)
                        .then(|| image.info_at(nx as u32, ny as u32))
                        .flatten()
                    {
                        differs |= other.hit.is_some() != info.hit.is_some();
                    }
                }
                assert_eq!(info.near_edge, differs, "pixel {x}, {y}");
                edges += usize::from(info.near_edge);
            }
        }
        assert!(edges > 0);
        assert_eq!(image.to_frame().get(0, 0), s.output.background.as_vec3());
        assert_eq!(image.radiance_at(32, 0), None);
    }

    #[test]
    fn near_and_far_planes_clip() {
        let mut s = scene(9, 9, vec![lambert(0.8)]);
        let world = facing_quad(10.0);
        let lights = [directional(DVec3::NEG_Z)];
        // The quad is at depth 5.
        s.camera.far = 4.9;
        let image = render(&s, &world, &lights, Shading::Pixel);
        assert!(image.coverage.iter().all(|c| c.hit.is_none()));
        s.camera.far = 100.0;
        s.camera.near = 5.1;
        let image = render(&s, &world, &lights, Shading::Pixel);
        assert!(image.coverage.iter().all(|c| c.hit.is_none()));
        s.camera.near = 5.0;
        let image = render(&s, &world, &lights, Shading::Pixel);
        assert!(image.info_at(4, 4).unwrap().hit.is_some());
    }

    #[test]
    fn nearest_of_two_quads_wins_and_occlusion_is_an_edge() {
        let s = scene(32, 32, vec![lambert(0.8), lambert(0.4)]);
        let mut world = facing_quad(10.0);
        quad(
            &mut world,
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::X,
            DVec3::Y,
            0.5,
            1,
        );
        let image = render(&s, &world, &[directional(DVec3::NEG_Z)], Shading::Pixel);
        assert_close(image.radiance_at(16, 16).unwrap(), DVec3::splat(0.4), 1e-12);
        assert_close(image.radiance_at(1, 1).unwrap(), DVec3::splat(0.8), 1e-12);
        let centre = image.info_at(16, 16).unwrap().hit.unwrap();
        assert_eq!(centre.object, 1);
        assert!(image
            .coverage
            .iter()
            .any(|c| c.near_edge && c.hit.is_some_and(|h| h.object == 0)));
    }

    #[test]
    fn vertex_and_pixel_shading_agree_on_a_flat_lit_plane() {
        let mut s = scene(40, 30, vec![lambert(0.7)]);
        s.camera.eye = DVec3::new(1.0, 3.0, 4.0);
        s.materials[0].ambient = DVec3::splat(0.2);
        s.lighting.ambient = DVec3::splat(0.3);
        let mut world = empty_world();
        quad(&mut world, DVec3::ZERO, DVec3::X, DVec3::NEG_Z, 3.0, 0);
        let lights = [directional(DVec3::new(0.3, -1.0, -0.2))];
        let pixel = render(&s, &world, &lights, Shading::Pixel);
        let vertex = render(&s, &world, &lights, Shading::Vertex);
        assert_eq!(pixel.coverage, vertex.coverage);
        let mut hits = 0;
        for (i, c) in pixel.coverage.iter().enumerate() {
            if c.hit.is_some() {
                hits += 1;
                assert_close(pixel.radiance[i], vertex.radiance[i], 1e-12);
            }
        }
        assert!(hits > 100);
    }

    #[test]
    fn vertex_shading_clamps_before_interpolating() {
        let s = scene(9, 9, vec![lambert(1.0)]);
        let world = facing_quad(10.0);
        let mut light = directional(DVec3::NEG_Z);
        light.diffuse = DVec3::splat(3.0);
        let pixel = render(&s, &world, &[light.clone()], Shading::Pixel);
        let vertex = render(&s, &world, &[light], Shading::Vertex);
        assert_close(pixel.radiance_at(4, 4).unwrap(), DVec3::splat(3.0), 1e-12);
        assert_close(vertex.radiance_at(4, 4).unwrap(), DVec3::ONE, 1e-12);
    }

    #[test]
    fn back_faces_with_and_without_two_sided_lighting() {
        let mut front = lambert(0.8);
        front.ambient = DVec3::splat(0.25);
        front.back = Some(1);
        let back = Material {
            diffuse: DVec3::new(0.1, 0.5, 0.9),
            ..lambert(0.0)
        };
        let mut s = scene(9, 9, vec![front, back]);
        s.lighting.ambient = DVec3::splat(0.4);
        // Clockwise seen from the camera: its normal and front side face away, toward -z.
        let mut world = empty_world();
        quad(&mut world, DVec3::ZERO, DVec3::Y, DVec3::X, 10.0, 0);
        let lights = [directional(DVec3::NEG_Z)];

        for shading in [Shading::Pixel, Shading::Vertex] {
            // One-sided: the front material and the unflipped normal, so the light is behind.
            s.lighting.two_side = false;
            let image = render(&s, &world, &lights, shading);
            assert!(!image.info_at(4, 4).unwrap().hit.unwrap().front);
            assert_close(
                image.radiance_at(4, 4).unwrap(),
                DVec3::splat(0.25 * 0.4),
                1e-12,
            );

            // Two-sided: the back material, lit through the flipped normal.
            s.lighting.two_side = true;
            let image = render(&s, &world, &lights, shading);
            assert_close(
                image.radiance_at(4, 4).unwrap(),
                DVec3::new(0.1, 0.5, 0.9),
                1e-12,
            );

            // Two-sided without a back material: the front material, flipped.
            s.materials[0].back = None;
            let image = render(&s, &world, &lights, shading);
            assert_close(
                image.radiance_at(4, 4).unwrap(),
                DVec3::splat(0.1 + 0.8),
                1e-12,
            );
            s.materials[0].back = Some(1);
        }

        // Front faces ignore two_side and the back material.
        let world = facing_quad(10.0);
        let image = render(&s, &world, &[directional(DVec3::NEG_Z)], Shading::Pixel);
        assert!(image.info_at(4, 4).unwrap().hit.unwrap().front);
        assert_close(
            image.radiance_at(4, 4).unwrap(),
            DVec3::splat(0.1 + 0.8),
            1e-12,
        );
    }

    #[test]
    fn local_and_infinite_viewer() {
        let shiny = Material {
            ambient: DVec3::ZERO,
            diffuse: DVec3::ZERO,
            specular: DVec3::ONE,
            shininess: 30.0,
            ..Material::opengl_default("shiny")
        };
        let mut s = scene(41, 41, vec![shiny.clone()]);
        let world = facing_quad(10.0);
        let lights = [directional(DVec3::new(0.2, 0.1, -1.0))];
        let (px, py) = (35, 6);
        let (o, d) = camera_ray(&s.camera, 41, 41, f64::from(px) + 0.5, f64::from(py) + 0.5);
        let x = o + d * (-o.z / d.z);

        let infinite = render(&s, &world, &lights, Shading::Pixel);
        let expected = shade(&s.lighting, &shiny, &lights, x, DVec3::Z, DVec3::Z);
        assert_close(infinite.radiance_at(px, py).unwrap(), expected, 1e-12);

        s.lighting.local_viewer = true;
        let local = render(&s, &world, &lights, Shading::Pixel);
        let v = (s.camera.eye - x).normalize();
        let expected_local = shade(&s.lighting, &shiny, &lights, x, DVec3::Z, v);
        assert_close(local.radiance_at(px, py).unwrap(), expected_local, 1e-12);
        assert!((expected - expected_local).abs().max_element() > 1e-3);
    }

    #[test]
    fn zero_interpolated_normal_falls_back_to_the_geometric_normal() {
        let s = scene(9, 9, vec![lambert(0.8)]);
        let mut world = facing_quad(10.0);
        world.normals.iter_mut().for_each(|n| *n = DVec3::ZERO);
        let image = render(&s, &world, &[directional(DVec3::NEG_Z)], Shading::Pixel);
        assert_close(image.radiance_at(4, 4).unwrap(), DVec3::splat(0.8), 1e-12);
        // Vertex shading has no triangle at hand: a zero vertex normal gives ambient only (0).
        let image = render(&s, &world, &[directional(DVec3::NEG_Z)], Shading::Vertex);
        assert_eq!(image.radiance_at(4, 4).unwrap(), DVec3::ZERO);
    }

    #[test]
    fn malformed_world_does_not_panic() {
        let s = scene(8, 8, vec![]);
        let mut world = facing_quad(10.0);
        world.triangles.push([0, 1, 99]);
        world.triangle_material.clear();
        world.normals.truncate(1);
        world.object.clear();
        let image = render(&s, &world, &[directional(DVec3::NEG_Z)], Shading::Vertex);
        assert!(image.radiance.iter().all(|c| c.is_finite()));
        let image = render(&s, &empty_world(), &[], Shading::Pixel);
        assert!(image.coverage.iter().all(|c| c.hit.is_none()));
    }

    #[test]
    fn a_ray_through_shared_edges_and_vertices_never_falls_through() {
        // A fan of triangles around the origin: the centre ray goes through their shared vertex,
        // and rays along the shared edges (the axes) through pairs of edges.
        let mut world = empty_world();
        let k = 12;
        world.positions.push(DVec3::ZERO);
        world.normals.push(DVec3::Z);
        for i in 0..k {
            let a = std::f64::consts::TAU * f64::from(i) / f64::from(k);
            world
                .positions
                .push(DVec3::new(a.cos(), a.sin(), 0.0) * 3.0);
            world.normals.push(DVec3::Z);
            world.triangles.push([0, 1 + i, 1 + (i + 1) % k]);
            world.triangle_material.push(0);
            world.object.push(0);
        }
        let s = scene(101, 101, vec![lambert(0.8)]);
        let image = render(&s, &world, &[directional(DVec3::NEG_Z)], Shading::Pixel);
        for i in 30..71 {
            assert!(image.info_at(50, i).unwrap().hit.is_some());
            assert!(image.info_at(i, 50).unwrap().hit.is_some());
        }
    }

    #[test]
    fn bvh_matches_brute_force() {
        let mut rng = Rng::new(7);
        let mut world = empty_world();
        for i in 0..600u32 {
            let c = DVec3::new(
                rng.range(-5.0, 5.0),
                rng.range(-5.0, 5.0),
                rng.range(-5.0, 5.0),
            );
            for _ in 0..3 {
                world
                    .positions
                    .push(c + rng.direction() * rng.range(0.01, 1.5));
                world.normals.push(rng.direction());
            }
            world.triangles.push([3 * i, 3 * i + 1, 3 * i + 2]);
            world.triangle_material.push(0);
            world.object.push(i % 7);
        }
        let bvh = Bvh::build(&world);
        for _ in 0..2000 {
            let origin = rng.direction() * rng.range(0.0, 12.0);
            let ray = Ray::new(origin, rng.direction());
            let t_min = rng.range(0.0, 1.0);
            let fast = bvh.intersect(&world, &ray, t_min, 1e9);
            let slow = (0..world.triangles.len() as u32)
                .filter_map(|t| {
                    let tri = Triangle::get(&world, t)?;
                    ray.hit_triangle(&tri.p, t_min, 1e9).map(|(d, _)| (t, d))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match (fast, slow) {
                (None, None) => {}
                (Some(f), Some((_, d))) => assert_eq!(f.t, d),
                other => panic!("bvh and brute force disagree: {other:?}"),
            }
        }
    }

    /// A UV sphere of `slices * stacks * 2` triangles.
    fn sphere(world: &mut WorldMesh, center: DVec3, radius: f64, slices: u32, stacks: u32) {
        let base = world.positions.len() as u32;
        for j in 0..=stacks {
            let theta = std::f64::consts::PI * f64::from(j) / f64::from(stacks);
            for i in 0..=slices {
                let phi = std::f64::consts::TAU * f64::from(i) / f64::from(slices);
                let n = DVec3::new(
                    theta.sin() * phi.cos(),
                    theta.cos(),
                    theta.sin() * phi.sin(),
                );
                world.positions.push(center + n * radius);
                world.normals.push(n);
            }
        }
        let row = slices + 1;
        for j in 0..stacks {
            for i in 0..slices {
                let a = base + j * row + i;
                let (b, c, d) = (a + 1, a + row, a + row + 1);
                world.triangles.push([a, b, d]);
                world.triangles.push([a, d, c]);
                world.triangle_material.extend([0, 0]);
                world.object.extend([0, 0]);
            }
        }
    }

    #[test]
    fn large_mesh_renders_quickly_and_correctly() {
        let mut world = empty_world();
        sphere(&mut world, DVec3::ZERO, 1.5, 200, 128);
        assert!(world.triangles.len() >= 50_000);
        let s = scene(160, 120, vec![lambert(0.8)]);
        let lights = [directional(DVec3::NEG_Z)];
        let start = std::time::Instant::now();
        let image = render(&s, &world, &lights, Shading::Pixel);
        let elapsed = start.elapsed();
        eprintln!("160x120, {} triangles: {elapsed:?}", world.triangles.len());
        // The sphere faces the camera with the light behind the eye; its centre is nearly kd.
        let centre = image.radiance_at(80, 60).unwrap();
        assert!((centre.x - 0.8).abs() < 1e-3, "{centre}");
        let hit = image.info_at(80, 60).unwrap().hit.unwrap();
        assert!(hit.front);
        assert!((hit.depth - 3.5).abs() < 1e-3);
        assert_eq!(image.radiance_at(0, 0), Some(s.output.background));
        // Counter-clockwise fronts seen from outside: no back face is visible on a closed sphere.
        assert!(image.coverage.iter().flat_map(|c| c.hit).all(|h| h.front));
    }
}
