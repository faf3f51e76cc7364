//! The scene: its typed form, the TOML format, meshes and animation. Knows nothing of Vulkan.

pub mod animation;
pub mod build;
pub mod builtin;
pub mod camera;
#[cfg(test)]
pub(crate) mod fixtures;
pub mod format;
pub mod mesh;
pub mod model;
pub mod obj;
pub mod teapot;
pub mod tessellate;
pub mod types;
mod validate;

pub use format::{load_scene, parse_scene, SceneError};
pub use mesh::TriangleMesh;
pub use types::*;

/// The largest scene file lampa reads: scene files are short text; 16 MiB leaves room for paths of
/// hundreds of thousands of points.
pub const MAX_SCENE_FILE_BYTES: u64 = 16 << 20;

/// The largest OBJ or MTL file lampa reads: 2 GiB is past what the scene's triangle cap
/// (2^25 triangles, about 1.5 GiB of OBJ text) can use.
pub const MAX_MESH_FILE_BYTES: u64 = 2 << 30;

/// Reads a whole file, but never more than `limit` bytes: a larger file, or one that never ends
/// (`/dev/zero`), is an error before it fills memory.
pub fn read_capped(path: &std::path::Path, limit: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
    file.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::other(format!(
            "the file is larger than lampa's limit of {} MiB",
            limit >> 20
        )));
    }
    Ok(bytes)
}
