//! A captured frame in linear radiance: what the renderer reads back and what the CPU reference
//! computes, so both go through the same encoders and comparisons.

use glam::Vec3;

/// Linear RGB radiance, row-major, top row first, `width * height` pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Pixels per row.
    pub width: u32,
    /// Rows of pixels.
    pub height: u32,
    /// Linear RGB radiance (not clamped, not encoded), `width * height` entries, top row first.
    pub pixels: Vec<Vec3>,
}

/// A frame-sized buffer the host could not allocate (issue 15: a 4000x4000 frame under
/// `ulimit -v` aborted the process instead of failing).
#[derive(Debug, thiserror::Error)]
#[error("out of host memory: cannot allocate a {width}x{height} frame ({bytes} bytes)")]
pub struct HostMemoryError {
    /// Width of the frame that could not be allocated, in pixels.
    pub width: u32,
    /// Height of the frame that could not be allocated, in pixels.
    pub height: u32,
    /// Bytes the allocation asked for.
    pub bytes: u64,
}

impl Frame {
    /// A black frame. Aborts if the host has no memory for it, like any `Vec`: frame-sized
    /// buffers in the renderer use [`Frame::try_new`].
    pub fn new(width: u32, height: u32) -> Self {
        Frame {
            width,
            height,
            pixels: vec![Vec3::ZERO; width as usize * height as usize],
        }
    }

    /// A black frame, or an error naming its size where the host cannot allocate it.
    pub fn try_new(width: u32, height: u32) -> Result<Self, HostMemoryError> {
        let count = width as usize * height as usize;
        let error = || HostMemoryError {
            width,
            height,
            bytes: count as u64 * std::mem::size_of::<Vec3>() as u64,
        };
        let mut pixels = Vec::new();
        pixels.try_reserve_exact(count).map_err(|_| error())?;
        pixels.resize(count, Vec3::ZERO);
        Ok(Frame {
            width,
            height,
            pixels,
        })
    }

    /// The radiance at column `x` (below `width`), row `y` (row 0 at the top). Only the pixel index
    /// is checked: it panics past the last pixel, like slice indexing.
    pub fn get(&self, x: u32, y: u32) -> Vec3 {
        self.pixels[y as usize * self.width as usize + x as usize]
    }

    /// Sets the radiance at column `x` (below `width`), row `y` (row 0 at the top); panics past the
    /// last pixel.
    pub fn set(&mut self, x: u32, y: u32, value: Vec3) {
        let w = self.width as usize;
        self.pixels[y as usize * w + x as usize] = value;
    }
}
