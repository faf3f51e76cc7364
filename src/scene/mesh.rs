//! Triangle meshes on the CPU, in double precision: what OBJ files, spheres and planes become.

use glam::DVec3;

/// An indexed triangle mesh. `normals` has one unit normal per position.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriangleMesh {
    /// Vertex positions.
    pub positions: Vec<DVec3>,
    /// One unit normal per position.
    pub normals: Vec<DVec3>,
    /// Counter-clockwise seen from the front (OpenGL's default `glFrontFace(GL_CCW)`).
    pub triangles: Vec<[u32; 3]>,
    /// Per triangle, an index into the owning material list; empty or `None`: the object's
    /// material (or the OpenGL default).
    pub materials: Vec<Option<u32>>,
}
