//! A lampa scene as fixed-function OpenGL state: the same world triangles (relative to the eye, as
//! lampa uploads them), the look-at rotation as modelview, gluPerspective's projection, and the
//! lights in eye coordinates. Shared by the OpenGL comparison test and the side-by-side benchmark.

use super::{Batch, GlFrame, GlLight, GlMaterial};
use glam::DVec3;
use lampa::scene::{self, camera, tessellate, LightKind};
use lampa::Scene;
use std::collections::BTreeMap;

pub fn rgba(v: DVec3, alpha: f32) -> [f32; 4] {
    let v = v.as_vec3();
    [v.x, v.y, v.z, alpha]
}

pub fn gl_material(m: &lampa::scene::Material) -> GlMaterial {
    assert!(m.shininess <= 128.0, "GL_SHININESS stops at 128");
    GlMaterial {
        ambient: rgba(m.ambient, 1.0),
        diffuse: rgba(m.diffuse, 1.0),
        specular: rgba(m.specular, 1.0),
        emission: rgba(m.emission, 1.0),
        shininess: m.shininess as f32,
    }
}

/// The fixed-function frame of `scene`: lampa's world triangles relative to the eye (as lampa
/// uploads them), the look-at rotation as modelview, gluPerspective's projection, and the lights
/// in eye coordinates.
pub fn gl_frame(
    scene: &Scene,
    world: &tessellate::WorldMesh,
    lights: &[scene::PosedLight],
) -> GlFrame {
    gl_frame_culling(scene, world, lights, &[])
}

/// [`gl_frame`] with the back faces of `culled_objects` left out and culled (in batches of their
/// own), as lampa's raster pass does for those its plan lists.
pub fn gl_frame_culling(
    scene: &Scene,
    world: &tessellate::WorldMesh,
    lights: &[scene::PosedLight],
    culled_objects: &[usize],
) -> GlFrame {
    let cam = &scene.camera;
    let (forward, _, up) = camera::basis(cam);
    let view = glam::dcamera::rh::view::look_to_mat4(DVec3::ZERO, forward, up);
    let aspect = f64::from(scene.output.width) / f64::from(scene.output.height);
    let projection = glam::dcamera::rh::proj::opengl::perspective(
        cam.fov_y.to_radians(),
        aspect,
        cam.near,
        cam.far,
    );

    let gl_lights = lights
        .iter()
        .map(|l| {
            let (position, spot_direction, spot_cutoff) = match l.kind {
                // GL's directional position is the direction toward the light.
                LightKind::Directional => (
                    rgba(view.transform_vector3(-l.direction), 0.0),
                    [0.0, 0.0, -1.0],
                    180.0,
                ),
                LightKind::Point => (
                    rgba(view.transform_point3(l.position - cam.eye), 1.0),
                    [0.0, 0.0, -1.0],
                    180.0,
                ),
                LightKind::Spot => (
                    rgba(view.transform_point3(l.position - cam.eye), 1.0),
                    view.transform_vector3(l.direction).as_vec3().to_array(),
                    l.cutoff as f32,
                ),
            };
            GlLight {
                ambient: rgba(l.ambient, 1.0),
                diffuse: rgba(l.diffuse, 1.0),
                specular: rgba(l.specular, 1.0),
                position,
                spot_direction,
                spot_cutoff,
                spot_exponent: l.exponent as f32,
                attenuation: l.attenuation.as_vec3().to_array(),
            }
        })
        .collect();

    // The triangles lampa's index buffer holds: its plan leaves out the back faces of the
    // culled objects that face away beyond doubt, and culls the rest of them on the GPU.
    let drawn = lampa::plan::drawn_triangles(world, culled_objects, cam.eye);
    let mut by_material: BTreeMap<(u32, bool), Vec<u32>> = BTreeMap::new();
    for (((tri, &m), &o), _) in world
        .triangles
        .iter()
        .zip(&world.triangle_material)
        .zip(&world.object)
        .zip(&drawn)
        .filter(|(_, &drawn)| drawn)
    {
        let cull = culled_objects.contains(&(o as usize));
        by_material
            .entry((m, cull))
            .or_default()
            .extend_from_slice(tri);
    }
    let batches = by_material
        .into_iter()
        .map(|((m, cull_back), indices)| {
            let front = &scene.materials[m as usize];
            let back = &scene.materials[front.back.unwrap_or(m as usize)];
            Batch {
                front: gl_material(front),
                back: gl_material(back),
                indices,
                cull_back,
            }
        })
        .collect();

    GlFrame {
        width: scene.output.width,
        height: scene.output.height,
        background: scene.output.background.as_vec3().to_array(),
        projection: projection.as_mat4().to_cols_array(),
        modelview: view.as_mat4().to_cols_array(),
        global_ambient: rgba(scene.lighting.ambient, 1.0),
        local_viewer: scene.lighting.local_viewer,
        two_side: scene.lighting.two_side,
        lights: gl_lights,
        positions: world
            .positions
            .iter()
            .map(|p| (*p - cam.eye).as_vec3().to_array())
            .collect(),
        normals: world
            .normals
            .iter()
            .map(|n| n.as_vec3().to_array())
            .collect(),
        batches,
    }
}
