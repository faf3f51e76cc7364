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
    pub output: Output,
    pub camera: Camera,
    pub lighting: LightModel,
    pub render: RenderSettings,
    pub animation: Animation,
    pub lights: Vec<Light>,
    pub materials: Vec<Material>,
    pub objects: Vec<Object>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// Linear radiance encoded to sRGB on write.
    Srgb,
    /// Values written as computed, as the OpenGL fixed-function pipeline does.
    Linear,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Output {
    pub width: u32,
    pub height: u32,
    /// Anti-aliasing samples per pixel: 1, 2, 4 or 8.
    pub samples: u32,
    pub encoding: Encoding,
    /// Colour of a ray or pixel that hits nothing.
    pub background: DVec3,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub eye: DVec3,
    pub target: DVec3,
    pub up: DVec3,
    /// Vertical field of view in degrees, 0 < fov_y < 180.
    pub fov_y: f64,
    pub near: f64,
    pub far: f64,
}

/// `glLightModel`: global ambient, local viewer, two-sided lighting.
#[derive(Clone, Debug, PartialEq)]
pub struct LightModel {
    pub ambient: DVec3,
    pub local_viewer: bool,
    pub two_side: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    Raster,
    Hybrid,
    Raytrace,
    Auto,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shading {
    /// Gouraud: lit at the vertices, clamped to [0, 1], interpolated (OpenGL 1.x `GL_SMOOTH`).
    Vertex,
    /// Lit per fragment with the interpolated, renormalised normal.
    Pixel,
}

#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    pub mode: Mode,
    pub shading: Shading,
    pub shadows: bool,
    pub max_depth: u32,
    pub min_weight: f64,
}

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

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LightKind {
    Directional,
    Point,
    Spot,
}

/// One `[[light]]`, as written (before animation).
#[derive(Clone, Debug, PartialEq)]
pub struct Light {
    pub kind: LightKind,
    /// Point and spot lights.
    pub position: DVec3,
    /// Directional: the way the light travels; spot: the way it points. Unit length.
    pub direction: DVec3,
    pub ambient: DVec3,
    pub diffuse: DVec3,
    pub specular: DVec3,
    /// k0, k1, k2: not all zero, none negative.
    pub attenuation: DVec3,
    /// Spot half-angle in degrees, 0..=90.
    pub cutoff: f64,
    /// Spot exponent, 0..=128.
    pub exponent: f64,
    /// Spot: points it at this point at every time (replaces `direction`).
    pub aim_at: Option<DVec3>,
    pub motion: Option<Motion>,
}

/// A light at one instant: motion and aiming applied. This is what the light model (GPU and CPU
/// reference) consumes.
#[derive(Clone, Debug, PartialEq)]
pub struct PosedLight {
    pub kind: LightKind,
    pub position: DVec3,
    /// Unit length: directional, the way the light travels; spot, the way it points.
    pub direction: DVec3,
    pub ambient: DVec3,
    pub diffuse: DVec3,
    pub specular: DVec3,
    pub attenuation: DVec3,
    pub cutoff: f64,
    pub exponent: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    Linear,
    CatmullRom,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    Orbit {
        center: DVec3,
        /// Unit length.
        axis: DVec3,
        radius: f64,
        period: f64,
        /// Degrees.
        phase: f64,
    },
    Path {
        points: Vec<DVec3>,
        period: f64,
        interpolation: Interpolation,
        looped: bool,
    },
    Pendulum {
        pivot: DVec3,
        length: f64,
        /// Initial angle from the downward vertical, degrees (released at rest at t = 0).
        amplitude: f64,
        /// Unit normal of the swing plane.
        plane_normal: DVec3,
        damping: f64,
        gravity: f64,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fresnel {
    Schlick,
    Exact,
}

/// One `[[material]]` (or one from an MTL file, or the OpenGL default).
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    pub ambient: DVec3,
    pub diffuse: DVec3,
    pub specular: DVec3,
    /// 0..=10000.
    pub shininess: f64,
    pub emission: DVec3,
    /// Index into `Scene::materials` of the back faces' material (used when `two_side`).
    pub back: Option<usize>,
    pub reflectance: Option<DVec3>,
    pub ior: Option<DVec3>,
    pub kappa: Option<DVec3>,
    pub transparent: bool,
    pub transmittance: DVec3,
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

#[derive(Clone, Debug, PartialEq)]
pub enum Geometry {
    /// A Wavefront OBJ file, resolved against the scene's folder and loaded at parse time; the
    /// mesh's per-triangle materials index `Scene::materials` (its MTL materials were appended there).
    Mesh {
        path: PathBuf,
        mesh: std::sync::Arc<crate::scene::mesh::TriangleMesh>,
    },
    Sphere {
        center: DVec3,
        radius: f64,
        segments: u32,
    },
    Plane {
        center: DVec3,
        /// Unit length.
        normal: DVec3,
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
    pub translate: DVec3,
    pub rotate: DVec3,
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

#[derive(Clone, Debug, PartialEq)]
pub struct Object {
    pub geometry: Geometry,
    /// Index into `Scene::materials`; `None`: the mesh's MTL materials, or the OpenGL default.
    pub material: Option<usize>,
    pub transform: Transform,
}
