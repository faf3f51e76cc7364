//! Scenes in code: SPEC's defaults as [`Default`], and constructors for lights, materials and
//! objects, so that a scene reads about as short in Rust as in TOML.
//!
//! ```
//! use lampa::{Light, Material, Object, Scene};
//!
//! let mut scene = Scene::default(); // SPEC's defaults: 800 x 600, camera at [0, 1, 5]
//! scene.output.width = 64;
//! scene.output.height = 48;
//! let red = scene.add_material(Material::phong("red", [0.8, 0.1, 0.1], [1.0; 3], 32.0));
//! let floor = scene.add_material(Material::diffuse("floor", [0.7; 3]));
//! scene.objects.push(Object::sphere([0.0, 1.0, 0.0], 1.0).with_material(red));
//! scene.objects.push(Object::plane([0.0; 3], [0.0, 1.0, 0.0], [10.0, 10.0]).with_material(floor));
//! scene.lights.push(Light::point([2.0, 4.0, 3.0]));
//! scene.validate()?;
//! # Ok::<(), lampa::Error>(())
//! ```

use std::path::Path;
use std::sync::Arc;

use glam::DVec3;

use super::mesh::TriangleMesh;
use super::types::*;

impl Default for Output {
    /// 800 x 600, one sample, sRGB, black background (SPEC section 2).
    fn default() -> Self {
        Output {
            width: 800,
            height: 600,
            samples: 1,
            encoding: Encoding::Srgb,
            background: DVec3::ZERO,
        }
    }
}

impl Default for Camera {
    /// SPEC's example camera (the file format has no default eye or target): eye `[0, 1, 5]`
    /// looking at the origin, up `+y`, `fov_y` 45 degrees, near 0.1, far 100.
    fn default() -> Self {
        Camera {
            eye: DVec3::new(0.0, 1.0, 5.0),
            target: DVec3::ZERO,
            up: DVec3::Y,
            fov_y: 45.0,
            near: 0.1,
            far: 100.0,
        }
    }
}

impl Default for LightModel {
    /// OpenGL's: global ambient 0.2, infinite viewer, one-sided.
    fn default() -> Self {
        LightModel {
            ambient: DVec3::splat(0.2),
            local_viewer: false,
            two_side: false,
        }
    }
}

impl Default for RenderSettings {
    /// Mode `auto`, per-pixel shading, no shadows, `max_depth` 5, `min_weight` 0.001.
    fn default() -> Self {
        RenderSettings {
            mode: Mode::Auto,
            shading: Shading::Pixel,
            shadows: false,
            max_depth: 5,
            min_weight: 0.001,
        }
    }
}

impl Default for Animation {
    /// Four seconds at 25 frames per second.
    fn default() -> Self {
        Animation {
            duration: 4.0,
            fps: 25.0,
        }
    }
}

impl Default for Scene {
    /// SPEC's defaults in every section, the camera of [`Camera::default`], and no lights,
    /// materials or objects.
    fn default() -> Self {
        Scene {
            source: None,
            output: Output::default(),
            camera: Camera::default(),
            lighting: LightModel::default(),
            render: RenderSettings::default(),
            animation: Animation::default(),
            lights: Vec::new(),
            materials: Vec::new(),
            objects: Vec::new(),
        }
    }
}

impl Scene {
    /// Appends `material` and returns its index, for [`Object::with_material`].
    pub fn add_material(&mut self, material: Material) -> usize {
        self.materials.push(material);
        self.materials.len() - 1
    }

    /// Parses a scene from TOML text, as if it were a file in the current folder: `mesh` paths
    /// are read from disk relative to it. [`parse_scene`](super::parse_scene) takes the file's
    /// path and a mesh loader of your own (such as [`obj::load`](super::obj::load)).
    ///
    /// ```
    /// let scene = lampa::Scene::from_toml_str(
    ///     "[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n[[light]]\ntype = \"point\"\nposition = [1, 2, 3]\n",
    /// )?;
    /// assert_eq!(scene.lights.len(), 1);
    /// # Ok::<(), lampa::Error>(())
    /// ```
    pub fn from_toml_str(text: &str) -> Result<Scene, crate::Error> {
        Ok(super::parse_scene(
            text,
            Path::new("scene.toml"),
            &super::obj::load_with_options,
        )?)
    }

    /// Reads, parses and validates the scene file at `path` (its meshes relative to its folder).
    pub fn load(path: impl AsRef<Path>) -> Result<Scene, crate::Error> {
        Ok(super::load_scene(path.as_ref())?)
    }

    /// The built-in room with its teapot (what `lampa render` draws without a scene file).
    pub fn room() -> Result<Scene, crate::Error> {
        Ok(super::builtin::default_scene()?)
    }

    /// Every light posed at time `t` (motion and aiming applied), in order: what
    /// [`Renderer::render_with_lights`](crate::Renderer::render_with_lights) takes.
    pub fn lights_at(&self, t: f64) -> Vec<PosedLight> {
        self.lights.iter().map(|l| l.pose(t)).collect()
    }
}

/// A unit vector along `d`, or `d` unchanged when it has no length (validation reports it).
fn unit(d: DVec3) -> DVec3 {
    d.try_normalize().unwrap_or(d)
}

impl Light {
    fn base(kind: LightKind, position: DVec3, direction: DVec3) -> Light {
        Light {
            kind,
            position,
            direction,
            ambient: DVec3::ZERO,
            diffuse: DVec3::ONE,
            specular: DVec3::ONE,
            attenuation: DVec3::X,
            cutoff: 30.0,
            exponent: 0.0,
            aim_at: None,
            motion: None,
        }
    }

    /// A white point light at `position`, unattenuated (SPEC's light defaults).
    pub fn point(position: impl Into<DVec3>) -> Light {
        Light::base(LightKind::Point, position.into(), DVec3::NEG_Z)
    }

    /// A white spot light at `position` pointing along `direction` (normalised here), with a
    /// half-angle of `cutoff` degrees (0 to 90) and exponent 0.
    pub fn spot(position: impl Into<DVec3>, direction: impl Into<DVec3>, cutoff: f64) -> Light {
        Light {
            cutoff,
            ..Light::base(LightKind::Spot, position.into(), unit(direction.into()))
        }
    }

    /// A white directional light travelling along `direction` (normalised here).
    pub fn directional(direction: impl Into<DVec3>) -> Light {
        Light::base(LightKind::Directional, DVec3::ZERO, unit(direction.into()))
    }

    /// The same light with diffuse and specular colour `colour`.
    pub fn with_colour(self, colour: impl Into<DVec3>) -> Light {
        let c = colour.into();
        Light {
            diffuse: c,
            specular: c,
            ..self
        }
    }

    /// The same light with its ambient term.
    pub fn with_ambient(self, ambient: impl Into<DVec3>) -> Light {
        Light {
            ambient: ambient.into(),
            ..self
        }
    }

    /// The same light with attenuation coefficients k0, k1, k2.
    pub fn with_attenuation(self, k: impl Into<DVec3>) -> Light {
        Light {
            attenuation: k.into(),
            ..self
        }
    }

    /// The same spot with exponent `exponent` (0 to 128).
    pub fn with_exponent(self, exponent: f64) -> Light {
        Light { exponent, ..self }
    }

    /// The same spot, aimed at `target` at every time (also its stored direction).
    pub fn aimed_at(self, target: impl Into<DVec3>) -> Light {
        let target = target.into();
        Light {
            direction: unit(target - self.position),
            aim_at: Some(target),
            ..self
        }
    }

    /// The same light, moved by `motion`.
    pub fn with_motion(self, motion: Motion) -> Light {
        Light {
            motion: Some(motion),
            ..self
        }
    }

    /// This light at time `t`: its motion and aiming applied.
    pub fn pose(&self, t: f64) -> PosedLight {
        super::animation::pose(self, t)
    }
}

impl From<&PosedLight> for Light {
    /// The light as posed, with no motion or aiming: a still light in that place.
    fn from(l: &PosedLight) -> Light {
        Light {
            kind: l.kind,
            position: l.position,
            direction: l.direction,
            ambient: l.ambient,
            diffuse: l.diffuse,
            specular: l.specular,
            attenuation: l.attenuation,
            cutoff: l.cutoff,
            exponent: l.exponent,
            aim_at: None,
            motion: None,
        }
    }
}

impl Material {
    /// A diffuse (Lambert) material of colour `diffuse`: ambient equal to it, no specular.
    pub fn diffuse(name: &str, diffuse: impl Into<DVec3>) -> Material {
        let d = diffuse.into();
        Material {
            ambient: d,
            diffuse: d,
            ..Material::opengl_default(name)
        }
    }

    /// A Phong-Blinn material: ambient and diffuse `diffuse`, specular `specular` with exponent
    /// `shininess` (0 to 10000).
    pub fn phong(
        name: &str,
        diffuse: impl Into<DVec3>,
        specular: impl Into<DVec3>,
        shininess: f64,
    ) -> Material {
        Material {
            specular: specular.into(),
            shininess,
            ..Material::diffuse(name, diffuse)
        }
    }

    /// A mirror reflecting the fraction `reflectance` (each 0 to 1) in the traced modes, dark
    /// grey in raster.
    pub fn mirror(name: &str, reflectance: impl Into<DVec3>) -> Material {
        Material {
            reflectance: Some(reflectance.into()),
            ..Material::phong(name, [0.05; 3], [1.0; 3], 128.0)
        }
    }

    /// A clear refractor of refractive index `ior` (Schlick's Fresnel) in the traced modes.
    pub fn glass(name: &str, ior: f64) -> Material {
        Material {
            ior: Some(DVec3::splat(ior)),
            transparent: true,
            ..Material::phong(name, [0.0; 3], [1.0; 3], 128.0)
        }
    }
}

impl Object {
    fn with_geometry(geometry: Geometry) -> Object {
        Object {
            geometry,
            material: None,
            transform: Transform::default(),
        }
    }

    /// A sphere of 64 segments (as the file's default) with the OpenGL default material.
    pub fn sphere(center: impl Into<DVec3>, radius: f64) -> Object {
        Object::with_geometry(Geometry::Sphere {
            center: center.into(),
            radius,
            segments: 64,
        })
    }

    /// A `size[0]` x `size[1]` rectangle facing `normal` (normalised here), one quad.
    pub fn plane(center: impl Into<DVec3>, normal: impl Into<DVec3>, size: [f64; 2]) -> Object {
        Object::with_geometry(Geometry::Plane {
            center: center.into(),
            normal: unit(normal.into()),
            size,
            segments: 1,
        })
    }

    /// Triangles given in code: one unit normal per position, counter-clockwise front faces.
    pub fn mesh(mesh: TriangleMesh) -> Object {
        Object::with_geometry(Geometry::Triangles(Arc::new(mesh)))
    }

    /// The geometry of a Wavefront OBJ file, loaded now (normals computed where it has none),
    /// drawn in one material: the object's [`with_material`](Object::with_material), or the
    /// OpenGL default. Its MTL materials are ignored: a scene file's `mesh` key keeps them.
    pub fn obj(path: impl AsRef<Path>) -> Result<Object, crate::Error> {
        let path = path.as_ref();
        let obj = super::obj::load(path).map_err(|e| {
            let message = format!("cannot load the mesh: {e}");
            super::SceneError::new(
                super::format::SceneErrorKind::Mesh(Box::new(e)),
                path,
                None,
                "",
                message,
            )
        })?;
        let mut mesh = obj.mesh;
        mesh.materials.clear();
        Ok(Object::with_geometry(Geometry::Mesh {
            path: path.to_path_buf(),
            mesh: Arc::new(mesh),
        }))
    }

    /// The same object drawn in material `index` of [`Scene::materials`].
    pub fn with_material(self, index: usize) -> Object {
        Object {
            material: Some(index),
            ..self
        }
    }

    /// The same object with its segments (spheres: slices; planes: divisions per side).
    pub fn with_segments(mut self, n: u32) -> Object {
        match &mut self.geometry {
            Geometry::Sphere { segments, .. } | Geometry::Plane { segments, .. } => *segments = n,
            Geometry::Mesh { .. } | Geometry::Triangles(_) => {}
        }
        self
    }

    /// The same object with its transform.
    pub fn with_transform(self, transform: Transform) -> Object {
        Object { transform, ..self }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::format::SceneErrorKind;

    fn sphere_on_plane() -> Scene {
        let mut scene = Scene::default();
        let red = scene.add_material(Material::phong("red", [0.8, 0.1, 0.1], [1.0; 3], 32.0));
        scene
            .objects
            .push(Object::sphere([0.0, 1.0, 0.0], 1.0).with_material(red));
        scene
            .objects
            .push(Object::plane([0.0; 3], [0.0, 2.0, 0.0], [10.0, 10.0]));
        scene.lights.push(Light::point([2.0, 4.0, 3.0]));
        scene
            .lights
            .push(Light::spot([0.0, 4.0, 0.0], [0.0, -3.0, 0.0], 25.0).with_exponent(8.0));
        scene.lights.push(Light::directional([1.0, -1.0, 0.0]));
        scene
    }

    #[test]
    fn defaults_match_the_file_formats() {
        let parsed = crate::scene::parse_scene(
            "[camera]\neye = [0, 1, 5]\ntarget = [0, 0, 0]\n",
            Path::new("x.toml"),
            &crate::scene::obj::load_with_options,
        )
        .expect("valid");
        let built = Scene::default();
        assert_eq!(built.output, parsed.output);
        assert_eq!(built.camera, parsed.camera);
        assert_eq!(built.lighting, parsed.lighting);
        assert_eq!(built.render, parsed.render);
        assert_eq!(built.animation, parsed.animation);
    }

    #[test]
    fn a_scene_built_in_code_validates() {
        let scene = sphere_on_plane();
        scene.validate().expect("valid");
        assert_eq!(scene.lights[1].direction, DVec3::NEG_Y, "normalised");
    }

    #[test]
    fn every_file_scene_validates_as_built() {
        // The round trip must accept whatever the loader produced, meshes and MTL materials too.
        let room = Scene::room().expect("room");
        room.validate().expect("the room validates");
        for entry in std::fs::read_dir("assets/scenes").expect("scenes folder") {
            let path = entry.expect("entry").path();
            if path.extension().is_some_and(|e| e == "toml") {
                if let Ok(scene) = Scene::load(&path) {
                    scene
                        .validate()
                        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                }
            }
        }
    }

    /// Each bad value of issue 14 (and a few more) is an error at its field path, in the
    /// wording of the scene file's.
    #[test]
    fn bad_values_in_code_are_located_errors() {
        type Edit = fn(&mut Scene);
        let cases: &[(Edit, &str, &str)] = &[
            (|s| s.output.width = 0, "output.width", "output.width = 0 is out of range: allowed 1 to 65536 (pixels)"),
            (|s| s.output.samples = 3, "output.samples", "allowed 1, 2, 4 or 8"),
            (|s| s.objects[0].material = Some(7), "object[0].material", "object[0].material = 7 names no material: the scene has 1 materials (indices 0 to 0)"),
            (|s| s.lights[1].cutoff = 120.0, "light[1].cutoff", "is out of range: allowed 0 to 90 (degrees)"),
            (|s| s.lights[0].position.y = f64::NAN, "light[0].position[1]", "not a finite number"),
            (|s| s.camera.fov_y = 0.0, "camera.fov_y", "camera.fov_y = 0.0 is out of range: allowed 0.01 or more, less than 180"),
            (|s| s.lights[0].position.x = 1e38, "light[0].position[0]", "single precision"),
            (|s| s.lights[0].attenuation = DVec3::ZERO, "light[0].attenuation", ""),
            (|s| s.camera.target = s.camera.eye, "camera.target", "the same point as camera.eye"),
            (|s| s.lights[2].direction = DVec3::new(0.0, -2.0, 0.0), "light[2].direction", "must be unit length"),
            (|s| s.lights[2].direction = DVec3::ZERO, "light[2].direction", "zero length"),
            (|s| s.materials[0].back = Some(3), "material[0].back", "names no material"),
            (|s| s.materials[0].shininess = -1.0, "material[0].shininess", "allowed 0 to 10000"),
            (|s| s.objects[0] = Object::sphere([0.0; 3], 0.0), "object[0].sphere.radius", "allowed more than 0"),
            (|s| s.lights[2].motion = Some(Motion::Orbit { center: DVec3::ZERO, axis: DVec3::Y, radius: 1.0, period: 1.0, phase: 0.0 }), "light[2].motion", "not allowed on a directional light"),
        ];
        for (edit, key, fragment) in cases {
            let mut scene = sphere_on_plane();
            edit(&mut scene);
            let e = scene.validate().expect_err(key);
            assert_eq!(e.key(), Some(*key), "{e}");
            assert!(e.to_string().contains(fragment), "{e} lacks {fragment:?}");
            assert!(e.to_string().starts_with("scene built in code: "), "{e}");
            assert_eq!(e.line(), None);
            let error = crate::Error::from(e);
            assert_eq!(error.exit_code(), 2, "bad input");
        }
    }

    #[test]
    fn bad_meshes_in_code_are_located_errors() {
        let triangle = TriangleMesh {
            positions: vec![DVec3::ZERO, DVec3::X, DVec3::Y],
            normals: vec![DVec3::Z; 3],
            triangles: vec![[0, 1, 2]],
            materials: Vec::new(),
        };
        let mut scene = sphere_on_plane();
        scene.objects.push(Object::mesh(triangle.clone()));
        scene.validate().expect("a good mesh");
        type Edit = fn(&mut TriangleMesh);
        let cases: &[(Edit, &str)] = &[
            (
                |m| m.triangles[0] = [0, 1, 3],
                "object[2].triangles.triangles",
            ),
            (
                |m| {
                    m.normals.pop();
                },
                "object[2].triangles.normals",
            ),
            (
                |m| m.positions[1].x = f64::INFINITY,
                "object[2].triangles.positions[1]",
            ),
            (
                |m| m.materials = vec![Some(5)],
                "object[2].triangles.materials[0]",
            ),
            (|m| m.positions[1].x = 1e39, "object[2].mesh"),
        ];
        for (edit, key) in cases {
            let mut mesh = triangle.clone();
            edit(&mut mesh);
            let mut scene = sphere_on_plane();
            scene.objects.push(Object::mesh(mesh));
            let e = scene.validate().expect_err(key);
            assert_eq!(e.key(), Some(*key), "{e}");
            assert!(!matches!(e.kind(), SceneErrorKind::Io(_)));
        }
    }
}
