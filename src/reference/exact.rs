//! The exact, supersampled reference image: the "truth" that error-against-run-time reports
//! (SPEC section 5's `report`) measure every setting against.
//!
//! It differs from [`super::render()`] in what it takes as the surface and in how it samples:
//!
//! - **Exact spheres**: a [`Geometry::Sphere`] is intersected analytically, in object space (the
//!   ray carried there by the inverse of the object's linear part, so a non-uniform or negative
//!   scale makes an exact ellipsoid), with the exact normal carried back by the inverse-transpose
//!   and renormalised. The quadratic is solved in the robust form: the discriminant from the
//!   ray's perpendicular distance to the centre (no `b^2 - 4ac` cancellation for a far-away
//!   sphere) and the roots as `q` and `c / q` with `q = -(b + sign(b) sqrt(disc))` (no
//!   cancellation between `b` and the root). A sphere whose transform is singular (a zero scale
//!   flattens it; the inverse does not exist) or whose radius is not positive and finite keeps its
//!   tessellation instead, so it never vanishes. Planes and meshes stay triangles, through the
//!   same bounding-volume hierarchy as `render`: planes are flat and meshes are their own truth.
//! - **Pixel shading always** (SPEC section 3's pixel rule, whatever `render.shading` says): `N`
//!   is the exact normal on a sphere and the interpolated, renormalised normal on a triangle.
//!   Faces, two-sided lighting, the viewer and the near/far clipping are `render`'s (see the
//!   notes of [`mod@super::render`]): a sphere's front is its outward side, so a ray from outside
//!   meets the front first, and a ray from inside (or one whose entry is clipped by the near
//!   plane) meets the back. Without `local_viewer`, `V` is the camera's backward axis, the
//!   raster and hybrid modes' primary-surface rule.
//! - **Supersampling**: `n x n` rays per pixel through the centres of an `n x n` grid of equal
//!   strata (deterministic, no jitter), their radiance averaged with equal weights (a box filter
//!   over the pixel). Misses contribute `output.background`.
//!
//! The coverage of the result: [`PixelInfo::hit`](super::PixelInfo::hit) is the pixel-centre
//! ray's hit (for odd `n` the middle sample is exactly the centre; for even `n` one extra ray is
//! cast there), with `triangle` = [`EXACT_SPHERE_TRIANGLE`] on an exact sphere.
//! [`PixelInfo::near_edge`](super::PixelInfo::near_edge) is set where
//! `render` would set it (the centre hits of the eight neighbours differ in object, face or
//! hit/miss, or lie off this hit's plane, a sphere's tangent plane standing in for a triangle's),
//! and also where the pixel's own samples do not all agree in object, face and hit/miss: there
//! the box filter mixed two surfaces (or a surface and the background), which no single-sample
//! image can match.

use super::light::shade;
use super::render::{
    camera_basis, coverage, nonzero_unit, Bvh, CameraBasis, CentreHit, HitShader, Ray,
    ReferenceImage,
};
use crate::scene::tessellate::{build_world, WorldMesh};
use crate::scene::{Geometry, Material, Object, PosedLight, Scene, Shading};
use glam::{DMat3, DVec3};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;

/// Options of [`render_exact`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ExactOptions {
    /// `n`: each pixel averages `n x n` stratified rays. 0 is taken as 1; values above
    /// [`MAX_SAMPLES_PER_AXIS`] are lowered to it (beyond that the CPU time, not the image, grows).
    pub samples_per_axis: u32,
}

impl Default for ExactOptions {
    /// 4 x 4: an edge pixel's coverage to 1/16, well beyond the GPU's 8 samples.
    fn default() -> Self {
        ExactOptions {
            samples_per_axis: 4,
        }
    }
}

/// The largest `samples_per_axis` honoured: 64 x 64 = 4096 rays per pixel.
pub const MAX_SAMPLES_PER_AXIS: u32 = 64;

/// [`crate::reference::SurfaceHit::triangle`] of a hit on an exact sphere, which has no triangle.
pub const EXACT_SPHERE_TRIANGLE: u32 = u32::MAX;

/// The exact, supersampled reference image of `scene` lit by `lights` (posed at the frame's
/// time), at `scene.output`'s size. See the module notes for what "exact" means here.
///
/// Deterministic: rows are shared among threads, but every pixel is computed by the same
/// operations in the same order whatever the thread count.
pub fn render_exact(
    scene: &Scene,
    lights: &[PosedLight],
    options: &ExactOptions,
) -> ReferenceImage {
    let width = scene.output.width;
    let height = scene.output.height;
    let n = options.samples_per_axis.clamp(1, MAX_SAMPLES_PER_AXIS);
    let basis = camera_basis(&scene.camera);

    let (spheres, world) = split_exact_spheres(scene);
    let bvh = Bvh::build(&world);
    let fallback_material = Material::opengl_default("default");
    let tracer = Tracer {
        shader: HitShader {
            scene,
            world: &world,
            lights,
            shading: Shading::Pixel,
            basis: &basis,
            fallback_material: &fallback_material,
        },
        bvh: &bvh,
        spheres: &spheres,
        basis: &basis,
        width,
        height,
    };

    let rows = render_rows(&tracer, n);
    let count = width as usize * height as usize;
    let mut radiance = Vec::with_capacity(count);
    let mut centres = Vec::with_capacity(count);
    let mut mixed = Vec::with_capacity(count);
    for pixel in rows.into_iter().flatten() {
        radiance.push(pixel.radiance);
        centres.push(pixel.centre);
        mixed.push(pixel.mixed);
    }
    let mut coverage = coverage(&basis, width, height, &centres);
    for (info, mixed) in coverage.iter_mut().zip(mixed) {
        info.near_edge |= mixed;
    }
    ReferenceImage {
        width,
        height,
        radiance,
        coverage,
    }
}

/// The scene's exact spheres, and the triangle world of everything else. The spheres' objects
/// stay in the world's object list as empty meshes, so that `WorldMesh::object` keeps indexing
/// `scene.objects`.
pub(super) fn split_exact_spheres(scene: &Scene) -> (Vec<ExactSphere>, WorldMesh) {
    let mut spheres = Vec::new();
    let mut triangle_scene = Scene {
        objects: Vec::with_capacity(scene.objects.len()),
        ..scene.clone()
    };
    for (index, object) in scene.objects.iter().enumerate() {
        match ExactSphere::new(index, object) {
            Some(sphere) => {
                spheres.push(sphere);
                triangle_scene.objects.push(Object {
                    geometry: Geometry::Triangles(Arc::default()),
                    ..object.clone()
                });
            }
            None => triangle_scene.objects.push(object.clone()),
        }
    }
    (spheres, build_world(&triangle_scene))
}

/// One finished pixel.
struct Pixel {
    radiance: DVec3,
    centre: Option<CentreHit>,
    /// The samples disagree in object, face or hit/miss.
    mixed: bool,
}

/// All rows, top first, computed by up to `available_parallelism` threads that take the next
/// undone row in turn (rows differ a lot in cost, so a fixed split would leave threads idle).
fn render_rows(tracer: &Tracer<'_>, n: u32) -> Vec<Vec<Pixel>> {
    let height = tracer.height;
    let threads = std::thread::available_parallelism()
        .map_or(1, usize::from)
        .min(height.max(1) as usize);
    let next = AtomicU32::new(0);
    let work = || {
        let mut done = Vec::new();
        loop {
            let row = next.fetch_add(1, Ordering::Relaxed);
            if row >= height {
                return done;
            }
            let pixels: Vec<Pixel> = (0..tracer.width).map(|x| tracer.pixel(x, row, n)).collect();
            done.push((row, pixels));
        }
    };
    let mut finished: Vec<(u32, Vec<Pixel>)> = if threads <= 1 {
        work()
    } else {
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads).map(|_| scope.spawn(work)).collect();
            // A worker only panics on a bug; its rows are then missing and refilled below rather
            // than taking the caller down with it.
            handles
                .into_iter()
                .flat_map(|h| h.join().unwrap_or_default())
                .collect()
        })
    };
    finished.sort_by_key(|(row, _)| *row);
    let mut rows = Vec::with_capacity(height as usize);
    let mut finished = finished.into_iter().peekable();
    for row in 0..height {
        match finished.next_if(|(r, _)| *r == row) {
            Some((_, pixels)) => rows.push(pixels),
            None => rows.push((0..tracer.width).map(|x| tracer.pixel(x, row, n)).collect()),
        }
    }
    rows
}

/// Everything a sample needs.
struct Tracer<'a> {
    shader: HitShader<'a>,
    bvh: &'a Bvh,
    spheres: &'a [ExactSphere],
    basis: &'a CameraBasis,
    width: u32,
    height: u32,
}

/// The nearest surface along a sample ray.
enum Surface {
    Triangle(super::render::Hit),
    Sphere {
        sphere: usize,
        hit: SphereHit,
        point: DVec3,
    },
}

impl Tracer<'_> {
    fn pixel(&self, px: u32, py: u32, n: u32) -> Pixel {
        let mut sum = DVec3::ZERO;
        let mut first_key = None;
        let mut mixed = false;
        let mut centre = None;
        let middle = (n % 2 == 1).then_some(n / 2);
        for j in 0..n {
            // (j + 0.5) / n is exact at the middle stratum of an odd n (it is 0.5), so that sample
            // is the very pixel-centre ray of `render`.
            let sy = f64::from(py) + (f64::from(j) + 0.5) / f64::from(n);
            for i in 0..n {
                let sx = f64::from(px) + (f64::from(i) + 0.5) / f64::from(n);
                let (origin, dir) = self.basis.ray(self.width, self.height, sx, sy);
                let surface = self.trace(origin, dir);
                sum += self.radiance(surface.as_ref());
                let key = surface.as_ref().map(|s| self.key(s));
                match first_key {
                    None => first_key = Some(key),
                    Some(k) => mixed |= k != key,
                }
                if middle == Some(i) && middle == Some(j) {
                    centre = surface.as_ref().map(|s| self.centre_hit(s));
                }
            }
        }
        if middle.is_none() {
            let (origin, dir) = self.basis.ray(
                self.width,
                self.height,
                f64::from(px) + 0.5,
                f64::from(py) + 0.5,
            );
            centre = self.trace(origin, dir).map(|s| self.centre_hit(&s));
        }
        Pixel {
            radiance: sum / f64::from(n * n),
            centre,
            mixed,
        }
    }

    /// The nearest surface along the unit ray with view depth in [near, far], or `None`.
    fn trace(&self, origin: DVec3, dir: DVec3) -> Option<Surface> {
        // As in `render`: depth grows by dir . forward per unit of t, positive because fov_y < 180.
        let cos = dir.dot(self.basis.forward);
        if cos.is_nan() || cos <= 0.0 {
            return None;
        }
        let camera = &self.shader.scene.camera;
        let (t_min, t_max) = (camera.near / cos, camera.far / cos);
        let mut best = self
            .bvh
            .intersect(self.shader.world, &Ray::new(origin, dir), t_min, t_max)
            .map(Surface::Triangle);
        let mut best_t = match &best {
            Some(Surface::Triangle(hit)) => hit.t,
            _ => t_max,
        };
        for (index, sphere) in self.spheres.iter().enumerate() {
            if let Some(hit) = sphere.intersect(origin, dir, t_min, best_t) {
                // Strictly nearer only, as among triangles: a tie keeps what was found first.
                if best.is_none() || hit.t < best_t {
                    best_t = hit.t;
                    best = Some(Surface::Sphere {
                        sphere: index,
                        point: origin + dir * hit.t,
                        hit,
                    });
                }
            }
        }
        best
    }

    fn radiance(&self, surface: Option<&Surface>) -> DVec3 {
        match surface {
            None => self.shader.scene.output.background,
            Some(Surface::Triangle(hit)) => self.shader.shade(hit),
            Some(Surface::Sphere { sphere, hit, point }) => {
                let Some(sphere) = self.spheres.get(*sphere) else {
                    return self.shader.scene.output.background;
                };
                let (material, sign) = self.shader.face_material(sphere.material, hit.front);
                shade(
                    &self.shader.scene.lighting,
                    material,
                    self.shader.lights,
                    *point,
                    hit.normal * sign,
                    self.shader.viewer(*point),
                )
            }
        }
    }

    /// What the samples of a pixel are compared by: object and face.
    fn key(&self, surface: &Surface) -> (u32, bool) {
        match surface {
            Surface::Triangle(hit) => (hit.object, hit.front),
            Surface::Sphere { sphere, hit, .. } => (
                self.spheres.get(*sphere).map_or(u32::MAX, |s| s.object),
                hit.front,
            ),
        }
    }

    fn centre_hit(&self, surface: &Surface) -> CentreHit {
        match surface {
            Surface::Triangle(hit) => CentreHit::of_triangle(self.shader.world, hit),
            Surface::Sphere { sphere, hit, point } => CentreHit {
                triangle: EXACT_SPHERE_TRIANGLE,
                object: self.spheres.get(*sphere).map_or(u32::MAX, |s| s.object),
                front: hit.front,
                t: hit.t,
                point: *point,
                // The tangent plane stands in for a triangle's plane in the neighbour depth test.
                plane_normal: Some(hit.normal),
            },
        }
    }
}

/// A sphere object prepared for exact intersection: the world ray is taken to object space as
/// `inverse * (origin - world_center)`, where the sphere is centred at the origin with `radius`.
#[derive(Clone, Debug)]
pub(super) struct ExactSphere {
    /// Index into `Scene::objects`.
    pub(super) object: u32,
    /// Index into `Scene::materials` (as `build_world` gives the tessellation's triangles).
    pub(super) material: usize,
    /// The sphere's centre in world space. Subtracting it before the inverse (rather than applying
    /// a 4x4 inverse with its translation) keeps a scene far from the origin as exact as one at it.
    pub(super) world_center: DVec3,
    /// Inverse of the object's linear part (scale, then rotation).
    inverse: DMat3,
    /// `inverse^T`, which carries object-space normals to world space.
    normal_matrix: DMat3,
    radius: f64,
}

/// An exact sphere's hit along a world ray.
#[derive(Clone, Copy, Debug)]
pub(super) struct SphereHit {
    /// World ray length (for a unit direction, the distance).
    pub(super) t: f64,
    /// The ray met the outward side.
    pub(super) front: bool,
    /// Unit outward normal in world space.
    pub(super) normal: DVec3,
}

impl ExactSphere {
    /// `None` for anything but a sphere with a positive, finite radius and an invertible transform
    /// (those keep their tessellation).
    fn new(index: usize, object: &Object) -> Option<ExactSphere> {
        let Geometry::Sphere { center, radius, .. } = object.geometry else {
            return None;
        };
        let matrix = object.transform.matrix();
        let linear = DMat3::from_mat4(matrix);
        let det = linear.determinant();
        if !(radius > 0.0 && radius.is_finite() && det != 0.0 && det.is_finite()) {
            return None;
        }
        let inverse = linear.inverse();
        let world_center = matrix.transform_point3(center);
        (inverse.is_finite() && world_center.is_finite()).then(|| ExactSphere {
            object: u32::try_from(index).unwrap_or(u32::MAX),
            material: object.material.unwrap_or(0),
            world_center,
            inverse,
            normal_matrix: inverse.transpose(),
            radius,
        })
    }

    /// The nearest hit with `t` in [`t_min`, `t_max`] along the world ray `origin + t dir`.
    pub(super) fn intersect(
        &self,
        origin: DVec3,
        dir: DVec3,
        t_min: f64,
        t_max: f64,
    ) -> Option<SphereHit> {
        // In object space the ray is f + s u, u unit; world t = s / scale since the map is affine.
        let f = self.inverse * (origin - self.world_center);
        let d = self.inverse * dir;
        let scale = d.length();
        if !(scale > 0.0 && scale.is_finite()) {
            return None;
        }
        let u = d / scale;
        let b = f.dot(u);
        // r^2 - |f - (f.u) u|^2 rather than b^2 - (f.f - r^2): the same in exact arithmetic, but
        // without the cancellation of two large squares when the sphere is small or far away.
        let perpendicular = f - u * b;
        let r2 = self.radius * self.radius;
        let disc = r2 - perpendicular.length_squared();
        if disc.is_nan() || disc < 0.0 {
            return None;
        }
        let c = f.length_squared() - r2;
        let root = disc.sqrt();
        let q = if b >= 0.0 { -(b + root) } else { -(b - root) };
        let (s0, s1) = if q == 0.0 {
            // b = 0 and disc = 0: the origin on the sphere, the ray tangent to it.
            (0.0, 0.0)
        } else {
            let (a, b) = (c / q, q);
            (a.min(b), a.max(b))
        };
        // The entry root meets the outward side; the exit root (from inside, or with the entry
        // before t_min) the inward side.
        let (s, front) = [(s0, true), (s1, false)].into_iter().find(|&(s, _)| {
            let t = s / scale;
            t >= t_min && t <= t_max
        })?;
        let t = s / scale;
        // The object-space point relative to the centre is the sphere's gradient direction; the
        // inverse-transpose keeps it outward under any invertible transform, mirrors included.
        let normal = nonzero_unit(self.normal_matrix * (f + u * s))?;
        Some(SphereHit { t, front, normal })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::render;
    use crate::scene::fixtures::{directional, lambert, point};
    use crate::scene::mesh::TriangleMesh;
    use crate::scene::{Mode, Transform};

    /// The fixture scene, marked raytrace and vertex-shaded: the exact reference must ignore both.
    fn scene(width: u32, height: u32, materials: Vec<Material>) -> Scene {
        let mut s = crate::scene::fixtures::scene(width, height, materials);
        s.render.mode = Mode::Raytrace;
        s.render.shading = Shading::Vertex;
        s
    }

    fn sphere_object(center: DVec3, radius: f64, segments: u32, transform: Transform) -> Object {
        Object {
            geometry: Geometry::Sphere {
                center,
                radius,
                segments,
            },
            material: Some(0),
            transform,
        }
    }

    fn plane_object(center: DVec3, normal: DVec3, size: f64, material: usize) -> Object {
        Object {
            geometry: Geometry::Plane {
                center,
                normal,
                size: [size, size],
                segments: 1,
            },
            material: Some(material),
            transform: Transform::default(),
        }
    }

    fn one(n: u32) -> ExactOptions {
        ExactOptions {
            samples_per_axis: n,
        }
    }

    #[track_caller]
    fn assert_close(a: DVec3, b: DVec3, tol: f64) {
        assert!((a - b).abs().max_element() <= tol, "{a} != {b}");
    }

    #[test]
    fn sphere_centre_pixel_is_the_analytic_lambert_value() {
        let mut s = scene(33, 33, vec![lambert(0.8)]);
        s.materials[0].ambient = DVec3::splat(0.1);
        s.lighting.ambient = DVec3::splat(0.5);
        s.objects
            .push(sphere_object(DVec3::ZERO, 1.0, 8, Transform::default()));
        let mut light = point(DVec3::new(0.0, 0.0, 4.0));
        light.attenuation = DVec3::new(0.5, 0.25, 0.125);
        for n in [1, 3] {
            let image = render_exact(&s, &[light.clone()], &one(n));
            let info = image.info_at(16, 16).unwrap();
            let hit = info.hit.expect("centre hits the sphere");
            assert!(hit.front && !info.near_edge);
            assert_eq!(hit.triangle, EXACT_SPHERE_TRIANGLE);
            // The exact surface, not the 8-segment tessellation: depth 4 at the pole.
            assert!((hit.depth - 4.0).abs() < 1e-12, "{}", hit.depth);
            if n == 1 {
                // d = 3, N.L = 1: 1 / (0.5 + 0.75 + 1.125).
                let expected = DVec3::splat(0.1 * 0.5 + 0.8 / 2.375);
                assert_close(image.radiance_at(16, 16).unwrap(), expected, 1e-12);
            }
        }
        // Another pixel against the formula with the exact normal.
        let image = render_exact(&s, &[light.clone()], &one(1));
        let (o, d) = render::camera_ray(&s.camera, 33, 33, 20.5, 12.5);
        let b = o.dot(d);
        let t = -b - (b * b - (o.length_squared() - 1.0)).sqrt();
        let x = o + d * t;
        let to = light.position - x;
        let dist = to.length();
        let att = 1.0 / (0.5 + 0.25 * dist + 0.125 * dist * dist);
        let expected = DVec3::splat(0.05 + att * 0.8 * x.dot(to / dist).max(0.0));
        assert_close(image.radiance_at(20, 12).unwrap(), expected, 1e-12);
    }

    #[test]
    fn exact_sphere_matches_a_fine_tessellation_inside() {
        let mut s = scene(64, 48, vec![lambert(0.7)]);
        s.materials[0].specular = DVec3::splat(0.5);
        s.materials[0].shininess = 20.0;
        s.camera.eye = DVec3::new(0.5, 1.0, 4.0);
        s.objects.push(sphere_object(
            DVec3::new(0.1, -0.2, 0.0),
            1.2,
            512,
            Transform::default(),
        ));
        let lights = [
            point(DVec3::new(2.0, 3.0, 4.0)),
            directional(DVec3::new(-0.3, -1.0, -0.5)),
        ];
        let exact = render_exact(&s, &lights, &one(1));
        let world = build_world(&s);
        let tessellated = render::render(&s, &world, &lights, Shading::Pixel);
        let mut compared = 0;
        let mut worst = 0.0f64;
        for (i, (e, t)) in exact.coverage.iter().zip(&tessellated.coverage).enumerate() {
            if e.hit.is_some() && t.hit.is_some() && !e.near_edge && !t.near_edge {
                compared += 1;
                let diff = (exact.radiance[i] - tessellated.radiance[i])
                    .abs()
                    .max_element();
                worst = worst.max(diff);
                assert!(diff <= 1e-3, "pixel {i}: {diff}");
            }
        }
        eprintln!("exact vs 512 segments: {compared} pixels, max difference {worst:e}");
        assert!(compared > 500, "{compared}");
    }

    #[test]
    fn ellipsoid_normal_is_the_analytic_gradient() {
        // Scale (2, 1, 0.5), rotated, moved: x^T A x = 1 in object space. The world normal at a
        // world point p is the gradient of |S^-1 R^-1 (p - T)|^2, i.e. M^-T M^-1 (p - T).
        let transform = Transform {
            translate: DVec3::new(0.3, -0.2, 0.1),
            rotate: DVec3::new(10.0, 25.0, -15.0),
            scale: DVec3::new(2.0, 1.0, -0.5),
        };
        let object = sphere_object(DVec3::ZERO, 1.0, 16, transform.clone());
        let sphere = ExactSphere::new(0, &object).unwrap();
        let m = DMat3::from_mat4(transform.matrix());
        let mi = m.inverse();
        for (origin, target) in [
            (DVec3::new(0.0, 0.0, 6.0), DVec3::ZERO),
            (DVec3::new(5.0, 1.0, 2.0), DVec3::new(0.5, 0.0, 0.0)),
            (DVec3::new(-1.0, -4.0, 0.5), DVec3::new(0.3, -0.2, 0.1)),
        ] {
            let dir = (target - origin).normalize();
            let hit = sphere.intersect(origin, dir, 0.0, 1e9).unwrap();
            assert!(hit.front);
            let p = origin + dir * hit.t;
            let local = mi * (p - transform.translate);
            assert!((local.length() - 1.0).abs() < 1e-12, "on the surface");
            let gradient = (mi.transpose() * local).normalize();
            assert_close(hit.normal, gradient, 1e-12);
            assert!(hit.normal.dot(dir) < 0.0, "outward faces the ray");
            // From inside the exit is the back face, normal still outward.
            let inside = sphere
                .intersect(transform.translate, dir, 0.0, 1e9)
                .unwrap();
            assert!(!inside.front && inside.normal.dot(dir) > 0.0);
        }
    }

    #[test]
    fn one_sample_equals_render_on_planes() {
        let mut s = scene(40, 30, vec![lambert(0.7), lambert(0.3)]);
        s.camera.eye = DVec3::new(1.0, 3.0, 4.0);
        s.materials[0].specular = DVec3::splat(0.4);
        s.materials[0].shininess = 12.0;
        s.materials[0].back = Some(1);
        s.lighting.two_side = true;
        s.lighting.ambient = DVec3::splat(0.2);
        s.objects.push(plane_object(DVec3::ZERO, DVec3::Y, 3.0, 0));
        s.objects.push(plane_object(
            DVec3::new(0.5, 0.5, 0.0),
            // Faces away from the eye: its back is seen.
            DVec3::new(-1.0, -0.3, -0.2).normalize(),
            1.0,
            0,
        ));
        let lights = [
            point(DVec3::new(0.5, 2.0, 1.0)),
            directional(DVec3::new(0.3, -1.0, -0.2)),
        ];
        let world = build_world(&s);
        let expected = render::render(&s, &world, &lights, Shading::Pixel);
        let exact = render_exact(&s, &lights, &one(1));
        assert_eq!(exact, expected);
        assert!(exact.coverage.iter().filter(|c| c.hit.is_some()).count() > 100);
        assert!(exact.coverage.iter().flat_map(|c| c.hit).any(|h| !h.front));
    }

    #[test]
    fn supersampled_edge_lies_between_its_sides() {
        let mut s = scene(32, 32, vec![lambert(0.8)]);
        s.output.background = DVec3::ZERO;
        s.objects
            .push(sphere_object(DVec3::ZERO, 1.0, 8, Transform::default()));
        let lights = [directional(DVec3::NEG_Z)];
        let image = render_exact(&s, &lights, &one(4));
        let mut partial = 0;
        for (i, info) in image.coverage.iter().enumerate() {
            let c = image.radiance[i];
            assert!(c.x >= 0.0 && c.x <= 0.8 + 1e-12);
            if info.near_edge {
                assert!(c.x < 0.8);
            }
            partial += usize::from(c.x > 1e-3 && c.x < 0.2 && info.near_edge);
        }
        assert!(partial > 0, "some silhouette pixel is a blend");
        // A pixel straddling the silhouette: the limb's own radiance is near 0 (N.L = 0 at the
        // limb), so test against a plane edge instead, where both sides are flat colours.
        let mut s = scene(31, 31, vec![lambert(0.8)]);
        s.output.background = DVec3::ZERO;
        // A quad whose left edge runs through the middle of column 15 (x = 0 at depth 5).
        s.objects.push(Object {
            geometry: Geometry::Triangles(Arc::new(TriangleMesh {
                positions: vec![
                    DVec3::new(0.0, -5.0, 0.0),
                    DVec3::new(5.0, -5.0, 0.0),
                    DVec3::new(5.0, 5.0, 0.0),
                    DVec3::new(0.0, 5.0, 0.0),
                ],
                normals: vec![DVec3::Z; 4],
                triangles: vec![[0, 1, 2], [0, 2, 3]],
                materials: Vec::new(),
            })),
            material: Some(0),
            transform: Transform::default(),
        });
        let image = render_exact(&s, &lights, &one(4));
        let edge = image.radiance_at(15, 15).unwrap();
        assert_close(edge, DVec3::splat(0.4), 1e-12);
        assert!(image.info_at(15, 15).unwrap().near_edge);
        assert_close(image.radiance_at(20, 15).unwrap(), DVec3::splat(0.8), 1e-12);
        assert_close(image.radiance_at(10, 15).unwrap(), DVec3::ZERO, 1e-12);
    }

    #[test]
    fn far_from_the_origin_is_the_same_image() {
        let build = |offset: DVec3| {
            let mut s = scene(48, 36, vec![lambert(0.7)]);
            s.materials[0].specular = DVec3::splat(0.6);
            s.materials[0].shininess = 40.0;
            s.lighting.local_viewer = true;
            s.camera.eye = DVec3::new(0.5, 1.0, 6.0) + offset;
            s.camera.target = offset;
            s.objects.push(sphere_object(
                DVec3::new(0.2, 0.0, 0.0),
                0.8,
                64,
                Transform {
                    translate: offset,
                    rotate: DVec3::new(0.0, 30.0, 0.0),
                    scale: DVec3::new(1.5, 1.0, 0.75),
                },
            ));
            s.objects.push(sphere_object(
                offset + DVec3::new(-1.5, 0.5, -1.0),
                0.5,
                64,
                Transform::default(),
            ));
            (s, [point(DVec3::new(2.0, 3.0, 4.0) + offset)])
        };
        let (s0, l0) = build(DVec3::ZERO);
        let (s1, l1) = build(DVec3::new(1e5, -1e5, 1e5));
        let a = render_exact(&s0, &l0, &one(2));
        let b = render_exact(&s1, &l1, &one(2));
        let mut hits = 0;
        let mut worst = 0.0f64;
        for (i, (ca, cb)) in a.coverage.iter().zip(&b.coverage).enumerate() {
            assert_eq!(ca.hit.is_some(), cb.hit.is_some());
            hits += usize::from(ca.hit.is_some());
            let (x, y) = (a.radiance[i], b.radiance[i]);
            let scale = x.abs().max_element().max(1e-3);
            let relative = (x - y).abs().max_element() / scale;
            worst = worst.max(relative);
            assert!(relative <= 1e-9, "pixel {i}: {x} vs {y}");
        }
        eprintln!("offset 1e5: {hits} hit pixels, max relative difference {worst:e}");
        assert!(hits > 100, "{hits}");
    }

    #[test]
    fn eye_inside_sees_the_back_face_and_singular_spheres_fall_back() {
        let mut s = scene(9, 9, vec![lambert(0.8), lambert(0.2)]);
        s.materials[0].back = Some(1);
        s.lighting.two_side = true;
        s.objects.push(sphere_object(
            DVec3::new(0.0, 0.0, 5.0),
            2.0,
            16,
            Transform::default(),
        ));
        // The light behind the eye, shining along the view: the far wall's inward normal faces it.
        let lights = [directional(DVec3::NEG_Z)];
        let image = render_exact(&s, &lights, &one(1));
        let hit = image.info_at(4, 4).unwrap().hit.unwrap();
        assert!(!hit.front);
        assert!((hit.depth - 2.0).abs() < 1e-12);
        assert_close(image.radiance_at(4, 4).unwrap(), DVec3::splat(0.2), 1e-12);

        // A zero scale has no inverse: the flattened tessellation is drawn instead, no NaN.
        let mut s = scene(9, 9, vec![lambert(0.8)]);
        s.objects.push(sphere_object(
            DVec3::ZERO,
            1.0,
            16,
            Transform {
                scale: DVec3::new(1.0, 1.0, 0.0),
                ..Transform::default()
            },
        ));
        let image = render_exact(&s, &lights, &one(3));
        assert!(image.radiance.iter().all(|c| c.is_finite()));
        let hit = image.info_at(4, 4).unwrap().hit.unwrap();
        assert_ne!(hit.triangle, EXACT_SPHERE_TRIANGLE);
        // Zero samples is one; an empty image is empty.
        assert_eq!(
            render_exact(&s, &lights, &one(0)),
            render_exact(&s, &lights, &one(1))
        );
        s.output.width = 0;
        assert!(render_exact(&s, &lights, &one(2)).radiance.is_empty());
    }

    #[test]
    fn many_spheres_and_triangles_render_quickly() {
        let mut s = scene(160, 120, vec![lambert(0.7), lambert(0.4)]);
        s.camera.eye = DVec3::new(0.0, 4.0, 9.0);
        s.objects
            .push(plane_object(DVec3::new(0.0, -1.0, 0.0), DVec3::Y, 20.0, 1));
        for i in 0..24 {
            let (x, z) = (f64::from(i % 6) - 2.5, f64::from(i / 6) - 1.5);
            s.objects.push(sphere_object(
                DVec3::new(x * 1.2, -0.5, z * 1.2),
                0.45,
                64,
                Transform::default(),
            ));
        }
        // A few thousand triangles: one tessellated sphere mesh as a plain triangle object.
        let mesh = crate::scene::tessellate::sphere(DVec3::new(0.0, 1.5, -2.0), 1.0, 64);
        assert!(mesh.triangles.len() > 3000);
        s.objects.push(Object {
            geometry: Geometry::Triangles(Arc::new(mesh)),
            material: Some(0),
            transform: Transform::default(),
        });
        let lights = [point(DVec3::new(3.0, 5.0, 4.0))];
        let start = std::time::Instant::now();
        let image = render_exact(&s, &lights, &one(4));
        let elapsed = start.elapsed();
        eprintln!("exact 160x120 at 4x4, 24 spheres + mesh: {elapsed:?}");
        assert!(image.radiance.iter().all(|c| c.is_finite()));
        // Determinism: the same image again, whatever the threads did (one sample, to keep the
        // debug-build test quick).
        assert_eq!(
            render_exact(&s, &lights, &one(1)),
            render_exact(&s, &lights, &one(1))
        );
        let spheres = image
            .coverage
            .iter()
            .flat_map(|c| c.hit)
            .filter(|h| h.triangle == EXACT_SPHERE_TRIANGLE)
            .count();
        assert!(spheres > 1000, "{spheres}");
    }
}
