//! The reference ray tracer: the seed's `Trace` (SPEC section 3's traced rays) in double
//! precision, over the scene's exact spheres and its triangles, for `raytrace` mode's oracle.
//!
//! This file and `shaders/include/trace.glsl` (with `fresnel.glsl`) are the two statements of the
//! traced semantics; tests hold them to each other. Every choice the SPEC leaves open is made here
//! and the shader makes the same one:
//!
//! - **Coordinates** are camera-relative (world minus the eye), as on the GPU, so the spawn offset
//!   below means the same distance on both sides and a scene far from the origin traces as one at
//!   it. The public entry points take and give world coordinates.
//! - **Surfaces**: exact spheres (any invertible transform: an ellipsoid; a singular one keeps its
//!   tessellation, as [`super::render_exact`]), every other object as its world triangles
//!   (planes as their flat triangles) through a watertight test. A hit has a geometric normal
//!   (triangles: `(p1 - p0) x (p2 - p0)`, their counter-clockwise front; spheres: outward) and a
//!   shading normal (triangles: the barycentric vertex normals renormalised, the geometric normal
//!   where that is zero; spheres: outward). Rays find hits with `0 < t < t_max`; an image's
//!   primary rays are clipped by the camera's near and far planes as the raster pass's clip
//!   volume (`near < depth < far` along the forward axis: `t` from `near / cos` to `far / cos`),
//!   so raytrace and hybrid mode cut the scene at the same planes; secondary and shadow rays are
//!   not.
//! - **Faces and lighting**: the ray meets the front where `g . dir < 0`. The local colour is SPEC
//!   3's with `V = -dir`, the raster pass's two-sided rule (with `two_side`, a back face takes the
//!   back material and the negated shading normal; without, the front material and the unflipped
//!   normal). The traced terms come from the same material.
//! - **Shadows** (`render.shadows`): for each light whose term is non-zero and lies on the lit side
//!   (`N . L > 0`, where the diffuse and specular terms live), a shadow ray from the offset point
//!   toward the light (directional: `-direction`, unbounded; point and spot: up to the light, less
//!   [`SPAWN_OFFSET`] of the light's largest camera-relative coordinate, the spawn offset at the
//!   far end, so a light placed on a surface is not shadowed by that surface); if
//!   it hits anything, that light keeps only its ambient term. A light at the point itself casts
//!   none.
//! - **Scattering** ([`scatter`]): the normal the ray meets is the shading normal turned to the
//!   ray's side of the surface (the geometric one where the shading normal faces away from the
//!   ray); `cos_i = -N . dir`, reflected `R = dir + 2 cos_i N`. `kr` is `reflectance` where given,
//!   else Fresnel from `ior` and `kappa` (`n = 1`, `kappa = 0` where not given) where either is
//!   given, else 0. A transparent material refracts with the relative index `n` entering (a front
//!   face) and `1 / n` leaving (a back face), Snell's law for the direction, and
//!   `kt = (1 - F) * transmittance`; past the critical angle (total internal reflection) there is
//!   no refracted ray and its weight goes to the reflection (`kr + kt`, which is 1 under Fresnel).
//!   Schlick takes `cos_t` (the larger angle) where the ray goes into a less dense medium
//!   (`n2 / n1 < 1`) of a transparent material, `cos_i` otherwise; exact is [`fresnel::exact`]
//!   per channel with `n + i kappa` (its inverse leaving).
//! - **Depth and weight**: the primary ray has depth 0 and weight 1; a child has depth + 1 and its
//!   parent's weight times `kr` or `kt`. A child whose weight's largest channel is 0 or below
//!   `render.min_weight` is dropped (adds nothing); one deeper than `render.max_depth` returns the
//!   background without being cast (the seed's `IF (d > dmax) RETURN La`); a ray that hits nothing
//!   returns `output.background`.
//! - **Spawning** ([`offset_ray_origin`]): a new ray starts at the hit point pushed along the
//!   geometric normal, to the side it leaves toward, by [`SPAWN_OFFSET`] of the point's largest
//!   camera-relative coordinate: no fixed epsilon, so scaling a scene scales the offset with it.
//! - **Pixels**: the primary rays of [`super::CameraBasis::ray`] through the pixel centre moved by
//!   each of [`sample_offsets`] for `output.samples`, their radiance averaged with equal weights.

use super::exact::{split_exact_spheres, ExactSphere};
use super::fresnel;
use super::light::light_contribution;
use super::render::{camera_basis, nonzero_unit, Bvh, CameraBasis, Ray};
use crate::frame::Frame;
use crate::scene::tessellate::WorldMesh;
use crate::scene::{animation, Fresnel, LightKind, LightModel, Material, PosedLight, Scene};
use glam::DVec3;
use rayon::prelude::*;

/// How far [`offset_ray_origin`] moves a spawn point off its surface, as a fraction of the
/// point's largest camera-relative coordinate: 2^-16, 128 ulps of that coordinate in `f32`. The
/// GPU's hit point carries a rounding error of a few ulps of it, and the offset must exceed that
/// with room for the re-intersection's own error; at 1.5e-5 relative it is still far below what
/// an image shows. The same constant as trace.glsl's, so both trace the same geometry.
pub const SPAWN_OFFSET: f64 = 1.0 / 65536.0;

/// The spawn point for a ray leaving the surface at `p` (camera-relative, geometric normal `g`)
/// along `dir`: `p` pushed along `g` to the side `dir` goes by [`SPAWN_OFFSET`] times `p`'s
/// largest coordinate (after Wächter and Binder, Ray Tracing Gems ch. 6, whose per-component
/// integer offset this bounds by one distance for all three components).
pub fn offset_ray_origin(p: DVec3, g: DVec3, dir: DVec3) -> DVec3 {
    let d = p.abs().max_element() * SPAWN_OFFSET;
    p + g * if g.dot(dir) < 0.0 { -d } else { d }
}

/// The sub-pixel offsets (from the pixel centre, in pixels) of the primary rays of a pixel for
/// `samples` samples: Vulkan's standard sample positions for that count, the pixel centre alone
/// for 1 (and for counts the standard does not list).
pub fn sample_offsets(samples: u32) -> Vec<(f64, f64)> {
    let standard: &[(f64, f64)] = match samples {
        2 => &[(0.75, 0.75), (0.25, 0.25)],
        4 => &[
            (0.375, 0.125),
            (0.875, 0.375),
            (0.125, 0.625),
            (0.625, 0.875),
        ],
        8 => &[
            (0.5625, 0.3125),
            (0.4375, 0.6875),
            (0.8125, 0.5625),
            (0.3125, 0.1875),
            (0.1875, 0.8125),
            (0.0625, 0.4375),
            (0.6875, 0.9375),
            (0.9375, 0.0625),
        ],
        _ => &[(0.5, 0.5)],
    };
    standard.iter().map(|&(x, y)| (x - 0.5, y - 0.5)).collect()
}

/// Rays cast, by kind (bench's `rays`): primary (one per sample), secondary (reflected and
/// refracted rays cast; those dropped or past `max_depth` are not cast) and shadow.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RayCounts {
    /// Camera rays, one per sample.
    pub primary: u64,
    /// Reflected and refracted rays cast.
    pub secondary: u64,
    /// Rays cast towards lights to test for shadow.
    pub shadow: u64,
}

/// What a ray is for: [`RayCounts`]'s three kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RayKind {
    /// A camera ray through a pixel sample.
    Primary,
    /// A reflected or refracted ray.
    Secondary,
    /// A ray towards a light, to test whether the point it leaves is in shadow.
    Shadow,
}

/// One ray the tracer cast, camera-relative, with what it found: the ray tree a peer tracer
/// (tests/benches/embree.c) traces again for a comparison on the same rays.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CastRay {
    /// What the ray is for.
    pub kind: RayKind,
    /// 0 for primary rays; a shadow ray has the depth of the ray whose hit it leaves.
    pub depth: u32,
    /// Hits count with `t_min < t` (a primary ray's near plane; the smallest positive `f64` for
    /// the others).
    pub t_min: f64,
    /// Start of the ray, camera-relative.
    pub origin: DVec3,
    /// Unit length.
    pub dir: DVec3,
    /// Hits count with `0 < t < t_max`.
    pub t_max: f64,
    /// The nearest hit's `t` (closest-hit rays) or any hit's (shadow rays).
    pub hit_t: Option<f64>,
}

/// Where the tracer reports each ray it casts: [`RayCounts`] counts them, a `Vec` keeps them.
pub trait RaySink {
    /// Called once for every ray cast, in the order the tracer casts them.
    fn cast(&mut self, ray: CastRay);
    /// Called before each pixel's rays.
    fn begin_pixel(&mut self) {}
    /// Whether the tracer should cast no more reflected or refracted rays for this pixel
    /// ([`RayBudget`]).
    fn exhausted(&self) -> bool {
        false
    }
}

/// The most rays [`RayTracer::image_within_budget`] casts for one pixel. A ray tree through
/// transparent materials doubles with each level where nothing prunes it (`min_weight` 0, as
/// `lampa report`'s truth traces): 2^(max_depth + 1) rays, which at `max_depth` 64 never ends.
/// 2^20 is a tree of depth 19, seconds of f64 tracing per pixel.
pub const RAYS_PER_PIXEL_BUDGET: u64 = 1 << 20;

/// A [`RaySink`] that counts rays by kind and stops a pixel's ray tree once it has cast
/// [`RAYS_PER_PIXEL_BUDGET`] rays, noting that it did.
#[derive(Clone, Copy, Debug, Default)]
pub struct RayBudget {
    /// The rays cast, by kind.
    pub counts: RayCounts,
    pixel: u64,
    /// Whether some pixel's tree was stopped.
    pub exceeded: bool,
}

impl RaySink for RayBudget {
    fn cast(&mut self, ray: CastRay) {
        self.counts.cast(ray);
        self.pixel += 1;
        if self.pixel >= RAYS_PER_PIXEL_BUDGET {
            self.exceeded = true;
        }
    }

    fn begin_pixel(&mut self) {
        self.pixel = 0;
    }

    fn exhausted(&self) -> bool {
        self.pixel >= RAYS_PER_PIXEL_BUDGET
    }
}

impl RaySink for RayCounts {
    fn cast(&mut self, ray: CastRay) {
        match ray.kind {
            RayKind::Primary => self.primary += 1,
            RayKind::Secondary => self.secondary += 1,
            RayKind::Shadow => self.shadow += 1,
        }
    }
}

impl RaySink for Vec<CastRay> {
    fn cast(&mut self, ray: CastRay) {
        self.push(ray);
    }
}

impl RayCounts {
    fn add(self, o: RayCounts) -> RayCounts {
        RayCounts {
            primary: self.primary + o.primary,
            secondary: self.secondary + o.secondary,
            shadow: self.shadow + o.shadow,
        }
    }
}

/// Options of [`trace_image`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TraceOptions {
    /// Samples per pixel; `None`: `output.samples`.
    pub samples: Option<u32>,
}

/// A traced image in `f64`, with the rays it took.
#[derive(Clone, Debug, PartialEq)]
pub struct TracedImage {
    /// Pixels per row.
    pub width: u32,
    /// Rows of pixels.
    pub height: u32,
    /// Linear radiance, row-major, top row first.
    pub radiance: Vec<DVec3>,
    /// The rays the image took, by kind.
    pub rays: RayCounts,
}

impl TracedImage {
    /// The image in `f32`, for the encoders and comparisons the GPU's frames go through.
    pub fn to_frame(&self) -> Frame {
        Frame::from_pixels(
            self.width,
            self.height,
            self.radiance.iter().map(|c| c.as_vec3()).collect(),
        )
    }
}

/// The `raytrace`-mode reference image of `scene` at time `t`, at `scene.output`'s size.
pub fn trace_image(scene: &Scene, t: f64, options: &TraceOptions) -> Frame {
    RayTracer::new(scene, t).image(options).to_frame()
}

/// The `hybrid`-mode reference image: [`RayTracer::new_hybrid`]'s.
pub fn hybrid_image(scene: &Scene, t: f64, options: &TraceOptions) -> Frame {
    RayTracer::new_hybrid(scene, t).image(options).to_frame()
}

/// What the primary surface's local colour is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Primary {
    /// Raytrace: as every hit, `V = -dir`.
    Traced,
    /// Hybrid, pixel shading: the raster pass's viewer (the camera's backward axis unless
    /// `local_viewer`), with shadow rays.
    RasterPixel,
    /// Hybrid, vertex shading: OpenGL's Gouraud colour (SPEC 3: the light model at the triangle's
    /// vertices, clamped, interpolated), unshadowed: it has no per-light terms to shadow.
    RasterVertex,
}

/// What a surface hit gives a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TraceHit {
    /// Distance along the unit direction.
    pub t: f64,
    /// World coordinates.
    pub position: DVec3,
    /// Unit, not turned to the ray (see the module notes).
    pub geometric_normal: DVec3,
    /// Unit, not turned to the ray.
    pub shading_normal: DVec3,
    /// Index into `Scene::materials` of the front material (out of range: the OpenGL default).
    pub material: usize,
    /// Which surface was hit.
    pub primitive: Primitive,
}

/// Which surface a hit is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Primitive {
    /// Index into the world triangles of the scene's non-sphere objects.
    Triangle(u32),
    /// An exact sphere: its index in `Scene::objects`.
    Sphere(u32),
}

/// What one hit passes on (SPEC 3): the factors and directions of the reflected and refracted
/// rays. See [`scatter`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scatter {
    /// Factor of the reflected radiance, per channel (the mirror's kr or Fresnel's).
    pub kr: DVec3,
    /// Unit direction of the reflected ray.
    pub reflected: DVec3,
    /// Factor of the refracted radiance, per channel (zero where there is none).
    pub kt: DVec3,
    /// `None` where the material is opaque or the ray is totally internally reflected.
    pub refracted: Option<DVec3>,
}

/// The reflected and refracted rays of a ray along `dir` meeting `material`, where `n` is the unit
/// normal turned to face the ray (`n . dir < 0`) and `front` whether the ray met the front face.
/// See the module notes for the rules.
pub fn scatter(material: &Material, dir: DVec3, n: DVec3, front: bool) -> Scatter {
    let cos_i = (-n.dot(dir)).clamp(0.0, 1.0);
    let reflected = nonzero_unit(dir + n * (2.0 * cos_i)).unwrap_or(DVec3::ZERO);
    let transparent = material.transparent;
    let leaving = transparent && !front;
    let ior = material.ior.unwrap_or(DVec3::ONE);
    let kappa = material.kappa.unwrap_or(DVec3::ZERO);
    let eta = if leaving { 1.0 / ior.x } else { ior.x };
    // cos_t^2 = 1 - (1 - cos_i^2) / eta^2, in the form that does not cancel near eta = 1 at
    // grazing incidence (the shader's f32 needs it; the same form here).
    let cos2_t = ((eta - 1.0) * (eta + 1.0) + cos_i * cos_i) / (eta * eta);
    let tir = transparent && cos2_t < 0.0;
    let cos_t = cos2_t.max(0.0).sqrt();

    let f = if let Some(r) = material.reflectance {
        r
    } else if material.ior.is_some() || material.kappa.is_some() {
        match material.fresnel {
            Fresnel::Exact => fresnel::exact3(cos_i, ior, kappa, leaving),
            Fresnel::Schlick if tir => DVec3::ONE,
            Fresnel::Schlick => {
                let c = if transparent && eta < 1.0 {
                    cos_t
                } else {
                    cos_i
                };
                fresnel::schlick(fresnel::f0(ior, kappa), c)
            }
        }
    } else {
        DVec3::ZERO
    };
    let mut kr = f;
    let mut kt = DVec3::ZERO;
    let mut refracted = None;
    if transparent {
        kt = (DVec3::ONE - f) * material.transmittance;
        if tir {
            kr += kt;
            kt = DVec3::ZERO;
        } else {
            refracted =
                Some(nonzero_unit(dir / eta + n * (cos_i / eta - cos_t)).unwrap_or(DVec3::ZERO));
        }
    }
    Scatter {
        kr,
        reflected,
        kt,
        refracted,
    }
}

/// A hit in camera-relative coordinates.
#[derive(Clone, Copy, Debug)]
struct Hit {
    t: f64,
    position: DVec3,
    geometric: DVec3,
    shading: DVec3,
    material: usize,
    primitive: Primitive,
}

/// A scene prepared for tracing at one instant: camera-relative triangles in a BVH, exact
/// spheres, posed lights.
pub struct RayTracer {
    eye: DVec3,
    basis: CameraBasis,
    /// The camera's near and far planes' distances along `basis.forward`.
    clip: (f64, f64),
    width: u32,
    height: u32,
    samples: u32,
    background: DVec3,
    max_depth: u32,
    min_weight: f64,
    shadows: bool,
    lighting: LightModel,
    materials: Vec<Material>,
    fallback_material: Material,
    /// Camera-relative positions.
    lights: Vec<PosedLight>,
    /// Camera-relative positions.
    world: WorldMesh,
    bvh: Bvh,
    /// Camera-relative centres.
    spheres: Vec<ExactSphere>,
    primary: Primary,
}

impl RayTracer {
    /// `scene` at time `t` (lights posed at `t`).
    pub fn new(scene: &Scene, t: f64) -> RayTracer {
        let (spheres, world) = split_exact_spheres(scene);
        RayTracer::with_surfaces(scene, t, spheres, world, Primary::Traced)
    }

    /// Hybrid mode's semantics: every surface as the raster pass draws it (spheres tessellated,
    /// for the primary hits and the traced rays alike), the primary surface lit as the raster
    /// pass lights it (the private `Primary`); primary rays through the pixel centres as the raster
    /// pass samples them.
    pub fn new_hybrid(scene: &Scene, t: f64) -> RayTracer {
        let world = crate::scene::tessellate::build_world(scene);
        let primary = if scene.render.shading == crate::scene::Shading::Vertex {
            Primary::RasterVertex
        } else {
            Primary::RasterPixel
        };
        RayTracer::with_surfaces(scene, t, Vec::new(), world, primary)
    }

    fn with_surfaces(
        scene: &Scene,
        t: f64,
        mut spheres: Vec<ExactSphere>,
        mut world: WorldMesh,
        primary: Primary,
    ) -> RayTracer {
        let eye = scene.camera.eye;
        for p in &mut world.positions {
            *p -= eye;
        }
        for s in &mut spheres {
            s.world_center -= eye;
        }
        let bvh = Bvh::build(&world);
        let lights = scene
            .lights
            .iter()
            .map(|l| {
                let mut posed = animation::pose(l, t);
                posed.position -= eye;
                posed
            })
            .collect();
        RayTracer {
            eye,
            basis: camera_basis(&scene.camera),
            clip: (scene.camera.near, scene.camera.far),
            width: scene.output.width,
            height: scene.output.height,
            samples: scene.output.samples,
            background: scene.output.background,
            max_depth: scene.render.max_depth,
            min_weight: scene.render.min_weight,
            shadows: scene.render.shadows,
            lighting: scene.lighting.clone(),
            materials: scene.materials.clone(),
            fallback_material: Material::opengl_default("default"),
            lights,
            world,
            bvh,
            spheres,
            primary,
        }
    }

    /// The traced image (rows in parallel; every pixel is computed by the same operations whatever
    /// the thread count, so the result is deterministic).
    pub fn image(&self, options: &TraceOptions) -> TracedImage {
        self.assemble(self.rows::<RayCounts>(options))
    }

    /// The image of `rows`, each with the rays it cast.
    fn assemble(&self, rows: Vec<(Vec<DVec3>, RayCounts)>) -> TracedImage {
        let mut rays = RayCounts::default();
        let mut radiance = Vec::with_capacity(self.width as usize * self.height as usize);
        for (row, counts) in rows {
            radiance.extend(row);
            rays = rays.add(counts);
        }
        TracedImage {
            width: self.width,
            height: self.height,
            radiance,
            rays,
        }
    }

    /// [`Self::image`], or `None` where some pixel's ray tree reaches [`RAYS_PER_PIXEL_BUDGET`]
    /// rays: a tree that large may take too long to trace to the end (its tracing stops there,
    /// and no pixel after it is traced, so this returns soon after).
    pub fn image_within_budget(&self, options: &TraceOptions) -> Option<TracedImage> {
        use std::sync::atomic::{AtomicBool, Ordering};
        let offsets = sample_offsets(options.samples.unwrap_or(self.samples));
        // Once one pixel is past the budget, the others are not traced at all.
        let stop = AtomicBool::new(false);
        let rows: Vec<(Vec<DVec3>, RayBudget)> = (0..self.height)
            .into_par_iter()
            .map(|py| {
                let mut budget = RayBudget::default();
                let row = (0..self.width)
                    .map(|px| {
                        if stop.load(Ordering::Relaxed) {
                            return DVec3::ZERO;
                        }
                        let c = self.pixel(px, py, &offsets, &mut budget);
                        if budget.exceeded {
                            stop.store(true, Ordering::Relaxed);
                        }
                        c
                    })
                    .collect();
                (row, budget)
            })
            .collect();
        if stop.into_inner() {
            return None;
        }
        Some(self.assemble(rows.into_iter().map(|(row, b)| (row, b.counts)).collect()))
    }

    /// Every ray [`Self::image`] casts, pixel by pixel in row-major order, each pixel's in the
    /// order the tracer casts them (depth first).
    pub fn ray_tree(&self, options: &TraceOptions) -> Vec<CastRay> {
        self.rows::<Vec<CastRay>>(options)
            .into_iter()
            .flat_map(|(_, rays)| rays)
            .collect()
    }

    /// The camera-relative world triangles (planes as theirs) and the exact spheres that are
    /// round (centre and radius, camera-relative; an ellipsoid is left out): what a peer tracer
    /// needs to trace [`Self::ray_tree`] again.
    pub fn geometry(&self) -> (&WorldMesh, Vec<(DVec3, f64)>) {
        let spheres = self.spheres.iter().filter_map(|s| s.round()).collect();
        (&self.world, spheres)
    }

    fn rows<S: RaySink + Default + Send>(&self, options: &TraceOptions) -> Vec<(Vec<DVec3>, S)> {
        let offsets = sample_offsets(options.samples.unwrap_or(self.samples));
        (0..self.height)
            .into_par_iter()
            .map(|py| {
                let mut counts = S::default();
                let row = (0..self.width)
                    .map(|px| self.pixel(px, py, &offsets, &mut counts))
                    .collect();
                (row, counts)
            })
            .collect()
    }

    /// Pixel (px, py): the mean of its samples at `offsets`.
    fn pixel(&self, px: u32, py: u32, offsets: &[(f64, f64)], counts: &mut impl RaySink) -> DVec3 {
        counts.begin_pixel();
        let mut sum = DVec3::ZERO;
        for &(ox, oy) in offsets {
            let (_, dir) = self.basis.ray(
                self.width,
                self.height,
                f64::from(px) + 0.5 + ox,
                f64::from(py) + 0.5 + oy,
            );
            sum += self.trace_camera_ray(dir, counts);
        }
        sum / offsets.len() as f64
    }

    /// The colour the seed's `Trace` gives a primary ray from `origin` (world coordinates) along
    /// the unit `dir`.
    pub fn trace(&self, origin: DVec3, dir: DVec3) -> DVec3 {
        self.trace_counted(origin, dir, &mut RayCounts::default())
    }

    /// [`Self::trace`], adding the rays it casts to `counts`.
    pub fn trace_counted(&self, origin: DVec3, dir: DVec3, counts: &mut RayCounts) -> DVec3 {
        self.trace_relative(origin - self.eye, dir, DVec3::ONE, 0, counts)
    }

    /// The nearest hit with `0 < t < t_max` along the unit `dir` from `origin` (world coordinates).
    pub fn closest(&self, origin: DVec3, dir: DVec3, t_max: f64) -> Option<TraceHit> {
        self.hit(origin - self.eye, dir, t_max).map(|h| TraceHit {
            t: h.t,
            position: h.position + self.eye,
            geometric_normal: h.geometric,
            shading_normal: h.shading,
            material: h.material,
            primitive: h.primitive,
        })
    }

    /// [`offset_ray_origin`] for a hit given in world coordinates (the offset scales with the
    /// camera-relative point, as on the GPU): the world-space spawn point.
    pub fn spawn(&self, position: DVec3, geometric_normal: DVec3, dir: DVec3) -> DVec3 {
        offset_ray_origin(position - self.eye, geometric_normal, dir) + self.eye
    }

    fn hit(&self, origin: DVec3, dir: DVec3, t_max: f64) -> Option<Hit> {
        // 0 < t: the smallest positive t_min the inclusive tests accept.
        self.hit_between(origin, dir, f64::MIN_POSITIVE, t_max)
    }

    /// The nearest hit with `t_min < t < t_max` (camera-relative).
    fn hit_between(&self, origin: DVec3, dir: DVec3, t_min: f64, t_max: f64) -> Option<Hit> {
        let mut best = self
            .bvh
            .intersect(&self.world, &Ray::new(origin, dir), t_min, t_max)
            .and_then(|h| {
                let index = *self.world.triangles.get(h.triangle as usize)?;
                let p = |k: usize| self.world.positions.get(index[k] as usize).copied();
                let (p0, p1, p2) = (p(0)?, p(1)?, p(2)?);
                let geometric = nonzero_unit((p1 - p0).cross(p2 - p0)).unwrap_or(-dir);
                let normal = |k: usize| {
                    self.world
                        .normals
                        .get(index[k] as usize)
                        .copied()
                        .unwrap_or(DVec3::ZERO)
                };
                let b = h.barycentrics;
                let shading = nonzero_unit(normal(0) * b[0] + normal(1) * b[1] + normal(2) * b[2])
                    .unwrap_or(geometric);
                Some(Hit {
                    t: h.t,
                    position: h.point,
                    geometric,
                    shading,
                    material: self
                        .world
                        .triangle_material
                        .get(h.triangle as usize)
                        .map_or(usize::MAX, |&m| m as usize),
                    primitive: Primitive::Triangle(h.triangle),
                })
            });
        let mut best_t = best.as_ref().map_or(t_max, |h| h.t);
        for sphere in &self.spheres {
            if let Some(h) = sphere.intersect(origin, dir, t_min, best_t) {
                // Strictly nearer only, as among triangles: a tie keeps what was found first.
                if best.is_none() || h.t < best_t {
                    best_t = h.t;
                    best = Some(Hit {
                        t: h.t,
                        position: origin + dir * h.t,
                        geometric: h.normal,
                        shading: h.normal,
                        material: sphere.material,
                        primitive: Primitive::Sphere(sphere.object),
                    });
                }
            }
        }
        best
    }

    fn material(&self, index: usize) -> &Material {
        self.materials.get(index).unwrap_or(&self.fallback_material)
    }

    /// The unweighted colour along a camera-relative ray of path weight `weight` at `depth`.
    fn trace_relative(
        &self,
        origin: DVec3,
        dir: DVec3,
        weight: DVec3,
        depth: u32,
        counts: &mut impl RaySink,
    ) -> DVec3 {
        let range = (f64::MIN_POSITIVE, f64::INFINITY);
        self.trace_between(origin, dir, weight, depth, range, counts)
    }

    /// A camera ray's colour: the eye's ray along `dir`, clipped by the near and far planes.
    fn trace_camera_ray(&self, dir: DVec3, counts: &mut impl RaySink) -> DVec3 {
        let cos = dir.dot(self.basis.forward);
        let range = (self.clip.0 / cos, self.clip.1 / cos);
        self.trace_between(DVec3::ZERO, dir, DVec3::ONE, 0, range, counts)
    }

    /// [`Self::trace_relative`] meeting surfaces with `t_min < t < t_max` only.
    fn trace_between(
        &self,
        origin: DVec3,
        dir: DVec3,
        weight: DVec3,
        depth: u32,
        (t_min, t_max): (f64, f64),
        counts: &mut impl RaySink,
    ) -> DVec3 {
        let found = self.hit_between(origin, dir, t_min, t_max);
        counts.cast(CastRay {
            kind: if depth == 0 {
                RayKind::Primary
            } else {
                RayKind::Secondary
            },
            depth,
            t_min,
            origin,
            dir,
            t_max,
            hit_t: found.as_ref().map(|h| h.t),
        });
        let Some(hit) = found else {
            return self.background;
        };
        let g = hit.geometric;
        let front = g.dot(dir) < 0.0;
        let back_lit = self.lighting.two_side && !front;
        let index = if back_lit {
            self.materials
                .get(hit.material)
                .and_then(|m| m.back)
                .unwrap_or(hit.material)
        } else {
            hit.material
        };
        let material = self.material(index);
        let n_light = if back_lit { -hit.shading } else { hit.shading };
        let mut colour = match self.primary {
            Primary::RasterPixel if depth == 0 && !self.lighting.local_viewer => {
                let v = -self.basis.forward;
                self.local(material, hit.position, n_light, v, g, depth, counts)
            }
            Primary::RasterVertex if depth == 0 => self.gouraud(&hit, front),
            _ => self.local(material, hit.position, n_light, -dir, g, depth, counts),
        };

        if !(material.reflectance.is_some()
            || material.ior.is_some()
            || material.kappa.is_some()
            || material.transparent)
        {
            return colour;
        }
        let g_facing = if front { g } else { -g };
        let mut n = if front { hit.shading } else { -hit.shading };
        // Also where the dot product is NaN (a degenerate normal).
        if n.dot(dir).partial_cmp(&0.0) != Some(std::cmp::Ordering::Less) {
            n = g_facing;
        }
        let s = scatter(material, dir, n, front);
        let children = [
            (s.kt, s.refracted.unwrap_or(DVec3::ZERO)),
            (s.kr, s.reflected),
        ];
        for (k, child_dir) in children {
            if counts.exhausted() {
                break;
            }
            let w = weight * k;
            let largest = w.max_element();
            // Also a NaN weight, which no finite input gives.
            if largest.is_nan() || largest <= 0.0 || largest < self.min_weight {
                continue;
            }
            if depth + 1 > self.max_depth {
                colour += k * self.background;
                continue;
            }
            let child_origin = offset_ray_origin(hit.position, g, child_dir);
            colour += k * self.trace_relative(child_origin, child_dir, w, depth + 1, counts);
        }
        colour
    }

    /// OpenGL's Gouraud colour at a triangle hit: SPEC 3 at each vertex (the face's material, the
    /// back one and the negated normal on a back face with two-sided lighting), each channel
    /// clamped to [0, 1], interpolated with the hit's barycentrics (perspective-correct, as the
    /// raster pass interpolates).
    fn gouraud(&self, hit: &Hit, front: bool) -> DVec3 {
        let Primitive::Triangle(t) = hit.primitive else {
            return DVec3::ZERO;
        };
        let Some(index) = self.world.triangles.get(t as usize) else {
            return DVec3::ZERO;
        };
        let p = index.map(|i| self.world.positions[i as usize]);
        let back = self.lighting.two_side && !front;
        let m = if back {
            self.materials
                .get(hit.material)
                .and_then(|m| m.back)
                .unwrap_or(hit.material)
        } else {
            hit.material
        };
        let material = self.material(m);
        // Barycentrics of the hit point from the sub-triangle areas.
        let area = |a: DVec3, b: DVec3, c: DVec3| (b - a).cross(c - a).length();
        let whole = area(p[0], p[1], p[2]);
        let b = if whole > 0.0 {
            [
                area(hit.position, p[1], p[2]) / whole,
                area(p[0], hit.position, p[2]) / whole,
                area(p[0], p[1], hit.position) / whole,
            ]
        } else {
            [1.0 / 3.0; 3]
        };
        let mut colour = DVec3::ZERO;
        for k in 0..3 {
            let x = p[k];
            let n = self
                .world
                .normals
                .get(index[k] as usize)
                .copied()
                .unwrap_or(DVec3::ZERO)
                .normalize_or_zero();
            let n = if back { -n } else { n };
            let v = if self.lighting.local_viewer {
                (-x).normalize_or_zero()
            } else {
                -self.basis.forward
            };
            let mut c = material.emission + material.ambient * self.lighting.ambient;
            for light in &self.lights {
                c += light_contribution(material, light, x, n, v);
            }
            colour += c.clamp(DVec3::ZERO, DVec3::ONE) * b[k];
        }
        colour
    }

    /// SPEC 3's local colour at `x` with the shadow rule of the module notes.
    #[allow(clippy::too_many_arguments)]
    fn local(
        &self,
        material: &Material,
        x: DVec3,
        n: DVec3,
        v: DVec3,
        g: DVec3,
        depth: u32,
        counts: &mut impl RaySink,
    ) -> DVec3 {
        let mut colour = material.emission + material.ambient * self.lighting.ambient;
        for light in &self.lights {
            let mut term = light_contribution(material, light, x, n, v);
            if self.shadows && term.max_element() > 0.0 {
                let directional = light.kind == LightKind::Directional;
                let l = if directional {
                    -light.direction
                } else {
                    light.position - x
                };
                if n.dot(l) > 0.0 {
                    let o = offset_ray_origin(x, g, l);
                    let (dir, t_max) = if directional {
                        (l, f64::INFINITY)
                    } else {
                        let to_light = light.position - o;
                        let d = to_light.length();
                        // trace.glsl's rule: the far end pulled in by the spawn offset of the
                        // light's position, so a light on a surface is not shadowed by it.
                        let end = light.position.abs().max_element() * SPAWN_OFFSET;
                        (to_light / d, d - end)
                    };
                    let blocker = (t_max > 0.0).then(|| self.hit(o, dir, t_max)).flatten();
                    counts.cast(CastRay {
                        kind: RayKind::Shadow,
                        depth,
                        t_min: f64::MIN_POSITIVE,
                        origin: o,
                        dir,
                        t_max,
                        hit_t: blocker.as_ref().map(|h| h.t),
                    });
                    if blocker.is_some() {
                        let ambient_only = Material {
                            diffuse: DVec3::ZERO,
                            specular: DVec3::ZERO,
                            ..material.clone()
                        };
                        term = light_contribution(&ambient_only, light, x, n, v);
                    }
                }
            }
            colour += term;
        }
        colour
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::test_rng::Rng;
    use crate::scene::fixtures::{lambert, point};
    use crate::scene::mesh::TriangleMesh;
    use crate::scene::{Geometry, Light, Object, Transform};
    use std::sync::Arc;

    fn light(p: &PosedLight) -> Light {
        Light {
            kind: p.kind,
            position: p.position,
            direction: p.direction,
            ambient: p.ambient,
            diffuse: p.diffuse,
            specular: p.specular,
            attenuation: p.attenuation,
            cutoff: p.cutoff,
            exponent: p.exponent,
            aim_at: None,
            motion: None,
        }
    }

    fn sphere(center: DVec3, radius: f64, material: usize) -> Object {
        Object {
            geometry: Geometry::Sphere {
                center,
                radius,
                segments: 16,
            },
            material: Some(material),
            transform: Transform::default(),
        }
    }

    /// Flat triangles: each gets its own vertices with its face normal.
    fn triangles(positions: Vec<DVec3>, triangles: Vec<[u32; 3]>, material: usize) -> Object {
        let mut mesh = TriangleMesh::default();
        for t in &triangles {
            let p = t.map(|i| positions[i as usize]);
            let n = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero();
            let base = mesh.positions.len() as u32;
            mesh.positions.extend(p);
            mesh.normals.extend([n; 3]);
            mesh.triangles.push([base, base + 1, base + 2]);
        }
        Object {
            geometry: Geometry::Triangles(Arc::new(mesh)),
            material: Some(material),
            transform: Transform::default(),
        }
    }

    fn mirror(kr: f64) -> Material {
        Material {
            reflectance: Some(DVec3::splat(kr)),
            ..lambert(0.0)
        }
    }

    /// Black glass: only what it reflects and transmits.
    fn glass(n: f64, fresnel: Fresnel) -> Material {
        Material {
            ior: Some(DVec3::splat(n)),
            transparent: true,
            fresnel,
            ..lambert(0.0)
        }
    }

    fn scene(materials: Vec<Material>, objects: Vec<Object>) -> Scene {
        let mut s = crate::scene::fixtures::scene(16, 12, materials);
        s.objects = objects;
        s.render.mode = crate::scene::Mode::Raytrace;
        s
    }

    /// The ray tree a peer tracer retraces is the tree the image casts: the same rays by kind,
    /// primary rays one per pixel at depth 0, no ray deeper than `max_depth`, shadow hits short
    /// of their light; the Whitted scene's four round spheres and the floor's two triangles.
    #[test]
    fn ray_tree_is_the_rays_the_image_casts() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/scenes/whitted.toml");
        let mut s = crate::scene::load_scene(path.as_ref()).unwrap();
        s.output.width = 32;
        s.output.height = 24;
        let tracer = RayTracer::new(&s, 0.0);
        let tree = tracer.ray_tree(&TraceOptions::default());
        let mut counts = RayCounts::default();
        for &ray in &tree {
            counts.cast(ray);
            assert!(ray.depth <= s.render.max_depth, "{ray:?}");
            assert_eq!(
                ray.kind == RayKind::Primary,
                ray.depth == 0 && ray.kind != RayKind::Shadow
            );
            assert!((ray.dir.length() - 1.0).abs() < 1e-12, "{ray:?}");
            if let Some(t) = ray.hit_t {
                assert!(t > 0.0 && t < ray.t_max, "{ray:?}");
            }
        }
        assert_eq!(counts, tracer.image(&TraceOptions::default()).rays);
        assert_eq!(counts.primary, 32 * 24);
        assert!(counts.secondary > 0 && counts.shadow > 0, "{counts:?}");
        assert!(tree
            .iter()
            .any(|r| r.kind == RayKind::Shadow && r.depth > 0));
        let (mesh, spheres) = tracer.geometry();
        assert_eq!((mesh.triangles.len(), spheres.len()), (2, 4));
        // Camera-relative: the eye is at (0, 2, 7), the mirror sphere at (-1.6, 0.8, 0), r 0.8.
        assert!(spheres.iter().any(|(c, r)| {
            (*c - DVec3::new(-1.6, -1.2, -7.0)).length() < 1e-12 && (r - 0.8).abs() < 1e-12
        }));
    }

    /// A random triangle of size `scale` at `centre`, big enough not to be degenerate.
    fn random_triangle(rng: &mut Rng, centre: DVec3, scale: f64) -> [DVec3; 3] {
        loop {
            let p = [
                centre + rng.direction() * scale * rng.range(0.1, 1.0),
                centre + rng.direction() * scale * rng.range(0.1, 1.0),
                centre + rng.direction() * scale * rng.range(0.1, 1.0),
            ];
            let area = (p[1] - p[0]).cross(p[2] - p[0]).length();
            if area > 1e-3 * scale * scale {
                return p;
            }
        }
    }

    /// pbrt's `Triangle.Reintersect`: from a random point on each of many random triangles, at
    /// scales from 1e-3 to 1e3 and up to 1e5 from the camera, rays spawned in random directions
    /// never hit their own triangle.
    #[test]
    fn rays_spawned_from_triangles_never_hit_their_own_triangle() {
        let mut rng = Rng::new(0x7e1);
        for trial in 0..300 {
            let scale = 10f64.powf(rng.range(-3.0, 3.0));
            let distance = scale * 10f64.powf(rng.range(-1.0, 2.0));
            let centre = rng.direction() * distance;
            let p = random_triangle(&mut rng, centre, scale);
            let mut s = scene(
                vec![lambert(0.5)],
                vec![triangles(p.to_vec(), vec![[0, 1, 2]], 0)],
            );
            s.camera.eye = DVec3::new(1.0, 2.0, 3.0) * 1e5 * rng.unit();
            s.camera.target = s.camera.eye + DVec3::NEG_Z;
            // The camera is not where the rays start; it only sets the camera-relative frame.
            let tracer = RayTracer::new(&s, 0.0);
            for _ in 0..100 {
                // A ray toward a random point of the triangle, from a random place around it.
                let (u, v) = (rng.unit(), rng.unit());
                let (u, v) = if u + v > 1.0 {
                    (1.0 - u, 1.0 - v)
                } else {
                    (u, v)
                };
                let target = p[0] + (p[1] - p[0]) * u + (p[2] - p[0]) * v;
                let from = target + rng.direction() * scale * rng.range(0.5, 5.0);
                let dir = (target - from).normalize();
                let Some(hit) = tracer.closest(from, dir, f64::INFINITY) else {
                    continue;
                };
                let out = rng.direction();
                let o = tracer.spawn(hit.position, hit.geometric_normal, out);
                let again = tracer.closest(o, out, f64::INFINITY);
                assert!(
                    again.is_none(),
                    "trial {trial}: spawned along {out} from {} hit its own triangle at {:?}",
                    hit.position,
                    again
                );
            }
        }
    }

    /// The same for spheres: outward, the ray never meets the sphere again; inward, it meets the
    /// far side after the chord, never the near side.
    #[test]
    fn rays_spawned_from_spheres_never_hit_their_own_surface() {
        let mut rng = Rng::new(0x5fe);
        for trial in 0..300 {
            let radius = 10f64.powf(rng.range(-3.0, 3.0));
            let centre = rng.direction() * radius * 10f64.powf(rng.range(0.2, 2.0));
            let s = scene(vec![lambert(0.5)], vec![sphere(centre, radius, 0)]);
            let tracer = RayTracer::new(&s, 0.0);
            for _ in 0..100 {
                let target = centre + rng.direction() * radius;
                let from = target + rng.direction() * radius * rng.range(0.5, 5.0);
                let dir = (target - from).normalize();
                let Some(hit) = tracer.closest(from, dir, f64::INFINITY) else {
                    continue;
                };
                let out = rng.direction();
                let o = tracer.spawn(hit.position, hit.geometric_normal, out);
                let again = tracer.closest(o, out, f64::INFINITY);
                let cos = hit.geometric_normal.dot(out);
                if cos > 0.0 {
                    assert!(again.is_none(), "trial {trial}: outward ray hit {again:?}");
                } else {
                    // The far root from the spawn point itself, not the near one at ~0.
                    let f = o - centre;
                    let b = f.dot(out);
                    let far = -b + (b * b - (f.length_squared() - radius * radius)).sqrt();
                    let t = again.map_or(0.0, |h| h.t);
                    assert!(
                        (t - far).abs() <= 1e-9 * (radius + f.length()),
                        "trial {trial}: inward ray: t {t}, far side at {far}"
                    );
                }
            }
        }
    }

    fn facing(rng: &mut Rng) -> (DVec3, DVec3) {
        let n = rng.direction();
        let mut dir = rng.direction();
        if dir.dot(n) > 0.0 {
            dir = -dir;
        }
        (n, dir)
    }

    #[test]
    fn total_internal_reflection_past_the_critical_angle() {
        let mut rng = Rng::new(0x717);
        for _ in 0..5000 {
            let n_glass = rng.range(1.01, 3.0);
            let fresnel = if rng.unit() < 0.5 {
                Fresnel::Schlick
            } else {
                Fresnel::Exact
            };
            let (n, _) = facing(&mut rng);
            // A direction at a random angle past the critical angle of leaving the glass.
            let critical = (1.0 / n_glass).asin();
            let theta = rng.range(critical + 1e-6, std::f64::consts::FRAC_PI_2 - 1e-6);
            let tangent = n.any_orthonormal_vector();
            let dir = -n * theta.cos() + tangent * theta.sin();
            let mut m = glass(n_glass, fresnel);
            m.transmittance = rng.colour(1.0);
            let s = scatter(&m, dir, n, false);
            assert!(s.refracted.is_none(), "n {n_glass} theta {theta}");
            assert!((s.kr - DVec3::ONE).abs().max_element() < 1e-9, "{:?}", s.kr);
            assert_eq!(s.kt, DVec3::ZERO);
            // Entering the same glass at that angle refracts.
            assert!(scatter(&m, dir, n, true).refracted.is_some());
            // A ray inside reflects exactly: R . n = -dir . n.
            assert!((s.reflected.dot(n) - theta.cos()).abs() < 1e-12);
        }
    }

    #[test]
    fn snell_law_holds_and_ior_one_passes_rays_straight() {
        let mut rng = Rng::new(0x5e1);
        for _ in 0..5000 {
            let (n, dir) = facing(&mut rng);
            let fresnel = if rng.unit() < 0.5 {
                Fresnel::Schlick
            } else {
                Fresnel::Exact
            };
            // Grazing incidence too, where 1 - cos_i^2 rounds to 1.
            let dir = if rng.unit() < 0.2 {
                let cos = rng.pick(&[0.0, 1e-9, 1e-7], 0.0, 1e-3);
                (-n * cos + n.any_orthonormal_vector() * (1.0 - cos * cos).sqrt()).normalize()
            } else {
                dir
            };
            let straight = scatter(&glass(1.0, fresnel), dir, n, rng.unit() < 0.5);
            let t = straight.refracted.expect("ior 1 refracts");
            assert!((t - dir).length() < 1e-7, "{t} != {dir}");
            // Schlick is exactly 0 there; the exact equations leave r ~ 1e-14 of rounding, so
            // F = |r|^2 ~ 1e-28.
            assert!(straight.kr.max_element() < 1e-20, "{}", straight.kr);
            assert!(straight.kt.min_element() >= 1.0 - 1e-15);

            let n_glass = rng.pick(&[1.0001, 10.0, 0.5], 0.2, 4.0);
            let front = rng.unit() < 0.5;
            let eta = if front { n_glass } else { 1.0 / n_glass };
            let s = scatter(&glass(n_glass, fresnel), dir, n, front);
            if let Some(t) = s.refracted {
                let sin_i = dir.cross(n).length();
                let sin_t = t.cross(n).length();
                assert!(
                    (sin_i - eta * sin_t).abs() < 1e-9,
                    "Snell: {sin_i} != {eta} {sin_t}"
                );
                assert!(t.dot(n) < 0.0, "the refracted ray goes through");
                assert!((t.length() - 1.0).abs() < 1e-12);
            } else {
                assert!(
                    dir.cross(n).length() >= eta - 1e-12,
                    "TIR only past the critical angle"
                );
            }
        }
    }

    #[test]
    fn kr_plus_kt_never_exceeds_one() {
        let mut rng = Rng::new(0x4b7);
        for _ in 0..20000 {
            let (n, dir) = facing(&mut rng);
            let reflectance = (rng.unit() < 0.3).then(|| rng.colour(1.0));
            let transparent = rng.unit() < 0.7;
            let n_scalar = rng.pick(&[1.0, 1.0001, 10.0, 0.5], 0.1, 5.0);
            let m = Material {
                reflectance,
                ior: Some(if transparent {
                    DVec3::splat(n_scalar)
                } else {
                    DVec3::new(rng.range(0.05, 5.0), rng.range(0.05, 5.0), n_scalar)
                }),
                kappa: (!transparent && rng.unit() < 0.5).then(|| rng.colour(8.0)),
                transparent,
                transmittance: rng.colour(1.0),
                fresnel: if rng.unit() < 0.5 {
                    Fresnel::Schlick
                } else {
                    Fresnel::Exact
                },
                ..lambert(0.5)
            };
            let s = scatter(&m, dir, n, rng.unit() < 0.5);
            let sum = s.kr + s.kt;
            assert!(
                sum.max_element() <= 1.0 + 1e-12 && s.kr.min_element() >= 0.0,
                "{m:?}: kr {} kt {}",
                s.kr,
                s.kt
            );
            assert!(
                s.reflected.dot(n) >= -1e-12,
                "the reflection leaves the surface"
            );
        }
    }

    /// A ray through the centre of a black glass sphere meets both faces at normal incidence:
    /// it sends R = ((n-1)/(n+1))^2 back and, summing every path, (1 - R) tau^2 through, with
    /// tau the transmittance at each crossing: the whole loop (Fresnel both ways, 1/n leaving,
    /// depth, weights) against the series.
    #[test]
    fn glass_sphere_at_normal_incidence_matches_the_series() {
        for fresnel in [Fresnel::Schlick, Fresnel::Exact] {
            for tau in [1.0, 0.7] {
                let mut m = glass(1.5, fresnel);
                m.transmittance = DVec3::splat(tau);
                let mut s = scene(vec![m], vec![sphere(DVec3::ZERO, 1.0, 0)]);
                s.output.background = DVec3::splat(2.0);
                s.render.max_depth = 64;
                s.render.min_weight = 0.0;
                let tracer = RayTracer::new(&s, 0.0);
                let c = tracer.trace(DVec3::new(0.0, 0.0, 5.0), DVec3::NEG_Z);
                let r = 0.04;
                let want = 2.0 * (r + (1.0 - r) * tau * tau);
                assert!(
                    (c.x - want).abs() < 1e-12,
                    "{fresnel:?} tau {tau}: {c} != {want}"
                );
            }
        }
    }

    /// Inside a closed mirror room of non-emitting mirrors (kr = 0.8, a diffuse part lit by one
    /// light, nothing else), no ray escapes (the background would show) and no ray returns more
    /// than the series of the brightest local colour: energy stays bounded.
    #[test]
    fn a_closed_mirror_room_returns_at_most_the_lights_contribution() {
        let kr = 0.8;
        let kd = 0.2;
        let walls = Material {
            reflectance: Some(DVec3::splat(kr)),
            ..lambert(kd)
        };
        // A cube of 12 triangles, all facing inward, and a mirror ball inside.
        let p: Vec<DVec3> = (0..8)
            .map(|i| {
                DVec3::new(
                    if i & 1 == 0 { -2.0 } else { 2.0 },
                    if i & 2 == 0 { -2.0 } else { 2.0 },
                    if i & 4 == 0 { -2.0 } else { 2.0 },
                )
            })
            .collect();
        let faces: [[u32; 4]; 6] = [
            [0, 1, 3, 2],
            [4, 6, 7, 5],
            [0, 4, 5, 1],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 5, 7, 3],
        ];
        let tris: Vec<[u32; 3]> = faces
            .iter()
            .flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]])
            .collect();
        let mut s = scene(
            vec![walls.clone(), walls],
            vec![
                triangles(p, tris, 0),
                sphere(DVec3::new(0.5, -0.3, 0.2), 0.7, 1),
            ],
        );
        s.camera.eye = DVec3::new(0.0, 0.0, 1.5);
        s.lights = vec![light(&point(DVec3::new(-1.0, 1.2, -0.5)))];
        s.lighting.two_side = true;
        s.output.background = DVec3::splat(1e3);
        s.render.max_depth = 64;
        s.render.min_weight = 1e-6;
        for shadows in [false, true] {
            s.render.shadows = shadows;
            let tracer = RayTracer::new(&s, 0.0);
            // Unattenuated, a white light gives at most kd at any point: the series of kr^k.
            let bound = kd / (1.0 - kr);
            let mut rng = Rng::new(0xe4e);
            for _ in 0..2000 {
                let c = tracer.trace(s.camera.eye, rng.direction());
                assert!(c.is_finite() && c.min_element() >= 0.0, "{c}");
                assert!(c.max_element() <= bound + 1e-9, "{c} > {bound}");
            }
        }
    }

    #[test]
    fn a_ray_past_max_depth_returns_the_background() {
        let mut s = scene(vec![mirror(0.5)], vec![sphere(DVec3::ZERO, 1.0, 0)]);
        s.output.background = DVec3::new(0.2, 0.4, 0.8);
        s.render.max_depth = 0;
        let tracer = RayTracer::new(&s, 0.0);
        let mut counts = RayCounts::default();
        let c = tracer.trace_counted(DVec3::new(0.0, 0.0, 5.0), DVec3::NEG_Z, &mut counts);
        // The mirror is black itself; depth 1 is past max_depth 0, so its reflection is La.
        assert!((c - s.output.background * 0.5).length() < 1e-15);
        assert_eq!(counts.secondary, 0);
        // A miss is the background.
        assert_eq!(
            tracer.trace(DVec3::new(0.0, 0.0, 5.0), DVec3::Z),
            s.output.background
        );
    }

    /// Two facing mirrors at max_depth 64: min_weight stops the ray once kr^k drops below it.
    #[test]
    fn facing_mirrors_stop_at_min_weight() {
        let quad = |z: f64, flip: bool| {
            let p = vec![
                DVec3::new(-10.0, -10.0, z),
                DVec3::new(10.0, -10.0, z),
                DVec3::new(10.0, 10.0, z),
                DVec3::new(-10.0, 10.0, z),
            ];
            let t = if flip {
                vec![[0, 2, 1], [0, 3, 2]]
            } else {
                vec![[0, 1, 2], [0, 2, 3]]
            };
            triangles(p, t, 0)
        };
        let mut s = scene(vec![mirror(0.5)], vec![quad(-1.0, false), quad(1.0, true)]);
        s.render.max_depth = 64;
        s.render.min_weight = 0.001;
        s.camera.eye = DVec3::ZERO;
        let tracer = RayTracer::new(&s, 0.0);
        let mut counts = RayCounts::default();
        let c = tracer.trace_counted(
            DVec3::ZERO,
            DVec3::new(0.01, 0.0, -1.0).normalize(),
            &mut counts,
        );
        // 0.5^9 = 0.00195 >= 0.001 > 0.5^10: nine reflections are cast, the tenth is dropped.
        assert_eq!(counts.secondary, 9);
        assert!(c.is_finite());
    }

    /// The stability set: extreme indices, TIR, nested glass, a camera inside glass, grazing
    /// rays and a very bright light give finite images; ior 1 is invisible.
    #[test]
    fn stability_set_stays_finite() {
        let lit = Material {
            ambient: DVec3::splat(0.1),
            specular: DVec3::splat(0.5),
            shininess: 20.0,
            ..lambert(0.6)
        };
        let floor = || {
            triangles(
                vec![
                    DVec3::new(-5.0, -1.0, -5.0),
                    DVec3::new(-5.0, -1.0, 5.0),
                    DVec3::new(5.0, -1.0, 5.0),
                    DVec3::new(5.0, -1.0, -5.0),
                ],
                vec![[0, 1, 2], [0, 2, 3]],
                0,
            )
        };
        for n in [1.0, 1.0001, 10.0, 0.5, 1.5] {
            for fresnel in [Fresnel::Schlick, Fresnel::Exact] {
                let mut s = scene(
                    vec![lit.clone(), glass(n, fresnel), glass(n * 1.1, fresnel)],
                    vec![
                        floor(),
                        sphere(DVec3::ZERO, 1.0, 1),
                        sphere(DVec3::ZERO, 0.5, 2),
                    ],
                );
                s.render.max_depth = 64;
                s.render.shadows = true;
                let mut bright = point(DVec3::new(1.0, 4.0, 2.0));
                bright.diffuse = DVec3::splat(1e6);
                s.lights = vec![light(&bright)];
                for eye in [DVec3::new(0.0, 0.0, 5.0), DVec3::new(0.1, 0.2, 0.0)] {
                    s.camera.eye = eye;
                    s.camera.target = DVec3::new(0.0, -0.5, -1.0) + eye;
                    let image = RayTracer::new(&s, 0.0).image(&TraceOptions::default());
                    for c in &image.radiance {
                        assert!(c.is_finite() && c.min_element() >= 0.0, "n {n}: {c}");
                    }
                }
                // Grazing rays along the floor and tangent to the sphere.
                let tracer = RayTracer::new(&s, 0.0);
                for dir in [DVec3::new(1.0, 1e-9, 0.0), DVec3::new(0.0, 0.0, -1.0)] {
                    let c = tracer.trace(DVec3::new(-4.0, -1.0 + 1e-9, 1.0), dir.normalize());
                    assert!(c.is_finite());
                }
            }
        }
        // ior 1, clear, black: the sphere is not there.
        let mut with = scene(
            vec![lit.clone(), glass(1.0, Fresnel::Schlick)],
            vec![floor(), sphere(DVec3::ZERO, 1.0, 1)],
        );
        with.lights = vec![light(&point(DVec3::new(1.0, 4.0, 2.0)))];
        let mut without = with.clone();
        without.objects.truncate(1);
        let a = RayTracer::new(&with, 0.0).image(&TraceOptions::default());
        let b = RayTracer::new(&without, 0.0).image(&TraceOptions::default());
        // Not bit for bit: each crossing of the sphere moves the ray by the spawn offset,
        // SPAWN_OFFSET * |p| = 1e-4 here, so the floor is met up to ~2e-4 away from where it would
        // be; the floor's lighting changes by less than 1 per unit there.
        for (x, y) in a.radiance.iter().zip(&b.radiance) {
            assert!((*x - *y).abs().max_element() < 2e-4, "{x} != {y}");
        }
    }

    /// A pixel of a 4-sample image is the mean of the four rays through Vulkan's standard
    /// positions, and the 1-sample image is the pixel-centre ray.
    #[test]
    fn pixels_average_the_standard_sample_positions() {
        let mut s = scene(
            vec![mirror(0.7), lambert(0.8)],
            vec![
                sphere(DVec3::ZERO, 1.0, 0),
                sphere(DVec3::new(1.0, 1.0, -2.0), 1.0, 1),
            ],
        );
        s.lights = vec![light(&point(DVec3::new(2.0, 3.0, 4.0)))];
        s.output.samples = 4;
        let tracer = RayTracer::new(&s, 0.0);
        let four = tracer.image(&TraceOptions::default());
        let one = tracer.image(&TraceOptions { samples: Some(1) });
        assert_eq!(four.rays.primary, 4 * 16 * 12);
        let basis = camera_basis(&s.camera);
        let ray = |x: f64, y: f64| {
            let (o, d) = basis.ray(16, 12, x, y);
            tracer.trace(o, d)
        };
        for (px, py) in [(3u32, 4u32), (8, 6), (12, 2)] {
            let (x, y) = (f64::from(px) + 0.5, f64::from(py) + 0.5);
            let i = (py * 16 + px) as usize;
            let mean = [
                (-0.125, -0.375),
                (0.375, -0.125),
                (-0.375, 0.125),
                (0.125, 0.375),
            ]
            .iter()
            .map(|&(dx, dy)| ray(x + dx, y + dy))
            .sum::<DVec3>()
                / 4.0;
            assert!((four.radiance[i] - mean).abs().max_element() < 1e-15);
            assert!((one.radiance[i] - ray(x, y)).abs().max_element() < 1e-15);
        }
    }

    /// A floor-and-spheres scene moved 1e5 from the origin, or scaled by 1e-3 or 1e3 (camera and
    /// lights with it), traces the same image.
    #[test]
    fn moved_and_scaled_scenes_trace_the_same_image() {
        let build = |scale: f64, shift: DVec3| {
            let at = |p: DVec3| p * scale + shift;
            let lit = Material {
                ambient: DVec3::splat(0.1),
                ..lambert(0.7)
            };
            let mut s = scene(
                vec![lit, mirror(0.6), glass(1.5, Fresnel::Exact)],
                vec![
                    triangles(
                        vec![
                            at(DVec3::new(-5.0, -1.0, -5.0)),
                            at(DVec3::new(-5.0, -1.0, 5.0)),
                            at(DVec3::new(5.0, -1.0, 5.0)),
                            at(DVec3::new(5.0, -1.0, -5.0)),
                        ],
                        vec![[0, 1, 2], [0, 2, 3]],
                        0,
                    ),
                    sphere(at(DVec3::new(-0.8, 0.0, 0.0)), scale, 1),
                    sphere(at(DVec3::new(1.2, -0.4, 0.5)), 0.6 * scale, 2),
                    // Resting on the floor: contact is where acne and leaks show.
                    sphere(at(DVec3::new(0.2, -0.7, 1.5)), 0.3 * scale, 0),
                ],
            );
            s.camera.eye = at(DVec3::new(0.0, 1.0, 6.0));
            s.camera.target = at(DVec3::ZERO);
            // The clip planes scale with the scene too: the primary rays are clipped by them.
            s.camera.near *= scale;
            s.camera.far *= scale;
            let mut l = point(at(DVec3::new(2.0, 4.0, 3.0)));
            // Quadratic attenuation scaled with the scene, so the lighting is the same.
            l.attenuation = DVec3::new(0.0, 0.0, 1.0 / (20.0 * scale * scale));
            s.lights = vec![light(&l)];
            s.render.shadows = true;
            s.output.width = 40;
            s.output.height = 30;
            RayTracer::new(&s, 0.0).image(&TraceOptions::default())
        };
        let base = build(1.0, DVec3::ZERO);
        for (scale, shift) in [
            (1.0, DVec3::new(1e5, -1e5, 1e5)),
            (1e-3, DVec3::ZERO),
            (1e3, DVec3::ZERO),
        ] {
            let other = build(scale, shift);
            let worst = base
                .radiance
                .iter()
                .zip(&other.radiance)
                .map(|(a, b)| (*a - *b).abs().max_element())
                .fold(0.0, f64::max);
            assert!(worst < 1e-6, "scale {scale} shift {shift}: worst {worst}");
        }
    }
}
