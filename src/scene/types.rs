//! The typed, validated scene: every value here has been checked against SPEC section 2, so the
//! planner, the renderer and the CPU reference never re-check ranges. Values are kept in double
//! precision; the GPU side narrows them to `f32` when it uploads them.

use glam::DVec3;
use std::path::PathBuf;

/// The largest colour component a scene may hold (linear radiance or reflectance), and the value
/// at which the light model saturates its products and sums, in the shader and the reference
/// alike. The renderer sums in single precision over lights, samples, jittered passes and traced
/// bounces (at most a few thousand terms): 1e30 leaves all of that far below `f32::MAX` (3.4e38),
/// so no finite input can shade to infinity or NaN (issue 15: `diffuse = 1e39` gave NaN pixels).
pub const MAX_COLOUR: f64 = 1e30;
/// Why [`MAX_COLOUR`] bounds colours, for error messages.
pub const MAX_COLOUR_REASON: &str =
    "a colour component; larger ones would overflow the renderer's single precision";

/// A whole scene, as parsed from a TOML file (or built in code, or the built-in default).
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// The file it came from; relative mesh paths were resolved against its folder.
    pub source: Option<PathBuf>,
    /// The image: size, samples, encoding, background.
    pub output: Output,
    /// Where the view is from.
    pub camera: Camera,
    /// The light model (`glLightModel`).
    pub lighting: LightModel,
    /// How frames are made: mode, shading, tracing limits.
    pub render: RenderSettings,
    /// The animation's length and frame rate.
    pub animation: Animation,
    /// The lights, as written (before motion).
    pub lights: Vec<Light>,
    /// The materials; objects, back faces and triangles refer to them by index.
    pub materials: Vec<Material>,
    /// The objects drawn.
    pub objects: Vec<Object>,
}

/// How linear radiance becomes 8-bit pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// Linear radiance encoded to sRGB on write.
    Srgb,
    /// Values written as computed, as the OpenGL fixed-function pipeline does.
    Linear,
}

/// `[output]`: the image.
#[derive(Clone, Debug, PartialEq)]
pub struct Output {
    /// Width in pixels, 1 to 65536 (and at most the device's limit).
    pub width: u32,
    /// Height in pixels, 1 to 65536 (and at most the device's limit).
    pub height: u32,
    /// Anti-aliasing samples per pixel: 1, 2, 4 or 8.
    pub samples: u32,
    /// How 8-bit formats (PNG, GIF) store the radiance.
    pub encoding: Encoding,
    /// Colour of a ray or pixel that hits nothing.
    pub background: DVec3,
}

/// `[camera]`: a perspective camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// The camera's position.
    pub eye: DVec3,
    /// The point it looks at (not the eye).
    pub target: DVec3,
    /// The up direction (any length, not parallel to the view).
    pub up: DVec3,
    /// Vertical field of view in degrees, 0 < fov_y < 180.
    pub fov_y: f64,
    /// Distance to the near clipping plane, more than 0.
    pub near: f64,
    /// Distance to the far clipping plane, more than `near`.
    pub far: f64,
}

/// `glLightModel`: global ambient, local viewer, two-sided lighting.
#[derive(Clone, Debug, PartialEq)]
pub struct LightModel {
    /// Global ambient light (`GL_LIGHT_MODEL_AMBIENT`).
    pub ambient: DVec3,
    /// Specular highlights computed from the eye position rather than an infinite viewer (`GL_LIGHT_MODEL_LOCAL_VIEWER`).
    pub local_viewer: bool,
    /// Back faces lit with flipped normals and the back material (`GL_LIGHT_MODEL_TWO_SIDE`).
    pub two_side: bool,
}

/// How a frame is made (SPEC section 4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Rasterised with the OpenGL light model only.
    Raster,
    /// Rasterised, then mirrors and refractors ray-traced.
    Hybrid,
    /// Every pixel ray-traced.
    Raytrace,
    /// Raster when no material needs tracing, else hybrid.
    Auto,
}

/// Where the light model is evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shading {
    /// Gouraud: lit at the vertices, clamped to [0, 1], interpolated (OpenGL 1.x `GL_SMOOTH`).
    Vertex,
    /// Lit per fragment with the interpolated, renormalised normal.
    Pixel,
}

/// `[render]`: the mode, the shading and the tracing limits.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    /// Raster, hybrid, ray-traced, or chosen from the materials.
    pub mode: Mode,
    /// Per vertex (Gouraud) or per pixel.
    pub shading: Shading,
    /// Shadow rays for direct light in the traced modes.
    pub shadows: bool,
    /// The longest chain of reflected and refracted rays, 0 to 64.
    pub max_depth: u32,
    /// A traced ray whose weight falls below this (0 to 1) is dropped.
    pub min_weight: f64,
}

/// `[animation]`: the time line frames are taken from.
#[derive(Clone, Debug, PartialEq)]
pub struct Animation {
    /// Seconds.
    pub duration: f64,
    /// Frames per second; frame k is at time k / fps.
    pub fps: f64,
}

impl Animation {
    /// Number of frames in the whole animation (at least 1).
    pub fn frame_count(&self) -> u32 {
        ((self.duration * self.fps).round() as u32).max(1)
    }

    /// Time in seconds of frame `k`.
    pub fn frame_time(&self, k: u32) -> f64 {
        k as f64 / self.fps
    }
}

/// The three OpenGL light types.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LightKind {
    /// Light from infinitely far away, along a direction (`w = 0`).
    Directional,
    /// Light from a point, in every direction, attenuated with distance.
    Point,
    /// A point light limited to a cone, with an exponent falloff.
    Spot,
}

/// One `[[light]]`, as written (before animation).
#[derive(Clone, Debug, PartialEq)]
pub struct Light {
    /// Directional, point or spot.
    pub kind: LightKind,
    /// Point and spot lights.
    pub position: DVec3,
    /// Directional: the way the light travels; spot: the way it points. Unit length.
    pub direction: DVec3,
    /// Ambient colour (`GL_AMBIENT`).
    pub ambient: DVec3,
    /// Diffuse colour (`GL_DIFFUSE`).
    pub diffuse: DVec3,
    /// Specular colour (`GL_SPECULAR`).
    pub specular: DVec3,
    /// k0, k1, k2: not all zero, none negative.
    pub attenuation: DVec3,
    /// Spot half-angle in degrees, 0..=90.
    pub cutoff: f64,
    /// Spot exponent, 0..=128.
    pub exponent: f64,
    /// Spot: points it at this point at every time (replaces `direction`).
    pub aim_at: Option<DVec3>,
    /// How it moves over time, if it does.
    pub motion: Option<Motion>,
}

/// A light at one instant: motion and aiming applied. This is what the light model (GPU and CPU
/// reference) consumes.
#[derive(Clone, Debug, PartialEq)]
pub struct PosedLight {
    /// Directional, point or spot.
    pub kind: LightKind,
    /// Where it is (point and spot lights).
    pub position: DVec3,
    /// Unit length: directional, the way the light travels; spot, the way it points.
    pub direction: DVec3,
    /// Ambient colour.
    pub ambient: DVec3,
    /// Diffuse colour.
    pub diffuse: DVec3,
    /// Specular colour.
    pub specular: DVec3,
    /// k0, k1, k2: constant, linear, quadratic.
    pub attenuation: DVec3,
    /// Spot half-angle in degrees, 0 to 90.
    pub cutoff: f64,
    /// Spot exponent, 0 to 128.
    pub exponent: f64,
}

/// How a path motion moves between its points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    /// Straight segments at constant speed.
    Linear,
    /// A Catmull-Rom spline through the points.
    CatmullRom,
}

/// How a point or spot light moves over time (SPEC section 2).
#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    /// A circle about `axis` through `center`.
    Orbit {
        /// The circle's centre.
        center: DVec3,
        /// Unit length.
        axis: DVec3,
        /// The circle's radius (0 holds the light at the centre).
        radius: f64,
        /// Seconds per turn.
        period: f64,
        /// Degrees.
        phase: f64,
    },
    /// Through a list of points, evenly spaced in time.
    Path {
        /// At least two points.
        points: Vec<DVec3>,
        /// Seconds for the whole path.
        period: f64,
        /// Straight or smooth between the points.
        interpolation: Interpolation,
        /// Whether the path returns to its first point and repeats (else the last point holds).
        looped: bool,
    },
    /// A simulated pendulum hanging from `pivot`.
    Pendulum {
        /// The point it hangs from.
        pivot: DVec3,
        /// The rod's length.
        length: f64,
        /// Initial angle from the downward vertical, degrees (released at rest at t = 0).
        amplitude: f64,
        /// Unit normal of the swing plane.
        plane_normal: DVec3,
        /// Velocity damping per second, 0 or more.
        damping: f64,
        /// Gravitational acceleration, more than 0 (9.81 by default).
        gravity: f64,
    },
}

/// How a Fresnel mirror's reflectance depends on the angle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fresnel {
    /// Schlick's approximation, F0 from n and kappa.
    Schlick,
    /// The Fresnel equations for a conductor or dielectric.
    Exact,
}

/// One `[[material]]` (or one from an MTL file, or the OpenGL default).
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// The name objects use in scene files (in code, only a label).
    pub name: String,
    /// Ambient reflectance ka.
    pub ambient: DVec3,
    /// Diffuse reflectance kd.
    pub diffuse: DVec3,
    /// Specular reflectance ks.
    pub specular: DVec3,
    /// 0..=10000.
    pub shininess: f64,
    /// Emitted colour, added unlit.
    pub emission: DVec3,
    /// Index into `Scene::materials` of the back faces' material (used when `two_side`).
    pub back: Option<usize>,
    /// A mirror with constant reflectance kr (traced modes).
    pub reflectance: Option<DVec3>,
    /// Refractive index n per channel, for a Fresnel mirror or a refractor (traced modes).
    pub ior: Option<DVec3>,
    /// Extinction coefficient per channel (metals).
    pub kappa: Option<DVec3>,
    /// Refracts, with kt = (1 - F) * transmittance; needs one scalar ior.
    pub transparent: bool,
    /// The fraction of refracted light kept, per channel, 0 to 1.
    pub transmittance: DVec3,
    /// Schlick or exact Fresnel.
    pub fresnel: Fresnel,
}

impl Material {
    /// OpenGL's default material (`glMaterial` initial values).
    pub fn opengl_default(name: &str) -> Self {
        Material {
            name: name.to_string(),
            ambient: DVec3::splat(0.2),
            diffuse: DVec3::splat(0.8),
            specular: DVec3::ZERO,
            shininess: 0.0,
            emission: DVec3::ZERO,
            back: None,
            reflectance: None,
            ior: None,
            kappa: None,
            transparent: false,
            transmittance: DVec3::ONE,
            fresnel: Fresnel::Schlick,
        }
    }

    /// Whether a traced ray would continue from this material (a mirror or a refractor).
    pub fn is_traced(&self) -> bool {
        self.reflectance.is_some() || self.ior.is_some() || self.transparent
    }
}

/// What an object is made of.
#[derive(Clone, Debug, PartialEq)]
pub enum Geometry {
    /// A Wavefront OBJ file, resolved against the scene's folder and loaded at parse time; the
    /// mesh's per-triangle materials index `Scene::materials` (its MTL materials were appended there).
    Mesh {
        /// The OBJ file, as resolved.
        path: PathBuf,
        /// Its triangles.
        mesh: std::sync::Arc<crate::scene::mesh::TriangleMesh>,
    },
    /// A sphere: exact in traced rays, tessellated for raster.
    Sphere {
        /// Its centre.
        center: DVec3,
        /// Its radius, more than 0.
        radius: f64,
        /// Slices for raster (and half as many stacks), 3 to 4096.
        segments: u32,
    },
    /// A finite rectangle; both faces are the same surface.
    Plane {
        /// Its centre.
        center: DVec3,
        /// Unit length.
        normal: DVec3,
        /// Side lengths along u (world +x projected onto the plane) and normal x u.
        size: [f64; 2],
        /// Divisions along each side: a `segments` x `segments` grid of quads. Per-pixel shading
        /// needs only 1; Gouraud shading, lit at the vertices, needs a grid to show a spot's pool.
        segments: u32,
    },
    /// Triangles given in code (library users, tests, built-in assets).
    Triangles(std::sync::Arc<crate::scene::mesh::TriangleMesh>),
}

/// Scale first, then rotate about x, then y, then z (degrees), then translate.
#[derive(Clone, Debug, PartialEq)]
pub struct Transform {
    /// Offset, applied last.
    pub translate: DVec3,
    /// Degrees about x, then y, then z.
    pub rotate: DVec3,
    /// Per-axis factors, non-zero (negative mirrors), applied first.
    pub scale: DVec3,
}

impl Default for Transform {
    fn default() -> Self {
        Transform {
            translate: DVec3::ZERO,
            rotate: DVec3::ZERO,
            scale: DVec3::ONE,
        }
    }
}

impl Transform {
    /// The object-to-world matrix.
    pub fn matrix(&self) -> glam::DMat4 {
        let r = self.rotate * (std::f64::consts::PI / 180.0);
        // Rotate about x first, then y, then z: the z rotation is the outermost factor.
        glam::DMat4::from_translation(self.translate)
            * glam::DMat4::from_rotation_z(r.z)
            * glam::DMat4::from_rotation_y(r.y)
            * glam::DMat4::from_rotation_x(r.x)
            * glam::DMat4::from_scale(self.scale)
    }
}

/// One `[[object]]`: a geometry, its material and its transform.
#[derive(Clone, Debug, PartialEq)]
pub struct Object {
    /// The shape.
    pub geometry: Geometry,
    /// Index into `Scene::materials`; `None`: the mesh's MTL materials, or the OpenGL default.
    pub material: Option<usize>,
    /// Scale, rotation and translation into the world.
    pub transform: Transform,
}
