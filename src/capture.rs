//! Frame capture: encoding linear radiance to 8-bit or float pixels, and writing PNG, EXR and GIF
//! files whole or not at all (SPEC section 1).
//!
//! Every file is written into a temporary file in the target's own folder, flushed, synced and
//! then renamed over the target. A rename within one folder is atomic, so a reader (or a crash)
//! sees either the old file or the complete new one, never a truncated image, and a run that fails
//! part-way leaves the previous good file untouched.
//!
//! A temporary file is named `.NAME.XXXXXX.tmp` for a target named NAME (six random letters and
//! digits): hidden, and ending in `.tmp`, so that no glob or frame pattern such as
//! `frames/room_*.png` or ffmpeg's `room_%04d.png` mistakes one for a frame. It is deleted when its
//! write fails or is dropped; one left by a killed process (SIGKILL, a power cut) is found again by
//! [`temporary_target`] and removed by [`remove_stale_temporaries`]. An output that is a symbolic
//! link is written through to the file it points at, as editors do, and stays a link.

use std::fmt::Write as _;
use std::io::{self, BufWriter, Cursor, Write};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, PoisonError};

use image::ImageEncoder;
use tempfile::NamedTempFile;

use crate::frame::Frame;
use crate::scene::Encoding;

/// The output file types lampa writes, as listed in error messages.
const ALLOWED_OUTPUTS: &str = ".png (8-bit, encoded), .exr (linear float) or .gif (animation)";

/// Why a frame could not be written. Each message names the file and says what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The output's folder does not exist (lampa creates no folders).
    #[error("cannot write {}: the folder {} does not exist; create it first or choose another output path", .path.display(), .folder.display())]
    MissingFolder {
        /// The file to be written.
        path: PathBuf,
        /// Its parent folder, which is missing.
        folder: PathBuf,
    },

    /// A component of the output's folder is a file.
    #[error("cannot write {}: {} is a file, not a folder; choose an output path inside a folder", .path.display(), .folder.display())]
    NotAFolder {
        /// The file to be written.
        path: PathBuf,
        /// The parent that is a file.
        folder: PathBuf,
    },

    /// The output path names a folder.
    #[error("cannot write {}: it is a folder; give a file name ending in .png, .exr or .gif", .path.display())]
    IsAFolder {
        /// The folder given as output.
        path: PathBuf,
    },

    /// The output's folder does not allow writing.
    #[error("cannot write {}: permission denied ({source}); choose a folder you can write to", .path.display())]
    NotWritable {
        /// The file to be written.
        path: PathBuf,
        /// The operating system's error.
        source: io::Error,
    },

    /// The file system ran out of space while writing.
    #[error("cannot write {}: the disk is full ({source}); free some space or write somewhere else", .path.display())]
    DiskFull {
        /// The file being written (its temporary file is removed).
        path: PathBuf,
        /// The operating system's error.
        source: io::Error,
    },

    /// Any other I/O failure while writing.
    #[error("cannot write {}: {source}", .path.display())]
    Io {
        /// The file being written.
        path: PathBuf,
        /// The operating system's error.
        source: io::Error,
    },

    /// The encoder refused the frame.
    #[error("cannot encode {} as {format}: {reason}", .path.display())]
    Encode {
        /// The file being written.
        path: PathBuf,
        /// The format encoded to, as messages name it (`PNG`, `GIF`).
        format: &'static str,
        /// The encoder's message.
        reason: String,
    },

    /// Issue 15: an encoding buffer the host could not allocate aborted the process.
    #[error("cannot write {}: out of host memory for its {bytes}-byte encoding buffer; try a smaller image", .path.display())]
    OutOfMemory {
        /// The file being written.
        path: PathBuf,
        /// Bytes of the buffer that could not be allocated.
        bytes: u64,
    },

    /// The output's extension is not one lampa writes.
    #[error("cannot write {}: {what}; use {ALLOWED_OUTPUTS}", .path.display())]
    UnsupportedFormat {
        /// The output path.
        path: PathBuf,
        /// Why it cannot be written as one image (no extension, an unknown one, or a GIF).
        what: String,
    },

    /// A GIF frame's sides are 16-bit: the frame is too large (or empty) for GIF.
    #[error("cannot write {}: a GIF frame must be 1 to 65535 pixels on each side, not {width}x{height}; choose a smaller --width/--height or write PNG frames", .path.display())]
    GifSize {
        /// The GIF being written.
        path: PathBuf,
        /// The frame's width in pixels.
        width: u32,
        /// The frame's height in pixels.
        height: u32,
    },

    /// An output path's `{frame}` placeholder is malformed.
    #[error("output path {template:?}: {reason}; write {{frame}} or {{frame:0N}} (N digits, zero-padded), e.g. frames/room_{{frame:04}}.png")]
    BadTemplate {
        /// The output path as given.
        template: String,
        /// What is wrong with its placeholder.
        reason: String,
    },

    /// A file name (or one component of the path) is longer than file systems allow, counting the
    /// temporary file's suffix.
    #[error("cannot write {}: {what} is {bytes} bytes long; allowed are {max} (file systems allow {NAME_MAX} bytes a name, and lampa writes through a temporary file whose name is {TEMP_NAME_EXTRA} bytes longer than the file's); choose a shorter name", .path.display())]
    NameTooLong {
        /// The file to be written.
        path: PathBuf,
        /// Which part is too long (the file name, or a folder's).
        what: &'static str,
        /// Its length in bytes.
        bytes: usize,
        /// The most bytes it may have.
        max: usize,
    },
}

impl CaptureError {
    /// Whether the user asked for something impossible (an unknown extension, a bad `{frame}`
    /// template, a GIF too large: exit status 2) rather than the system failing them (a missing
    /// or unwritable folder, a full disk, an encoder failure: exit status 1, as the faults of
    /// SPEC section 1 are sorted).
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            CaptureError::UnsupportedFormat { .. }
                | CaptureError::BadTemplate { .. }
                | CaptureError::GifSize { .. }
                | CaptureError::NameTooLong { .. }
        )
    }
}

/// The kind of file an output path asks for, from its extension (case-insensitive).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputKind {
    /// 8-bit RGB, encoded per `output.encoding`.
    Png,
    /// Linear 32-bit float RGB radiance, neither encoded nor clamped.
    Exr,
    /// An animation of all requested frames.
    Gif,
}

/// Which kind of file `path` names, by its extension (`.png`, `.exr`, `.gif`, any case).
pub fn output_kind(path: &Path) -> Result<OutputKind, CaptureError> {
    let ext = path.extension().and_then(|e| e.to_str());
    match ext.map(str::to_ascii_lowercase).as_deref() {
        Some("png") => Ok(OutputKind::Png),
        Some("exr") => Ok(OutputKind::Exr),
        Some("gif") => Ok(OutputKind::Gif),
        Some(other) => Err(CaptureError::UnsupportedFormat {
            path: path.to_path_buf(),
            what: format!("lampa does not write .{other} files"),
        }),
        None => Err(CaptureError::UnsupportedFormat {
            path: path.to_path_buf(),
            what: "the file name has no extension to choose the format".into(),
        }),
    }
}

/// The sRGB transfer function (IEC 61966-2-1), linear [0, 1] to encoded [0, 1]. Evaluated in
/// double precision so that values near a rounding boundary round the same way everywhere.
fn srgb_oetf(linear: f64) -> f64 {
    if linear <= 0.003_130_8 {
        12.92 * linear
    } else {
        1.055 * linear.powf(1.0 / 2.4) - 0.055
    }
}

/// Inverse of [`srgb_oetf`]: encoded [0, 1] to linear [0, 1].
pub(crate) fn srgb_eotf(encoded: f64) -> f64 {
    if encoded <= 0.040_45 {
        encoded / 12.92
    } else {
        ((encoded + 0.055) / 1.055).powf(2.4)
    }
}

/// One channel to 8 bits. NaN becomes 0 because `clamp` would pass it through and the `as` cast
/// would then silently give 0 anyway; doing it explicitly keeps that a decision, not an accident.
fn encode_channel(value: f32, encoding: Encoding) -> u8 {
    if value.is_nan() {
        return 0;
    }
    let clamped = f64::from(value).clamp(0.0, 1.0);
    let encoded = match encoding {
        Encoding::Srgb => srgb_oetf(clamped),
        Encoding::Linear => clamped,
    };
    (encoded * 255.0).round() as u8
}

/// Decodes one 8-bit channel back to linear radiance: the inverse of the encoding, up to
/// quantisation. Used to read golden PNGs and to quantise a frame the way a PNG would store it.
pub(crate) fn decode_channel(value: u8, encoding: Encoding) -> f32 {
    let encoded = f64::from(value) / 255.0;
    let linear = match encoding {
        Encoding::Srgb => srgb_eotf(encoded),
        Encoding::Linear => encoded,
    };
    linear as f32
}

/// One pixel encoded to 8-bit RGB as [`encode_rgb8`] encodes it.
pub(crate) fn encode_pixel(value: glam::Vec3, encoding: Encoding) -> [u8; 3] {
    let encoder = Encoder8::get(encoding);
    [
        encoder.encode(value.x),
        encoder.encode(value.y),
        encoder.encode(value.z),
    ]
}

/// [`decode_channel`] for every 8-bit value, computed once per encoding.
pub(crate) fn decode_table(encoding: Encoding) -> &'static [f32; 256] {
    static SRGB: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    static LINEAR: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    let table = || std::array::from_fn(|v| decode_channel(v as u8, encoding));
    match encoding {
        Encoding::Srgb => SRGB.get_or_init(table),
        Encoding::Linear => LINEAR.get_or_init(table),
    }
}

/// Encodes a frame to tightly packed 8-bit RGB, top row first, as a PNG stores it.
///
/// - [`Encoding::Srgb`]: each channel is clamped to [0, 1], passed through the exact piecewise sRGB
///   transfer function (`12.92 x` up to 0.0031308, else `1.055 x^(1/2.4) - 0.055`) and rounded to the
///   nearest of 0..=255.
/// - [`Encoding::Linear`]: each channel is clamped to [0, 1] and `x * 255` is rounded, as the OpenGL
///   fixed-function pipeline writes it.
///
/// NaN encodes as 0 and +/- infinity clamp like any other value; this never panics. It encodes the
/// pixels the frame holds, so a frame whose pixel count disagrees with its size gives a buffer of the
/// wrong length (the writers below check for that and report it).
///
/// The result is exactly what the f64 rule above gives for every f32, at the cost of two table
/// reads per channel rather than an f64 power (the private `Encoder8` says how).
///
/// An 8-bit frame in `encoding` gives its own bytes; in the other encoding, its pixels are
/// decoded and encoded again.
pub fn encode_rgb8(frame: &Frame, encoding: Encoding) -> Vec<u8> {
    let mut out = Vec::new();
    encode_rgb8_into(frame, encoding, &mut out);
    out
}

/// [`encode_rgb8`] into `out`, which is cleared first and keeps its allocation.
fn encode_rgb8_into(frame: &Frame, encoding: Encoding, out: &mut Vec<u8>) {
    out.clear();
    match frame.rgb8() {
        Some((e, bytes)) if e == encoding => out.extend_from_slice(bytes),
        Some(_) => {
            let linear = frame.linear();
            encode_pixels_into(&linear, encoding, out);
        }
        None => encode_pixels_into(&frame.pixels, encoding, out),
    }
}

fn encode_pixels_into(pixels: &[glam::Vec3], encoding: Encoding, out: &mut Vec<u8>) {
    let encoder = Encoder8::get(encoding);
    out.resize(pixels.len() * 3, 0);
    for (rgb, p) in out.chunks_exact_mut(3).zip(pixels) {
        rgb[0] = encoder.encode(p.x);
        rgb[1] = encoder.encode(p.y);
        rgb[2] = encoder.encode(p.z);
    }
}

/// [`encode_channel`] without evaluating it. The encoding is a non-decreasing step function of the
/// value, so it is fixed by the 255 values where it steps up: `steps[k]` is the bit pattern of the
/// smallest f32 that encodes to at least k, found once by bisection over the bit patterns of
/// [0, 1] (which order as the values do). A value encodes to the number of steps at or below it.
/// To find that count without a search, `start[b >> START_SHIFT]` holds the code of the first
/// value in each run of 2^15 bit patterns; a run spans at most 0.4% of its values, less than one
/// step of either encoding anywhere in [0, 1] (the tests check every run), so one comparison with
/// the next step finishes it, without a branch.
struct Encoder8 {
    /// `steps[256]` is past every f32 below 1, so the comparison needs no bounds test.
    steps: [u32; 257],
    start: Vec<u8>,
}

const START_SHIFT: u32 = 15;
const ONE_BITS: u32 = 0x3F80_0000;

impl Encoder8 {
    fn get(encoding: Encoding) -> &'static Encoder8 {
        static SRGB: std::sync::OnceLock<Encoder8> = std::sync::OnceLock::new();
        static LINEAR: std::sync::OnceLock<Encoder8> = std::sync::OnceLock::new();
        match encoding {
            Encoding::Srgb => SRGB.get_or_init(|| Encoder8::new(Encoding::Srgb)),
            Encoding::Linear => LINEAR.get_or_init(|| Encoder8::new(Encoding::Linear)),
        }
    }

    fn new(encoding: Encoding) -> Encoder8 {
        let code = |bits: u32| encode_channel(f32::from_bits(bits), encoding);
        let mut steps = [u32::MAX; 257];
        for (k, step) in steps.iter_mut().enumerate().take(256).skip(1) {
            // The smallest pattern in [0, 1.0] whose code is at least k (1.0 encodes to 255).
            let (mut lo, mut hi) = (0u32, ONE_BITS);
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if usize::from(code(mid)) >= k {
                    hi = mid;
                } else {
                    lo = mid + 1;
                }
            }
            *step = lo;
        }
        steps[0] = 0;
        let start = (0..=ONE_BITS >> START_SHIFT)
            .map(|run| code(run << START_SHIFT))
            .collect();
        Encoder8 { steps, start }
    }

    #[inline]
    fn encode(&self, value: f32) -> u8 {
        let bits = value.to_bits();
        if bits < ONE_BITS {
            // 0 <= value < 1 (+0 and positive subnormals included).
            let code = self.start[(bits >> START_SHIFT) as usize];
            code + u8::from(bits >= self.steps[usize::from(code) + 1])
        } else if value >= 1.0 {
            255
        } else {
            // Negative (-0 included) or NaN.
            0
        }
    }
}

/// Writes `frame` as an 8-bit RGB PNG, encoded per `encoding`, whole or not at all.
pub fn write_png(path: &Path, frame: &Frame, encoding: Encoding) -> Result<(), CaptureError> {
    PngBuffers::default().write(path, frame, encoding)
}

/// The bytes `write_png` would write, kept in memory (for callers that store or time them).
pub fn encode_png(frame: &Frame, encoding: Encoding) -> Result<Vec<u8>, CaptureError> {
    let mut buffers = PngBuffers::default();
    buffers.encode(frame, encoding)?;
    Ok(buffers.png)
}

/// PNG encoding that keeps its frame-sized buffers (the packed RGB of a float frame, the encoded
/// file) from one frame to the next, so a frame loop allocates them once: `lampa render`'s and
/// `lampa bench`'s. An 8-bit frame in the output's encoding is compressed straight from its
/// bytes.
#[derive(Default)]
pub struct PngBuffers {
    rgb: Vec<u8>,
    png: Vec<u8>,
}

impl PngBuffers {
    /// Encodes `frame` (per `encoding`) and returns the PNG's bytes, valid until the next call.
    pub fn encode(&mut self, frame: &Frame, encoding: Encoding) -> Result<&[u8], CaptureError> {
        self.encode_for(Path::new("(in memory)"), frame, encoding)?;
        Ok(&self.png)
    }

    /// Writes `frame` as [`write_png`] does, reusing the buffers.
    pub fn write(
        &mut self,
        path: &Path,
        frame: &Frame,
        encoding: Encoding,
    ) -> Result<(), CaptureError> {
        self.encode_for(path, frame, encoding)?;
        write_atomically(path, &self.png)
    }

    /// `path` names the target in errors.
    fn encode_for(
        &mut self,
        path: &Path,
        frame: &Frame,
        encoding: Encoding,
    ) -> Result<(), CaptureError> {
        check_frame(path, "PNG", frame)?;
        let rgb = match frame.rgb8() {
            Some((e, bytes)) if e == encoding => bytes,
            _ => {
                let needed = frame.pixel_count() * 3;
                self.rgb
                    .try_reserve_exact(needed.saturating_sub(self.rgb.len()))
                    .map_err(|_| CaptureError::OutOfMemory {
                        path: path.to_path_buf(),
                        bytes: needed as u64,
                    })?;
                encode_rgb8_into(frame, encoding, &mut self.rgb);
                &self.rgb
            }
        };
        png_into(path, frame.width, frame.height, rgb, &mut self.png)
    }
}

/// An empty buffer with room for `count` elements, or the error that says the host has none.
fn reserve<T>(path: &Path, count: usize) -> Result<Vec<T>, CaptureError> {
    let mut buffer = Vec::new();
    buffer
        .try_reserve_exact(count)
        .map_err(|_| CaptureError::OutOfMemory {
            path: path.to_path_buf(),
            bytes: (count * std::mem::size_of::<T>()) as u64,
        })?;
    Ok(buffer)
}

/// Tightly packed 8-bit RGB (top row first) as PNG bytes, compressed as [`write_png`] compresses.
pub fn encode_png_rgb8(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, CaptureError> {
    let mut bytes = Vec::new();
    png_into(Path::new("(in memory)"), width, height, rgb, &mut bytes)?;
    Ok(bytes)
}

/// Writes already-encoded, tightly packed 8-bit RGB as a PNG, whole or not at all: for images that
/// are not radiance, such as the colour-mapped ꟻLIP error map.
pub(crate) fn write_png_rgb8(
    path: &Path,
    width: u32,
    height: u32,
    rgb: &[u8],
) -> Result<(), CaptureError> {
    let mut bytes = Vec::new();
    png_into(path, width, height, rgb, &mut bytes)?;
    write_atomically(path, &bytes)
}

/// Compresses `rgb` as a PNG into `bytes` (cleared first; its allocation is kept).
fn png_into(
    path: &Path,
    width: u32,
    height: u32,
    rgb: &[u8],
    bytes: &mut Vec<u8>,
) -> Result<(), CaptureError> {
    if width == 0 || height == 0 || rgb.len() as u64 != u64::from(width) * u64::from(height) * 3 {
        return Err(CaptureError::Encode {
            path: path.to_path_buf(),
            format: "PNG",
            reason: format!(
                "{} bytes do not make a {width}x{height} RGB image",
                rgb.len()
            ),
        });
    }
    bytes.clear();
    // Fast deflate with the Sub filter on every row. The default adaptive filter tries all five
    // filters per row to pick one: for a 1280x720 render here it took 12 ms where Sub takes 2.7
    // (Paeth 3.5), for a file 2.5% larger (345 904 against 354 449 bytes; Paeth 347 920).
    image::codecs::png::PngEncoder::new_with_quality(
        &mut *bytes,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    )
    .write_image(rgb, width, height, image::ExtendedColorType::Rgb8)
    .map_err(|e| encode_error(path, "PNG", e))
}

/// Writes `frame` as an OpenEXR file of linear 32-bit float RGB: the radiance exactly as computed,
/// with no encoding and no clamping (values above 1, and NaN or infinity if the renderer made them,
/// are stored as they are), whole or not at all.
pub fn write_exr(path: &Path, frame: &Frame) -> Result<(), CaptureError> {
    check_frame(path, "EXR", frame)?;
    let pixels = frame.linear();
    let mut floats: Vec<u8> = reserve(path, pixels.len() * 12)?;
    floats.extend(
        pixels
            .iter()
            .flat_map(|p| p.to_array())
            .flat_map(f32::to_ne_bytes),
    );
    // Encoding into memory first keeps encoder failures apart from I/O failures, so a full disk is
    // reported as a full disk rather than as whatever the EXR encoder calls it.
    let mut bytes = Cursor::new(Vec::new());
    image::codecs::openexr::OpenExrEncoder::new(&mut bytes)
        .write_image(
            &floats,
            frame.width,
            frame.height,
            image::ExtendedColorType::Rgb32F,
        )
        .map_err(|e| encode_error(path, "EXR", e))?;
    write_atomically(path, bytes.get_ref())
}

/// Writes a single frame to `path`, choosing the format by extension: `.png` (encoded per
/// `encoding`) or `.exr` (linear float; `encoding` is ignored). A `.gif` is an animation and is
/// written with [`GifWriter`]; any other extension is an error.
pub fn write_image(path: &Path, frame: &Frame, encoding: Encoding) -> Result<(), CaptureError> {
    match output_kind(path)? {
        OutputKind::Png => write_png(path, frame, encoding),
        OutputKind::Exr => write_exr(path, frame),
        OutputKind::Gif => Err(CaptureError::UnsupportedFormat {
            path: path.to_path_buf(),
            what: "a .gif is an animation and is written frame by frame with GifWriter, not as a single image".into(),
        }),
    }
}

/// The GIF frame delay for an animation at `fps` frames per second, in the centiseconds GIF
/// stores: `100 / fps` rounded to the nearest whole centisecond, and at least 2.
///
/// 25 fps (4 cs) and 50 fps (2 cs) are exact; 30 fps becomes 3 cs (33.3 fps) and 24 fps 4 cs
/// (25 fps), because GIF cannot store anything finer. The floor of 2 cs is there because browsers
/// and most viewers replace a delay of 0 or 1 cs with 10 cs, which would play a fast animation five
/// times too slowly. A non-finite or non-positive `fps` gives the slowest delay, 65535 cs.
pub fn gif_delay_centiseconds(fps: f64) -> u16 {
    if !(fps.is_finite() && fps > 0.0) {
        return u16::MAX;
    }
    (100.0 / fps).round().clamp(2.0, f64::from(u16::MAX)) as u16
}

/// Streams frames into an animated GIF (looping forever). The file appears at `path` only when
/// [`GifWriter::finish`] succeeds; until then the frames go to a temporary file beside it, and
/// dropping the writer without finishing (an error, a panic, an interrupted render) deletes that
/// file and leaves any existing file at `path` untouched.
///
/// Each frame is encoded to sRGB or linear 8-bit per the given [`Encoding`] and quantised to its
/// own 256-colour palette with NeuQuant (the `gif` crate's, at speed 10: a good compromise between
/// banding and time; a 400x300 frame takes tens of milliseconds in an optimised build).
pub struct GifWriter {
    path: PathBuf,
    width: u16,
    height: u16,
    delay: u16,
    frames: u32,
    encoder: gif::Encoder<BufWriter<Temporary>>,
}

/// NeuQuant sampling factor for [`gif::Frame::from_rgb_speed`] (1 = best, 30 = fastest). At 10 a
/// 400x300 frame quantises in about 40 ms here; `lampa bench` and `--frames` renders show the cost
/// (speed is measured, not asserted in tests).
const GIF_QUANTISER_SPEED: i32 = 10;

impl GifWriter {
    /// Starts an animation of `width` x `height` frames (each 1..=65535, GIF's limit), shown
    /// `delay_centiseconds` each (see [`gif_delay_centiseconds`] to get it from a frame rate).
    pub fn create(
        path: &Path,
        width: u32,
        height: u32,
        delay_centiseconds: u16,
    ) -> Result<GifWriter, CaptureError> {
        let (Ok(w @ 1..), Ok(h @ 1..)) = (u16::try_from(width), u16::try_from(height)) else {
            return Err(CaptureError::GifSize {
                path: path.to_path_buf(),
                width,
                height,
            });
        };
        let path = &resolve_links(path)?;
        let file = create_temp(path)?;
        let encoder = gif::Encoder::new(BufWriter::new(file), w, h, &[])
            .and_then(|mut e| e.set_repeat(gif::Repeat::Infinite).map(|()| e))
            .map_err(|e| gif_error(path, e))?;
        Ok(GifWriter {
            path: path.to_path_buf(),
            width: w,
            height: h,
            delay: delay_centiseconds,
            frames: 0,
            encoder,
        })
    }

    /// Starts an animation at `fps` frames per second; the delay is rounded as
    /// [`gif_delay_centiseconds`] documents.
    pub fn create_with_fps(
        path: &Path,
        width: u32,
        height: u32,
        fps: f64,
    ) -> Result<GifWriter, CaptureError> {
        Self::create(path, width, height, gif_delay_centiseconds(fps))
    }

    /// Encodes and appends one frame, which must have the size given to [`GifWriter::create`].
    pub fn add_frame(&mut self, frame: &Frame, encoding: Encoding) -> Result<(), CaptureError> {
        check_frame(&self.path, "GIF", frame)?;
        if (frame.width, frame.height) != (u32::from(self.width), u32::from(self.height)) {
            return Err(CaptureError::Encode {
                path: self.path.clone(),
                format: "GIF",
                reason: format!(
                    "frame {} is {}x{} but the animation is {}x{}; every frame must have the same size",
                    self.frames, frame.width, frame.height, self.width, self.height
                ),
            });
        }
        let rgb = frame.encoded_rgb8(encoding);
        let mut gif_frame =
            gif::Frame::from_rgb_speed(self.width, self.height, &rgb, GIF_QUANTISER_SPEED);
        gif_frame.delay = self.delay;
        self.encoder
            .write_frame(&gif_frame)
            .map_err(|e| gif_error(&self.path, e))?;
        self.frames += 1;
        Ok(())
    }

    /// How many frames have been added so far.
    pub fn frame_count(&self) -> u32 {
        self.frames
    }

    /// Completes the file and renames it into place. An animation with no frames is an error and
    /// writes nothing.
    pub fn finish(self) -> Result<(), CaptureError> {
        let GifWriter {
            path,
            frames,
            encoder,
            ..
        } = self;
        if frames == 0 {
            return Err(CaptureError::Encode {
                path,
                format: "GIF",
                reason: "no frames were added to the animation".into(),
            });
        }
        let buffered = encoder.into_inner().map_err(|e| gif_error(&path, e))?;
        let file = buffered
            .into_inner()
            .map_err(|e| io_error(&path, e.into_error()))?;
        commit(file, &path)
    }
}

/// Whether a path template contains a `{frame...}` placeholder (well-formed or not: a malformed
/// one is reported by [`frame_path`], so that a typo gets a precise message instead of "no
/// placeholder").
pub fn has_frame_placeholder(template: &str) -> bool {
    template.contains("{frame")
}

/// Expands every `{frame}` (the number as is) and `{frame:0N}` (zero-padded to N digits, N from 1
/// to 10) in `template` with `frame`: `frames/room_{frame:04}.png` and 7 give
/// `frames/room_0007.png`. Any other `{frame...}` (such as `{frame:4}`, `{frames}` or an unclosed
/// `{frame`) is an error; other braces are ordinary characters.
pub fn frame_path(template: &str, frame: u32) -> Result<PathBuf, CaptureError> {
    let bad = |reason: String| CaptureError::BadTemplate {
        template: template.to_string(),
        reason,
    };
    const OPEN: &str = "{frame";
    let mut out = String::with_capacity(template.len() + 8);
    let mut rest = template;
    while let Some(start) = rest.find(OPEN) {
        out.push_str(&rest[..start]);
        let after = &rest[start + OPEN.len()..];
        let close = after
            .find('}')
            .ok_or_else(|| bad("`{frame` is not closed by `}`".into()))?;
        let spec = &after[..close];
        let digits = if spec.is_empty() {
            0
        } else {
            spec.strip_prefix(":0")
                .filter(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
                .and_then(|d| d.parse::<usize>().ok())
                .filter(|n| (1..=10).contains(n))
                .ok_or_else(|| {
                    bad(format!(
                        "`{{frame{spec}}}` is not a frame placeholder (the width must be 01 to 010)"
                    ))
                })?
        };
        // Writing to a String cannot fail.
        let _ = write!(out, "{frame:0digits$}");
        rest = &after[close + 1..];
    }
    out.push_str(rest);
    Ok(PathBuf::from(out))
}

/// Rejects frames the encoders cannot represent, before any file is touched.
fn check_frame(path: &Path, format: &'static str, frame: &Frame) -> Result<(), CaptureError> {
    let expected = frame.width as usize * frame.height as usize;
    let reason = if frame.width == 0 || frame.height == 0 {
        format!("the frame is empty ({}x{})", frame.width, frame.height)
    } else if frame.pixel_count() != expected {
        format!(
            "the frame holds {} pixels but {}x{} needs {expected}",
            frame.pixel_count(),
            frame.width,
            frame.height
        )
    } else {
        return Ok(());
    };
    Err(CaptureError::Encode {
        path: path.to_path_buf(),
        format,
        reason,
    })
}

fn encode_error(path: &Path, format: &'static str, error: image::ImageError) -> CaptureError {
    match error {
        image::ImageError::IoError(e) => io_error(path, e),
        other => CaptureError::Encode {
            path: path.to_path_buf(),
            format,
            reason: other.to_string(),
        },
    }
}

fn gif_error(path: &Path, error: gif::EncodingError) -> CaptureError {
    match error {
        gif::EncodingError::Io(e) => io_error(path, e),
        other => CaptureError::Encode {
            path: path.to_path_buf(),
            format: "GIF",
            reason: other.to_string(),
        },
    }
}

/// Sorts an I/O failure into the causes a user can act on.
fn io_error(path: &Path, source: io::Error) -> CaptureError {
    let path = path.to_path_buf();
    if source.kind() == io::ErrorKind::PermissionDenied {
        CaptureError::NotWritable { path, source }
    } else if is_disk_full(&source) {
        CaptureError::DiskFull { path, source }
    } else {
        CaptureError::Io { path, source }
    }
}

/// A full disk or an exhausted quota. tempfile wraps the OS error to add the path, which keeps the
/// kind but hides the OS code, so both are looked at: the kind, then ENOSPC and EDQUOT on Unix,
/// ERROR_HANDLE_DISK_FULL and ERROR_DISK_FULL on Windows.
fn is_disk_full(error: &io::Error) -> bool {
    if matches!(
        error.kind(),
        io::ErrorKind::StorageFull | io::ErrorKind::QuotaExceeded
    ) {
        return true;
    }
    let code = error.raw_os_error();
    if cfg!(target_os = "linux") {
        matches!(code, Some(28 | 122))
    } else if cfg!(unix) {
        matches!(code, Some(28 | 69))
    } else if cfg!(windows) {
        matches!(code, Some(39 | 112))
    } else {
        false
    }
}

/// The folder a target will be written in: where its temporary file must live for the final
/// rename to stay on one file system, and so be atomic.
fn target_folder(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// The longest file name (one path component, in bytes) that the file systems lampa writes to
/// allow: ext4, XFS, Btrfs, tmpfs, NTFS and APFS all stop at 255.
pub const NAME_MAX: usize = 255;

/// Random letters and digits in a temporary file's name.
const TEMP_RANDOM_LEN: usize = 6;

/// How much longer a temporary file's name is than its target's: `.`, `.`, the random part and
/// `.tmp`.
pub const TEMP_NAME_EXTRA: usize = 1 + 1 + TEMP_RANDOM_LEN + 4;

/// How many symbolic links an output may go through before lampa gives up (Linux's own limit).
const MAX_LINKS: usize = 40;

/// Checks that `path` could be written: its name is short enough for its temporary file, its
/// folder exists and is a folder, and `path` itself is not a folder. The renderer calls it before
/// a long render, so a typo in the output path fails at once; every write checks again. A link is
/// checked at the file it points to.
pub fn check_target(path: &Path) -> Result<(), CaptureError> {
    check_name_length(path)?;
    let path = &resolve_links(path)?;
    check_name_length(path)?;
    let folder = target_folder(path);
    match std::fs::metadata(folder) {
        Ok(meta) if !meta.is_dir() => {
            return Err(CaptureError::NotAFolder {
                path: path.to_path_buf(),
                folder: folder.to_path_buf(),
            })
        }
        Ok(_) => {}
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            // A missing folder, or a path through a regular file further up.
            let blocker = folder.ancestors().skip(1).find(|a| a.is_file());
            return Err(match blocker {
                Some(file) => CaptureError::NotAFolder {
                    path: path.to_path_buf(),
                    folder: file.to_path_buf(),
                },
                None => CaptureError::MissingFolder {
                    path: path.to_path_buf(),
                    folder: folder.to_path_buf(),
                },
            });
        }
        // Not a directory (ENOTDIR) surfaces here on some platforms: a file in the middle of
        // the path. Other errors fall through to the temp-file creation, which reports them.
        Err(_) => {
            if let Some(file) = folder.ancestors().find(|a| a.is_file()) {
                return Err(CaptureError::NotAFolder {
                    path: path.to_path_buf(),
                    folder: file.to_path_buf(),
                });
            }
        }
    }
    if path.is_dir() {
        return Err(CaptureError::IsAFolder {
            path: path.to_path_buf(),
        });
    }
    Ok(())
}

/// Refuses a name the temporary file could not be created for, before anything is rendered
/// (otherwise the failure would come after the render, as "File name too long").
fn check_name_length(path: &Path) -> Result<(), CaptureError> {
    let too_long = |what, bytes, max| CaptureError::NameTooLong {
        path: path.to_path_buf(),
        what,
        bytes,
        max,
    };
    for part in path.components() {
        let bytes = part.as_os_str().as_encoded_bytes().len();
        if bytes > NAME_MAX {
            return Err(too_long("a folder name", bytes, NAME_MAX));
        }
    }
    let bytes = path.file_name().map_or(0, |n| n.as_encoded_bytes().len());
    if bytes > NAME_MAX - TEMP_NAME_EXTRA {
        return Err(too_long("the file name", bytes, NAME_MAX - TEMP_NAME_EXTRA));
    }
    Ok(())
}

/// The file a write to `path` lands in: `path` itself, or, where `path` is a symbolic link, the
/// file at the end of its chain of links (which need not exist yet). Replacing the link itself by
/// the renamed temporary file would silently turn it into a plain file.
pub fn resolve_links(path: &Path) -> Result<PathBuf, CaptureError> {
    let mut current = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        match std::fs::symlink_metadata(&current) {
            Ok(meta) if meta.file_type().is_symlink() => {
                let link = std::fs::read_link(&current).map_err(|e| io_error(path, e))?;
                // A relative link is relative to the folder the link is in.
                current = target_folder(&current).join(link);
            }
            _ => return Ok(current),
        }
    }
    Err(CaptureError::Io {
        path: path.to_path_buf(),
        source: io::Error::other(format!(
            "more than {MAX_LINKS} symbolic links in a row (a loop?)"
        )),
    })
}

/// The temporary files being written now, so that a process that must exit without unwinding (a
/// second Ctrl-C) can remove them first: [`remove_temporaries_before_exit`].
static LIVE_TEMPORARIES: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn live_temporaries() -> MutexGuard<'static, Vec<PathBuf>> {
    // A panic elsewhere while holding the lock leaves a list that is still right.
    LIVE_TEMPORARIES
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
}

/// Deletes every temporary file this process is writing now, and keeps every other write from
/// creating one: a later write blocks for ever. For a process about to end at once, with no
/// unwinding to drop the files (a second Ctrl-C): it leaves only whole files behind. A rename in
/// progress either completed (the file is whole) or finds its temporary gone and fails.
/// Returns how many were deleted.
pub fn remove_temporaries_before_exit() -> usize {
    let live = live_temporaries();
    let removed = live
        .iter()
        .filter(|p| std::fs::remove_file(p).is_ok())
        .count();
    // Holding the lock until the process exits is the point: no new temporary file appears.
    std::mem::forget(live);
    removed
}

/// A temporary file beside its target, listed in [`LIVE_TEMPORARIES`] for as long as it exists.
struct Temporary {
    // Field order is drop order: the file is deleted, then taken off the list.
    file: NamedTempFile,
    registration: Registration,
}

struct Registration(PathBuf);

impl Drop for Registration {
    fn drop(&mut self) {
        let mut live = live_temporaries();
        if let Some(i) = live.iter().position(|p| *p == self.0) {
            live.swap_remove(i);
        }
    }
}

impl Write for Temporary {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.file.write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

/// The name of the target that `entry` (a file name) is one of lampa's temporary files for, or
/// `None` where it is not one: `.room_0007.png.a8Zk3Q.tmp` gives `room_0007.png`.
pub fn temporary_target(entry: &str) -> Option<&str> {
    let inner = entry.strip_prefix('.')?.strip_suffix(".tmp")?;
    let (name, random) = inner.rsplit_once('.')?;
    let random_part =
        random.len() == TEMP_RANDOM_LEN && random.bytes().all(|b| b.is_ascii_alphanumeric());
    (random_part && !name.is_empty()).then_some(name)
}

/// Removes the temporary files in `folder` left by an earlier lampa that was killed while writing
/// (SIGKILL, a crash, a power cut), for the targets `ours` accepts (their file names): only those,
/// so that a run beside others writing into the same folder (other frame ranges) leaves theirs.
/// Returns the files removed. A folder that cannot be listed has nothing to remove.
pub fn remove_stale_temporaries(folder: &Path, mut ours: impl FnMut(&str) -> bool) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(folder) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(target) = name.to_str().and_then(temporary_target) else {
            continue;
        };
        let is_file = entry.file_type().is_ok_and(|t| t.is_file());
        if is_file && ours(target) && std::fs::remove_file(entry.path()).is_ok() {
            removed.push(entry.path());
        }
    }
    removed
}

/// Creates the temporary file a write goes into, after checking the target's folder so that the
/// common mistakes get their own message rather than a bare "No such file or directory".
fn create_temp(path: &Path) -> Result<Temporary, CaptureError> {
    check_target(path)?;
    let folder = target_folder(path);
    // A dot-prefixed name keeps the half-written file out of casual listings and globs such as
    // `frames/*.png`; the random part keeps concurrent runs from sharing one.
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let prefix = format!(".{name}.");
    let mut builder = tempfile::Builder::new();
    builder
        .prefix(&prefix)
        .suffix(".tmp")
        .rand_bytes(TEMP_RANDOM_LEN);
    // NamedTempFile defaults to mode 0600, which would make every renamed image private to its
    // owner. 0666 filtered by the umask is what `File::create` gives, so the image gets the
    // permissions a user expects.
    #[cfg(unix)]
    let permissions = {
        use std::os::unix::fs::PermissionsExt;
        std::fs::Permissions::from_mode(0o666)
    };
    #[cfg(unix)]
    builder.permissions(permissions);
    // Created and listed under one lock, so that no temporary file exists unlisted.
    let mut live = live_temporaries();
    let file = builder.tempfile_in(folder).map_err(|e| io_error(path, e))?;
    live.push(file.path().to_path_buf());
    drop(live);
    let registration = Registration(file.path().to_path_buf());
    Ok(Temporary { file, registration })
}

/// Flushes the temporary file to disk and renames it over the target.
fn commit(temp: Temporary, path: &Path) -> Result<(), CaptureError> {
    // Syncing before the rename is what makes the rename safe: otherwise a crash could leave the
    // new name pointing at blocks that were never written.
    temp.file
        .as_file()
        .sync_all()
        .map_err(|e| io_error(path, e))?;
    let Temporary { file, registration } = temp;
    if let Err(failed) = file.persist(path) {
        let error = io_error(path, failed.error);
        // The file goes before its listing, as when a Temporary drops.
        drop(failed.file);
        drop(registration);
        return Err(error);
    }
    drop(registration);
    sync_folder(target_folder(path));
    Ok(())
}

/// Makes the rename itself durable on Unix. Best effort: the file is already complete and in
/// place, and some file systems refuse to sync a directory.
fn sync_folder(folder: &Path) {
    #[cfg(unix)]
    if let Ok(dir) = std::fs::File::open(folder) {
        let _ = dir.sync_all();
    }
    #[cfg(not(unix))]
    let _ = folder;
}

/// Writes `bytes` to `path` whole or not at all (a temporary file in the same folder, then a
/// rename), as every image lampa writes is.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), CaptureError> {
    write_atomically(path, bytes)
}

fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), CaptureError> {
    let path = &resolve_links(path)?;
    let mut file = create_temp(path)?;
    file.write_all(bytes)
        .and_then(|()| file.flush())
        .map_err(|e| io_error(path, e))?;
    commit(file, path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;
    use std::fs::File;

    fn gradient(width: u32, height: u32) -> Frame {
        let mut frame = Frame::new(width, height);
        for y in 0..height {
            for x in 0..width {
                let u = x as f32 / (width - 1) as f32;
                let v = y as f32 / (height - 1) as f32;
                frame.set(x, y, Vec3::new(u, v, (u * 7.0 + v * 3.0).sin().abs()));
            }
        }
        frame
    }

    fn one_pixel(value: f32) -> Frame {
        Frame::from_pixels(1, 1, vec![Vec3::splat(value)])
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn srgb_encodes_known_values() {
        let enc = |v: f32| encode_rgb8(&one_pixel(v), Encoding::Srgb)[0];
        assert_eq!(enc(0.0), 0);
        assert_eq!(enc(1.0), 255);
        assert_eq!(enc(0.5), 188);
        // The linear segment ends at 0.0031308, where both pieces give 0.04045 (10.31 in 8 bits).
        assert_eq!(enc(0.003_130_8), 10);
        let power_piece = 1.055 * 0.003_130_8f64.powf(1.0 / 2.4) - 0.055;
        assert!((srgb_oetf(0.003_130_8) - power_piece).abs() < 1e-7);
        assert!(srgb_oetf(0.003_130_9) > srgb_oetf(0.003_130_8));
        // 0.001 * 12.92 * 255 = 3.29: on the linear segment, where a pure power law would give 13.
        assert_eq!(enc(0.001), 3);
        // 0.2 -> 0.4845 -> 123.5: the classic mid-grey check, rounding up.
        assert_eq!(enc(0.2), 124);
        assert_eq!(enc(0.214_041_14), 128);
    }

    #[test]
    fn linear_encodes_by_scaling() {
        let enc = |v: f32| encode_rgb8(&one_pixel(v), Encoding::Linear)[0];
        assert_eq!(enc(0.0), 0);
        assert_eq!(enc(1.0), 255);
        assert_eq!(enc(0.5), 128);
        assert_eq!(enc(0.25), 64);
        assert_eq!(enc(2.0), 255);
    }

    #[test]
    fn nan_and_out_of_range_values_do_not_panic() {
        let frame = Frame::from_pixels(
            3,
            2,
            vec![
                Vec3::NAN,
                Vec3::new(f32::INFINITY, f32::NEG_INFINITY, -1.0),
                Vec3::new(1e30, -0.0, f32::MIN_POSITIVE),
                Vec3::new(f32::NAN, 0.5, f32::NAN),
                Vec3::splat(f32::MAX),
                Vec3::splat(f32::MIN),
            ],
        );
        for encoding in [Encoding::Srgb, Encoding::Linear] {
            let bytes = encode_rgb8(&frame, encoding);
            assert_eq!(&bytes[..3], &[0, 0, 0]);
            assert_eq!(&bytes[3..6], &[255, 0, 0]);
            assert_eq!(&bytes[6..8], &[255, 0]);
            assert_eq!((bytes[9], bytes[11]), (0, 0));
            assert_eq!(&bytes[12..], &[255, 255, 255, 0, 0, 0]);
        }
    }

    /// The table encoder against the f64 rule it stands for: around every step (where a wrong
    /// table would show first), at every 97th f32 pattern of [0, 1] (about 11 million), and
    /// at the edges.
    #[test]
    fn table_encoding_is_the_f64_rule_for_every_f32_tried() {
        for encoding in [Encoding::Srgb, Encoding::Linear] {
            let encoder = Encoder8::get(encoding);
            let check = |bits: u32| {
                let v = f32::from_bits(bits);
                assert_eq!(
                    encoder.encode(v),
                    encode_channel(v, encoding),
                    "{encoding:?} {v:e} ({bits:#x})"
                );
            };
            for &step in &encoder.steps[1..] {
                for bits in step.saturating_sub(300)..(step + 300).min(ONE_BITS + 1) {
                    check(bits);
                }
            }
            for bits in (0..=ONE_BITS).step_by(97) {
                check(bits);
            }
            for v in [
                0.0,
                -0.0,
                1.0,
                1.0 + f32::EPSILON,
                f32::MIN_POSITIVE,
                1e-45,
                0.999_999_94,
            ] {
                check(v.to_bits());
            }
            // Each code's steps are in order, and every code from 0 to 255 is reached.
            assert!(encoder.steps[1..256].windows(2).all(|w| w[0] < w[1]));
            // No run of bit patterns holds more than one step, so one comparison suffices.
            for run in 0..ONE_BITS >> START_SHIFT {
                let first = encoder.start[run as usize];
                let last = encode_channel(f32::from_bits(((run + 1) << START_SHIFT) - 1), encoding);
                assert!(
                    last - first <= 1,
                    "{encoding:?}: run {run} spans {first}..={last}"
                );
            }
        }
    }

    #[test]
    fn srgb_decoding_inverts_encoding_for_every_byte() {
        for encoding in [Encoding::Srgb, Encoding::Linear] {
            for b in 0..=255u8 {
                assert_eq!(encode_channel(decode_channel(b, encoding), encoding), b);
            }
        }
    }

    #[test]
    fn png_round_trips_at_an_odd_size() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("odd.png");
        let frame = gradient(317, 211);
        for encoding in [Encoding::Srgb, Encoding::Linear] {
            write_png(&path, &frame, encoding).unwrap();
            let read = image::open(&path).unwrap();
            assert_eq!(read.color(), image::ColorType::Rgb8);
            let read = read.into_rgb8();
            assert_eq!(read.dimensions(), (317, 211));
            assert_eq!(read.into_raw(), encode_rgb8(&frame, encoding));
        }
        assert_eq!(entries(dir.path()), ["odd.png"]);
    }

    #[test]
    fn exr_round_trips_exact_floats() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("hdr.EXR");
        let mut frame = gradient(37, 23);
        frame.set(0, 0, Vec3::new(1.5, 1000.25, 65504.0));
        frame.set(36, 22, Vec3::new(1e-8, 3.25e7, 0.1));
        frame.set(5, 5, Vec3::new(-0.5, 0.0, 7.0));
        write_image(&path, &frame, Encoding::Srgb).unwrap();
        let read = image::open(&path).unwrap().into_rgb32f();
        assert_eq!(read.dimensions(), (37, 23));
        let floats: Vec<f32> = frame.pixels.iter().flat_map(|p| p.to_array()).collect();
        assert_eq!(read.into_raw(), floats);
    }

    fn read_gif(path: &Path) -> Vec<(u16, u16, u16)> {
        let mut options = gif::DecodeOptions::new();
        options.set_color_output(gif::ColorOutput::RGBA);
        let mut decoder = options.read_info(File::open(path).unwrap()).unwrap();
        let mut frames = Vec::new();
        while let Some(f) = decoder.read_next_frame().unwrap() {
            frames.push((f.width, f.height, f.delay));
        }
        frames
    }

    #[test]
    fn gif_has_every_frame_with_its_delay() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("anim.gif");
        let mut writer = GifWriter::create_with_fps(&path, 40, 30, 25.0).unwrap();
        for k in 0..5 {
            let mut frame = gradient(40, 30);
            frame.set(k, k, Vec3::ONE);
            writer.add_frame(&frame, Encoding::Srgb).unwrap();
        }
        assert_eq!(writer.frame_count(), 5);
        // Nothing is visible at the target until the animation is finished.
        assert!(!path.exists());
        writer.finish().unwrap();
        assert_eq!(read_gif(&path), vec![(40, 30, 4); 5]);
        assert_eq!(entries(dir.path()), ["anim.gif"]);

        // The image crate, as users would read it, sees the same.
        use image::AnimationDecoder;
        let decoder =
            image::codecs::gif::GifDecoder::new(io::BufReader::new(File::open(&path).unwrap()))
                .unwrap();
        let frames = decoder.into_frames().collect_frames().unwrap();
        assert_eq!(frames.len(), 5);
        assert_eq!(frames[0].delay().numer_denom_ms(), (40, 1));
    }

    #[test]
    fn gif_delay_rounds_to_whole_centiseconds() {
        assert_eq!(gif_delay_centiseconds(25.0), 4);
        assert_eq!(gif_delay_centiseconds(50.0), 2);
        assert_eq!(gif_delay_centiseconds(30.0), 3);
        assert_eq!(gif_delay_centiseconds(24.0), 4);
        assert_eq!(gif_delay_centiseconds(10.0), 10);
        assert_eq!(gif_delay_centiseconds(120.0), 2);
        assert_eq!(gif_delay_centiseconds(0.001), u16::MAX);
        assert_eq!(gif_delay_centiseconds(0.0), u16::MAX);
        assert_eq!(gif_delay_centiseconds(f64::NAN), u16::MAX);
    }

    #[test]
    fn gif_rejects_bad_sizes_and_mismatched_frames() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.gif");
        for (w, h) in [(70_000, 10), (0, 10), (10, 0)] {
            let err = GifWriter::create(&path, w, h, 4).err().unwrap();
            assert!(matches!(err, CaptureError::GifSize { .. }) && err.is_usage());
        }
        let mut writer = GifWriter::create(&path, 8, 8, 4).unwrap();
        let err = writer
            .add_frame(&gradient(9, 8), Encoding::Srgb)
            .unwrap_err();
        assert!(err.to_string().contains("same size"), "{err}");
        let short = Frame::from_pixels(8, 8, vec![Vec3::ZERO; 10]);
        assert!(writer.add_frame(&short, Encoding::Srgb).is_err());
        // With no frame added, finishing is an error and leaves nothing behind.
        assert!(writer.finish().is_err());
        assert!(entries(dir.path()).is_empty());
    }

    #[test]
    fn dropped_gif_leaves_nothing_and_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("anim.gif");
        std::fs::write(&path, b"the good old file").unwrap();
        let mut writer = GifWriter::create(&path, 16, 16, 4).unwrap();
        writer.add_frame(&gradient(16, 16), Encoding::Srgb).unwrap();
        drop(writer);
        assert_eq!(std::fs::read(&path).unwrap(), b"the good old file");
        assert_eq!(entries(dir.path()), ["anim.gif"]);
    }

    #[test]
    fn writing_into_a_missing_folder_fails_and_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no/such/folder/out.png");
        let err = write_png(&path, &gradient(4, 4), Encoding::Srgb).unwrap_err();
        assert!(matches!(err, CaptureError::MissingFolder { .. }), "{err:?}");
        assert!(!err.is_usage());
        let message = err.to_string();
        assert!(message.contains("out.png") && message.contains("does not exist"));
        assert!(entries(dir.path()).is_empty());
        assert!(GifWriter::create(&path, 4, 4, 4).is_err());
        assert!(entries(dir.path()).is_empty());
    }

    #[test]
    fn a_parent_that_is_a_file_is_reported() {
        // Tests run as root, which ignores permission bits, so a file standing where a folder
        // should be is the unwritable place used here.
        let dir = tempfile::tempdir().unwrap();
        let blocker = dir.path().join("file");
        std::fs::write(&blocker, b"x").unwrap();
        for path in [blocker.join("out.exr"), blocker.join("deeper/out.exr")] {
            let err = write_exr(&path, &gradient(4, 4)).unwrap_err();
            assert!(matches!(err, CaptureError::NotAFolder { .. }), "{err:?}");
        }
        assert_eq!(entries(dir.path()), ["file"]);
    }

    #[test]
    fn a_failed_write_keeps_the_existing_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("good.png");
        write_png(&path, &gradient(5, 5), Encoding::Srgb).unwrap();
        let before = std::fs::read(&path).unwrap();
        // A frame whose pixel count disagrees with its size cannot be encoded.
        let bad = Frame::from_pixels(5, 5, vec![Vec3::ONE; 3]);
        assert!(matches!(
            write_png(&path, &bad, Encoding::Srgb),
            Err(CaptureError::Encode { .. })
        ));
        assert!(write_exr(&path.with_extension("exr"), &Frame::new(0, 3)).is_err());
        assert_eq!(std::fs::read(&path).unwrap(), before);
        assert_eq!(entries(dir.path()), ["good.png"]);
        // A target that is a folder is refused before anything is written.
        let folder = dir.path().join("folder.png");
        std::fs::create_dir(&folder).unwrap();
        assert!(matches!(
            write_png(&folder, &gradient(5, 5), Encoding::Srgb),
            Err(CaptureError::IsAFolder { .. })
        ));
        assert_eq!(entries(dir.path()), ["folder.png", "good.png"]);
    }

    #[test]
    fn a_new_file_replaces_the_old_one_whole() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frame.png");
        write_png(&path, &gradient(5, 5), Encoding::Srgb).unwrap();
        write_png(&path, &gradient(9, 7), Encoding::Srgb).unwrap();
        assert_eq!(image::open(&path).unwrap().width(), 9);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            assert_ne!(
                mode & 0o044,
                0,
                "not private like a bare temp file: {mode:o}"
            );
        }
    }

    #[test]
    fn io_failures_are_sorted_by_cause() {
        let path = Path::new("out.png");
        let denied = io::Error::from(io::ErrorKind::PermissionDenied);
        let denied = io_error(path, denied);
        assert!(matches!(denied, CaptureError::NotWritable { .. }) && !denied.is_usage());
        #[cfg(target_os = "linux")]
        {
            let full = io_error(path, io::Error::from_raw_os_error(28));
            assert!(matches!(full, CaptureError::DiskFull { .. }));
            assert!(full.to_string().contains("free some space"), "{full}");
        }
        let other = io::Error::other("boom");
        assert!(matches!(io_error(path, other), CaptureError::Io { .. }));
    }

    #[test]
    fn temporary_names_are_told_from_frames() {
        assert_eq!(
            temporary_target(".room_0007.png.a8Zk3Q.tmp"),
            Some("room_0007.png")
        );
        assert_eq!(temporary_target(".a.b.c.gif.000000.tmp"), Some("a.b.c.gif"));
        for not_ours in [
            "room_0007.png",
            ".room_0007.png.tmp",
            ".room_0007.png.a8Zk3.tmp",
            ".room_0007.png.a8Z-3Q.tmp",
            "room_0007.png.a8Zk3Q.tmp",
            "..a8Zk3Q.tmp",
        ] {
            assert_eq!(temporary_target(not_ours), None, "{not_ours}");
        }
        // What create_temp makes is what temporary_target recognises.
        let dir = tempfile::tempdir().unwrap();
        let temp = create_temp(&dir.path().join("x_01.exr")).unwrap();
        let name = temp.file.path().file_name().unwrap().to_str().unwrap();
        assert_eq!(temporary_target(name), Some("x_01.exr"));
        assert_eq!(name.len(), "x_01.exr".len() + TEMP_NAME_EXTRA);
    }

    #[test]
    fn only_the_stale_temporaries_asked_for_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            ".a.png.Qw3rT5.tmp",
            ".b.png.Qw3rT5.tmp",
            "a.png",
            ".a.png.tmp",
        ] {
            std::fs::write(dir.path().join(name), b"x").unwrap();
        }
        std::fs::create_dir(dir.path().join(".a.png.Dir123.tmp")).unwrap();
        let removed = remove_stale_temporaries(dir.path(), |target| target == "a.png");
        assert_eq!(removed, [dir.path().join(".a.png.Qw3rT5.tmp")]);
        assert_eq!(
            entries(dir.path()),
            [
                ".a.png.Dir123.tmp",
                ".a.png.tmp",
                ".b.png.Qw3rT5.tmp",
                "a.png"
            ]
        );
        assert!(remove_stale_temporaries(&dir.path().join("missing"), |_| true).is_empty());
    }

    #[test]
    fn temporaries_are_listed_while_they_exist() {
        let dir = tempfile::tempdir().unwrap();
        let writer = GifWriter::create(&dir.path().join("a.gif"), 4, 4, 4).unwrap();
        let live: Vec<PathBuf> = live_temporaries()
            .iter()
            .filter(|p| p.starts_with(dir.path()))
            .cloned()
            .collect();
        assert_eq!(live.len(), 1);
        assert!(live[0].exists());
        drop(writer);
        assert!(!live[0].exists());
        assert!(!live_temporaries().contains(&live[0]));
        write_png(&dir.path().join("b.png"), &gradient(4, 4), Encoding::Srgb).unwrap();
        assert!(!live_temporaries().iter().any(|p| p.starts_with(dir.path())));
    }

    #[test]
    fn a_name_too_long_for_its_temporary_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let longest = dir.path().join(format!("{}.png", "a".repeat(239)));
        write_png(&longest, &gradient(4, 4), Encoding::Srgb).unwrap();
        let too_long = dir.path().join(format!("{}.png", "a".repeat(240)));
        let err = check_target(&too_long).unwrap_err();
        assert!(matches!(
            err,
            CaptureError::NameTooLong {
                bytes: 244,
                max: 243,
                ..
            }
        ));
        assert!(err.is_usage());
        let folder = dir.path().join("f".repeat(256)).join("x.png");
        assert!(matches!(
            write_png(&folder, &gradient(4, 4), Encoding::Srgb),
            Err(CaptureError::NameTooLong { .. })
        ));
        assert_eq!(entries(dir.path()).len(), 1);
    }

    #[cfg(unix)]
    #[test]
    fn a_link_is_written_through_and_stays_a_link() {
        use std::os::unix::fs::symlink;
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        // A relative link is relative to its own folder; a chain of two is followed to the end.
        symlink("sub/one.png", dir.path().join("link.png")).unwrap();
        symlink("two.png", dir.path().join("sub/one.png")).unwrap();
        write_png(
            &dir.path().join("link.png"),
            &gradient(5, 5),
            Encoding::Srgb,
        )
        .unwrap();
        assert!(std::fs::symlink_metadata(dir.path().join("link.png"))
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(
            image::open(dir.path().join("sub/two.png")).unwrap().width(),
            5
        );
        assert_eq!(
            resolve_links(&dir.path().join("link.png")).unwrap(),
            dir.path().join("sub/two.png")
        );
        // A loop of links is an error, not a hang.
        symlink("loop_b.png", dir.path().join("loop_a.png")).unwrap();
        symlink("loop_a.png", dir.path().join("loop_b.png")).unwrap();
        let err = write_png(
            &dir.path().join("loop_a.png"),
            &gradient(2, 2),
            Encoding::Srgb,
        )
        .unwrap_err();
        assert!(err.to_string().contains("symbolic links"), "{err}");
    }

    #[test]
    fn relative_paths_write_in_the_current_folder() {
        assert_eq!(target_folder(Path::new("lampa.png")), Path::new("."));
        assert_eq!(target_folder(Path::new("a/b.png")), Path::new("a"));
    }

    #[test]
    fn output_kinds_by_extension() {
        assert_eq!(output_kind(Path::new("a.png")).unwrap(), OutputKind::Png);
        assert_eq!(output_kind(Path::new("a.PNG")).unwrap(), OutputKind::Png);
        assert_eq!(output_kind(Path::new("x/a.Exr")).unwrap(), OutputKind::Exr);
        assert_eq!(output_kind(Path::new("a.gif")).unwrap(), OutputKind::Gif);
        for bad in ["a.jpg", "a", "png", "a.png.bak"] {
            let err = output_kind(Path::new(bad)).unwrap_err();
            assert!(err.to_string().contains(".png"), "{err}");
            assert!(err.to_string().contains(".exr") && err.to_string().contains(".gif"));
        }
        let dir = tempfile::tempdir().unwrap();
        assert!(write_image(&dir.path().join("a.gif"), &gradient(4, 4), Encoding::Srgb).is_err());
        assert!(write_image(&dir.path().join("a.bmp"), &gradient(4, 4), Encoding::Srgb).is_err());
        assert!(entries(dir.path()).is_empty());
    }

    #[test]
    fn frame_paths_expand_placeholders() {
        let p = |t: &str, k: u32| frame_path(t, k).unwrap().to_string_lossy().into_owned();
        assert_eq!(p("frames/room_{frame:04}.png", 7), "frames/room_0007.png");
        assert_eq!(p("f{frame}.png", 123), "f123.png");
        assert_eq!(p("f{frame:02}.png", 123), "f123.png");
        assert_eq!(p("f{frame:01}.png", 0), "f0.png");
        assert_eq!(p("{frame:03}/{frame}.exr", 5), "005/5.exr");
        assert_eq!(p("{frame:010}.png", u32::MAX), "4294967295.png");
        assert_eq!(p("plain.png", 3), "plain.png");
        assert_eq!(p("odd{}{x}.png", 3), "odd{}{x}.png");
        assert!(has_frame_placeholder("a_{frame:04}.png"));
        assert!(has_frame_placeholder("a_{frame:4}.png"));
        assert!(!has_frame_placeholder("a.png"));
        assert!(!has_frame_placeholder("a_{fr}.png"));
    }

    #[test]
    fn malformed_placeholders_are_errors() {
        for bad in [
            "a_{frame",
            "a_{frame:4}.png",
            "a_{frame:0}.png",
            "a_{frame:00}.png",
            "a_{frame:011}.png",
            "a_{frame:0x4}.png",
            "a_{frame:-04}.png",
            "a_{frames}.png",
            "a_{frame }.png",
            "{frame}{frame:04",
        ] {
            let err = frame_path(bad, 1).unwrap_err();
            assert!(matches!(err, CaptureError::BadTemplate { .. }), "{bad}");
            assert!(err.to_string().contains("{frame:0N}"), "{err}");
        }
    }
}
