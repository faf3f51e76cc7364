//! A captured frame: what the renderer reads back and what the CPU reference computes, so both go
//! through the same encoders and comparisons. A frame holds linear float radiance, or, when the
//! renderer's plan chose an 8-bit colour target for an 8-bit output (see
//! [`crate::plan::FrameOutput`]), the encoded 8-bit RGB that output stores, decoded to floats
//! only on demand.

use std::borrow::Cow;

use glam::Vec3;

use crate::scene::Encoding;

/// Linear RGB radiance, or encoded 8-bit RGB, row-major, top row first, `width * height` pixels.
///
/// Frames from [`crate::Renderer::new`] (the default [`crate::plan::FrameOutput::Float`]) and
/// from the reference are float frames: [`Frame::pixels`] holds every pixel. A frame from a
/// renderer planned for an 8-bit PNG or GIF is an 8-bit frame: [`Frame::rgb8`] holds its bytes
/// and `pixels` is empty; [`Frame::get`], [`Frame::linear`] and [`Frame::to_linear`] decode it,
/// and every encoder and comparison of this crate takes either kind.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Pixels per row.
    pub width: u32,
    /// Rows of pixels.
    pub height: u32,
    /// Linear RGB radiance (not clamped, not encoded), `width * height` entries, top row first;
    /// empty for an 8-bit frame (see [`Frame::rgb8`]).
    pub pixels: Vec<Vec3>,
    /// An 8-bit frame's bytes and their encoding.
    rgb8: Option<(Encoding, Vec<u8>)>,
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
        Frame::from_pixels(
            width,
            height,
            vec![Vec3::ZERO; width as usize * height as usize],
        )
    }

    /// A float frame of `pixels` (linear radiance, top row first; `width * height` of them for
    /// the encoders to accept it).
    pub fn from_pixels(width: u32, height: u32, pixels: Vec<Vec3>) -> Self {
        Frame {
            width,
            height,
            pixels,
            rgb8: None,
        }
    }

    /// A black 8-bit frame in `encoding`, or an error naming its size where the host cannot
    /// allocate it.
    pub fn try_new_rgb8(
        width: u32,
        height: u32,
        encoding: Encoding,
    ) -> Result<Self, HostMemoryError> {
        let count = width as usize * height as usize * 3;
        let mut bytes = Vec::new();
        bytes
            .try_reserve_exact(count)
            .map_err(|_| HostMemoryError {
                width,
                height,
                bytes: count as u64,
            })?;
        bytes.resize(count, 0);
        Ok(Frame {
            width,
            height,
            pixels: Vec::new(),
            rgb8: Some((encoding, bytes)),
        })
    }

    /// An 8-bit frame's encoding and its tightly packed RGB bytes (top row first), as a PNG
    /// stores them; `None` for a float frame.
    pub fn rgb8(&self) -> Option<(Encoding, &[u8])> {
        self.rgb8.as_ref().map(|(e, b)| (*e, b.as_slice()))
    }

    /// The bytes of an 8-bit frame, to be filled by the readback.
    pub(crate) fn rgb8_mut(&mut self) -> Option<&mut [u8]> {
        self.rgb8.as_mut().map(|(_, b)| b.as_mut_slice())
    }

    /// Whether this is an 8-bit frame.
    pub fn is_rgb8(&self) -> bool {
        self.rgb8.is_some()
    }

    /// The pixels as linear radiance: borrowed from a float frame, decoded from an 8-bit one
    /// (the inverse of its encoding, up to its quantisation).
    pub fn linear(&self) -> Cow<'_, [Vec3]> {
        match &self.rgb8 {
            None => Cow::Borrowed(&self.pixels),
            Some((encoding, bytes)) => {
                let table = crate::capture::decode_table(*encoding);
                Cow::Owned(
                    bytes
                        .chunks_exact(3)
                        .map(|c| {
                            Vec3::new(
                                table[usize::from(c[0])],
                                table[usize::from(c[1])],
                                table[usize::from(c[2])],
                            )
                        })
                        .collect(),
                )
            }
        }
    }

    /// This frame as a float frame: itself when it is one, else a decoded copy.
    pub fn to_linear(&self) -> Cow<'_, Frame> {
        if self.rgb8.is_none() {
            Cow::Borrowed(self)
        } else {
            Cow::Owned(Frame::from_pixels(
                self.width,
                self.height,
                self.linear().into_owned(),
            ))
        }
    }

    /// Tightly packed 8-bit RGB in `encoding`: borrowed from an 8-bit frame in that encoding,
    /// else encoded (see [`crate::capture::encode_rgb8`]).
    pub fn encoded_rgb8(&self, encoding: Encoding) -> Cow<'_, [u8]> {
        match &self.rgb8 {
            Some((e, bytes)) if *e == encoding => Cow::Borrowed(bytes),
            _ => Cow::Owned(crate::capture::encode_rgb8(self, encoding)),
        }
    }

    /// Pixels the frame holds: `width * height` unless it was built inconsistently.
    pub fn pixel_count(&self) -> usize {
        match &self.rgb8 {
            Some((_, bytes)) => bytes.len() / 3,
            None => self.pixels.len(),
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
        Ok(Frame::from_pixels(width, height, pixels))
    }

    /// The radiance at column `x` (below `width`), row `y` (row 0 at the top). Only the pixel index
    /// is checked: it panics past the last pixel, like slice indexing.
    pub fn get(&self, x: u32, y: u32) -> Vec3 {
        let i = y as usize * self.width as usize + x as usize;
        match &self.rgb8 {
            None => self.pixels[i],
            Some((encoding, bytes)) => {
                let c = &bytes[3 * i..3 * i + 3];
                let d = |v: u8| crate::capture::decode_channel(v, *encoding);
                Vec3::new(d(c[0]), d(c[1]), d(c[2]))
            }
        }
    }

    /// Sets the radiance at column `x` (below `width`), row `y` (row 0 at the top); panics past the
    /// last pixel.
    /// An 8-bit frame stores `value` encoded, as its encoder would.
    pub fn set(&mut self, x: u32, y: u32, value: Vec3) {
        let i = y as usize * self.width as usize + x as usize;
        match &mut self.rgb8 {
            None => self.pixels[i] = value,
            Some((encoding, bytes)) => {
                let rgb = crate::capture::encode_pixel(value, *encoding);
                bytes[3 * i..3 * i + 3].copy_from_slice(&rgb);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_8bit_frame_decodes_on_demand_and_encodes_what_is_set() {
        let mut f = Frame::try_new_rgb8(2, 1, Encoding::Srgb).unwrap();
        assert!(f.is_rgb8() && f.pixels.is_empty());
        f.set(1, 0, Vec3::new(1.0, 0.5, 0.0));
        assert_eq!(f.rgb8().unwrap().1, [0, 0, 0, 255, 188, 0]);
        let back = f.get(1, 0);
        assert_eq!(back.x, 1.0);
        assert!((back.y - 0.5).abs() < 0.005, "{back}");
        assert_eq!(f.linear()[1], back);
        let float = f.to_linear();
        assert!(!float.is_rgb8());
        assert_eq!(float.pixels.len(), 2);
        // The same bytes whether borrowed in the frame's encoding or encoded from its floats.
        assert_eq!(
            &*float.encoded_rgb8(Encoding::Srgb),
            &*f.encoded_rgb8(Encoding::Srgb)
        );
    }
}
