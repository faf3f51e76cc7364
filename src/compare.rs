//! Golden-image comparison for frame-capture tests: lampa's own, and users' tests of their scenes.
//!
//! Two metrics, both with a threshold the test states:
//!
//! - [`Metric::Flip`]: the mean of NVIDIA's ꟻLIP error map (the `nv-flip` crate, LDR ꟻLIP at
//!   [`nv_flip::DEFAULT_PIXELS_PER_DEGREE`]), computed on the sRGB-encoded 8-bit images, which is
//!   what ꟻLIP is defined on. It measures how visible a difference is, so it forgives the 1-LSB
//!   rounding differences between GPU drivers (lavapipe included) and the CPU reference while it
//!   catches a moved highlight or a missing shadow. 0 means identical, 1 the largest error.
//! - [`Metric::FlipPercentile`]: a percentile of the same per-pixel ꟻLIP map (the 99th, say), so
//!   that a small region with a large error (a missing highlight, a lost shadow edge) fails even
//!   where the mean over a large image forgives it; the mean is reported beside it.
//! - [`Metric::Rmse`]: the root-mean-square error over all channels, in linear radiance (the
//!   frames' own units), as lampa's `report` measures error; when one side is an 8-bit golden PNG,
//!   both sides are first quantised through the same encoding, so the numbers do not depend on
//!   which side came from a file.
//!
//! RMSE, the largest absolute difference and the count of NaN or infinite pixels are always
//! reported; ꟻLIP is computed when it is the metric. A frame with any NaN or infinite pixel never
//! passes, because the 8-bit encoding would otherwise hide it as black.
//!
//! # Example
//!
//! A golden test in a user's crate (the reference lives beside the test; the first run fails and
//! says how to create it):
//!
//! ```no_run
//! use lampa::compare::{assert_golden, Metric};
//! use lampa::frame::Frame;
//! use lampa::scene::Encoding;
//! use std::path::Path;
//!
//! # fn render_my_scene() -> Frame { Frame::new(64, 48) }
//! let frame: Frame = render_my_scene();
//! // Mean ꟻLIP 0.01: above 1-LSB rounding on every channel of every pixel (about 0.004, see the
//! // tests), below a sphere moved by a few pixels (several times 0.01).
//! assert_golden(
//!     &frame,
//!     Path::new("tests/golden/room.png"),
//!     Encoding::Srgb,
//!     Metric::Flip { max_mean: 0.01 },
//! );
//! ```
//!
//! On a mismatch it panics with the measured value, the threshold and the files it wrote:
//! `tests/golden/room-actual.png` (this run's image) and `tests/golden/room-difference.png` (the
//! ꟻLIP error map in the magma colour map). Run once with `LAMPA_BLESS=1` to write a missing
//! reference, or to replace one that no longer matches, from this run's image.
//!
//! Comparing two frames in memory:
//!
//! ```
//! use lampa::compare::{compare_frames, Metric};
//! use lampa::frame::Frame;
//! use glam::Vec3;
//!
//! let mut a = Frame::new(32, 32);
//! a.set(3, 4, Vec3::new(0.5, 0.25, 1.0));
//! let b = a.clone();
//! let result = compare_frames(&a, &b, Metric::Rmse { max: 1e-3 }).unwrap();
//! assert!(result.passed);
//! assert_eq!(result.rmse, 0.0);
//! ```

use std::fmt;
use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::capture::{self, decode_channel, encode_rgb8, CaptureError};
use crate::frame::Frame;
use crate::scene::Encoding;

/// The environment variable that lets [`check_golden`] write references: `LAMPA_BLESS=1`.
pub const BLESS_VAR: &str = "LAMPA_BLESS";

/// What a comparison must stay within to pass.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Metric {
    /// Mean ꟻLIP error of the sRGB-encoded 8-bit images, in [0, 1], at most `max_mean`.
    Flip {
        /// The largest mean error that passes.
        max_mean: f32,
    },
    /// The `percentile`-th percentile (in (0, 100]; nearest rank) of the per-pixel ꟻLIP map, at
    /// most `max`. A percentile outside (0, 100] measures NaN, which never passes.
    FlipPercentile {
        /// Which percentile is held, in (0, 100].
        percentile: f32,
        /// The largest error at that percentile that passes.
        max: f32,
    },
    /// Root-mean-square error over all channels in linear radiance, at most `max`.
    Rmse {
        /// The largest RMSE that passes, in radiance units.
        max: f32,
    },
}

impl Metric {
    /// The measured value this metric judges, taken from a comparison.
    fn value(&self, comparison: &Comparison) -> f32 {
        match self {
            Metric::Flip { .. } => comparison.flip_mean.unwrap_or(f32::NAN),
            Metric::FlipPercentile { .. } => comparison.flip_percentile.unwrap_or(f32::NAN),
            Metric::Rmse { .. } => comparison.rmse,
        }
    }

    fn threshold(&self) -> f32 {
        match *self {
            Metric::Flip { max_mean } => max_mean,
            Metric::FlipPercentile { max, .. } => max,
            Metric::Rmse { max } => max,
        }
    }

    fn name(&self) -> String {
        match self {
            Metric::Flip { .. } => "mean FLIP".into(),
            Metric::FlipPercentile { percentile, .. } => format!("{percentile}th-percentile FLIP"),
            Metric::Rmse { .. } => "RMSE (linear radiance)".into(),
        }
    }

    fn uses_flip(&self) -> bool {
        matches!(self, Metric::Flip { .. } | Metric::FlipPercentile { .. })
    }
}

impl fmt::Display for Metric {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} <= {}", self.name(), self.threshold())
    }
}

/// The outcome of comparing an image with its reference.
#[derive(Clone, Debug)]
pub struct Comparison {
    /// The metric and threshold it was judged by.
    pub metric: Metric,
    /// Mean ꟻLIP error in [0, 1]; computed only when the metric is a ꟻLIP metric.
    pub flip_mean: Option<f32>,
    /// The metric's percentile of the ꟻLIP map; only when it is [`Metric::FlipPercentile`].
    pub flip_percentile: Option<f32>,
    /// Root-mean-square difference over all channels of the finite pixels, in linear radiance.
    pub rmse: f32,
    /// Largest absolute difference of any channel of the finite pixels, in linear radiance.
    pub max_abs: f32,
    /// Pixels with a NaN or infinite channel in either image; any makes the comparison fail.
    pub non_finite: usize,
    /// Whether the metric is within its threshold and every pixel is finite (or, after
    /// [`check_golden`] blessed the reference, true).
    pub passed: bool,
    /// Whether [`check_golden`] wrote this run's image as the reference (`LAMPA_BLESS=1`).
    pub blessed: bool,
    /// Kept for the difference image a failed golden check writes.
    flip_map: Option<FlipErrorMap>,
}

impl Comparison {
    /// The result of writing a new reference: this run's image compared with itself.
    fn blessed_new(metric: Metric) -> Comparison {
        Comparison {
            metric,
            flip_mean: metric.uses_flip().then_some(0.0),
            flip_percentile: matches!(metric, Metric::FlipPercentile { .. }).then_some(0.0),
            rmse: 0.0,
            max_abs: 0.0,
            non_finite: 0,
            passed: true,
            blessed: true,
            flip_map: None,
        }
    }

    /// The ꟻLIP error map, when the metric was a ꟻLIP metric.
    pub fn flip_error_map(&self) -> Option<&FlipErrorMap> {
        self.flip_map.as_ref()
    }

    /// The value the metric judged: the mean ꟻLIP or the RMSE.
    pub fn value(&self) -> f32 {
        self.metric.value(self)
    }

    /// One line: the measured value against the threshold, and the other numbers.
    pub fn summary(&self) -> String {
        let value = self.value();
        let verdict = if value <= self.metric.threshold() {
            "<="
        } else {
            "exceeds"
        };
        let mut text = format!(
            "{} {value} {verdict} the threshold {} (",
            self.metric.name(),
            self.metric.threshold(),
        );
        match (self.metric, self.flip_mean) {
            (Metric::Flip { .. }, _) => text.push_str(&format!("RMSE {}, ", self.rmse)),
            (Metric::FlipPercentile { .. }, Some(mean)) => {
                text.push_str(&format!("mean FLIP {mean}, RMSE {}, ", self.rmse))
            }
            (_, Some(flip)) => text.push_str(&format!("mean FLIP {flip}, ")),
            (_, None) => {}
        }
        text.push_str(&format!("max abs {} in linear radiance", self.max_abs));
        text.push(')');
        if self.non_finite > 0 {
            text.push_str(&format!(
                "; {} pixels are NaN or infinite, which never passes",
                self.non_finite
            ));
        }
        text
    }
}

/// A per-pixel ꟻLIP error map, values in [0, 1], row-major, top row first.
#[derive(Clone, Debug, PartialEq)]
pub struct FlipErrorMap {
    /// Pixels per row.
    pub width: u32,
    /// Rows of pixels.
    pub height: u32,
    /// The error of each pixel, `width * height` entries.
    pub values: Vec<f32>,
    mean: f32,
}

impl FlipErrorMap {
    /// The mean error, as ꟻLIP's own tool reports it.
    pub fn mean(&self) -> f32 {
        self.mean
    }

    /// The `percentile`-th percentile (in (0, 100]) of the per-pixel errors by nearest rank: the
    /// smallest error at least that share of the pixels do not exceed. NaN outside (0, 100]; 0
    /// for an empty map.
    pub fn percentile(&self, percentile: f32) -> f32 {
        if !(percentile > 0.0 && percentile <= 100.0) {
            return f32::NAN;
        }
        if self.values.is_empty() {
            return 0.0;
        }
        let mut sorted = self.values.clone();
        // NaN sorts last, so a NaN error counts as the largest.
        sorted.sort_by(f32::total_cmp);
        let rank = (f64::from(percentile) / 100.0 * sorted.len() as f64).ceil() as usize;
        sorted[rank.clamp(1, sorted.len()) - 1]
    }

    /// The map in ꟻLIP's magma colour map as tightly packed 8-bit sRGB, the way ꟻLIP's tool
    /// shows it: black for no error through purple and orange to pale yellow for the largest.
    pub fn to_magma_rgb8(&self) -> Vec<u8> {
        let lut = nv_flip::magma_lut().to_vec();
        self.values
            .iter()
            .flat_map(|&v| {
                // Same indexing as nv-flip's `apply_color_lut`; NaN maps to the first entry.
                let i = ((v.clamp(0.0, 1.0) * 255.0).round() as usize % 256) * 3;
                [lut[i], lut[i + 1], lut[i + 2]]
            })
            .collect()
    }
}

/// Why a comparison could not be made, or why a golden check failed.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    /// A frame whose pixel count is not its width times its height.
    #[error("cannot compare: the {which} frame holds {len} pixels but {width}x{height} needs {}", *.width as u64 * *.height as u64)]
    InvalidFrame {
        /// Which frame (`actual` or `reference`).
        which: &'static str,
        /// Its stated width.
        width: u32,
        /// Its stated height.
        height: u32,
        /// Pixels it holds.
        len: usize,
    },

    /// The two frames differ in size.
    #[error("cannot compare: the image is {}x{} but the reference is {}x{}", .actual.0, .actual.1, .reference.0, .reference.1)]
    SizeMismatch {
        /// Width and height of the frame under test.
        actual: (u32, u32),
        /// Width and height of the reference.
        reference: (u32, u32),
    },

    /// The golden image does not exist and blessing is off.
    #[error("golden image {} does not exist; to create it from this run's image, run once with {BLESS_VAR}=1 (e.g. `{BLESS_VAR}=1 cargo test`), look at the image it writes and commit it", .path.display())]
    MissingReference {
        /// Where the golden image was looked for.
        path: PathBuf,
    },

    /// The golden image could not be read or decoded.
    #[error("cannot read golden image {}: {source}; it must be a PNG (delete it and run with {BLESS_VAR}=1 to write a new one)", .path.display())]
    ReadReference {
        /// The golden image.
        path: PathBuf,
        /// The decoder's error.
        source: image::ImageError,
    },

    /// This run's image differs in size from the golden image; the image was written beside it.
    #[error("golden image {} is {}x{} but this run's image is {}x{}; wrote {}; if the new size is intended, run with {BLESS_VAR}=1 to replace the reference", .reference.display(), .reference_size.0, .reference_size.1, .actual_size.0, .actual_size.1, .actual_path.display())]
    GoldenSizeMismatch {
        /// The golden image.
        reference: PathBuf,
        /// Its width and height.
        reference_size: (u32, u32),
        /// Width and height of this run's image.
        actual_size: (u32, u32),
        /// Where this run's image was written.
        actual_path: PathBuf,
    },

    /// This run's image is not within the metric of the golden image; the image and a difference
    /// map were written beside it.
    #[error("golden image {} does not match: {}; wrote {} and {}; if the new image is right, run with {BLESS_VAR}=1 to make it the reference", .reference.display(), .comparison.summary(), .actual_path.display(), .difference_path.display())]
    Mismatch {
        /// The golden image.
        reference: PathBuf,
        /// The measured comparison, for the numbers.
        comparison: Box<Comparison>,
        /// Where this run's image was written.
        actual_path: PathBuf,
        /// Where the difference map was written.
        difference_path: PathBuf,
    },

    /// Blessing refused: the image has NaN or infinite pixels.
    #[error("refusing to bless {}: this run's image has {count} NaN or infinite pixels, which the PNG would hide as black; fix the render first", .path.display())]
    NonFiniteBless {
        /// The golden image that was not written.
        path: PathBuf,
        /// How many pixels are not finite.
        count: usize,
    },

    /// Writing the reference (blessing) or the failure images failed.
    #[error(transparent)]
    Write(#[from] CaptureError),
}

/// Compares two frames of linear radiance by `metric` (see the module docs). Their sizes must
/// match.
pub fn compare_frames(
    actual: &Frame,
    reference: &Frame,
    metric: Metric,
) -> Result<Comparison, CompareError> {
    // An 8-bit frame (an 8-bit target's) is compared as the radiance its bytes decode to.
    let (actual, reference) = (&*actual.to_linear(), &*reference.to_linear());
    check_frame("actual", actual)?;
    check_frame("reference", reference)?;
    if (actual.width, actual.height) != (reference.width, reference.height) {
        return Err(CompareError::SizeMismatch {
            actual: (actual.width, actual.height),
            reference: (reference.width, reference.height),
        });
    }

    let mut sum_sq = 0.0f64;
    let mut max_abs = 0.0f32;
    let mut non_finite = 0usize;
    for (a, r) in actual.pixels.iter().zip(&reference.pixels) {
        if !(a.is_finite() && r.is_finite()) {
            non_finite += 1;
            continue;
        }
        let d = *a - *r;
        sum_sq += f64::from(d.length_squared());
        max_abs = max_abs.max(d.abs().max_element());
    }
    let channels = 3 * (actual.pixels.len() - non_finite);
    let rmse = if channels == 0 {
        0.0
    } else {
        (sum_sq / channels as f64).sqrt() as f32
    };

    let flip_map = match metric {
        Metric::Flip { .. } | Metric::FlipPercentile { .. } => Some(flip_error_map_unchecked(
            &encode_rgb8(actual, Encoding::Srgb),
            &encode_rgb8(reference, Encoding::Srgb),
            actual.width,
            actual.height,
        )),
        Metric::Rmse { .. } => None,
    };

    let mut comparison = Comparison {
        metric,
        flip_mean: flip_map.as_ref().map(FlipErrorMap::mean),
        flip_percentile: match (metric, &flip_map) {
            (Metric::FlipPercentile { percentile, .. }, Some(map)) => {
                Some(map.percentile(percentile))
            }
            _ => None,
        },
        rmse,
        max_abs,
        non_finite,
        passed: false,
        blessed: false,
        flip_map,
    };
    // Written so that a NaN value or threshold fails.
    comparison.passed = comparison.value() <= metric.threshold() && non_finite == 0;
    Ok(comparison)
}

/// The mean ꟻLIP error between two sRGB-encoded, tightly packed 8-bit RGB images of
/// `width` x `height`, in [0, 1] (0: identical).
///
/// Buffers whose length is not `width * height * 3` give NaN, which fails every threshold; use
/// [`flip_error_map`] to get an error instead.
pub fn flip_mean(actual_srgb8: &[u8], reference_srgb8: &[u8], width: u32, height: u32) -> f32 {
    flip_error_map(actual_srgb8, reference_srgb8, width, height).map_or(f32::NAN, |m| m.mean())
}

/// The per-pixel ꟻLIP error between two sRGB-encoded, tightly packed 8-bit RGB images; see
/// [`FlipErrorMap::to_magma_rgb8`] to view it.
pub fn flip_error_map(
    actual_srgb8: &[u8],
    reference_srgb8: &[u8],
    width: u32,
    height: u32,
) -> Result<FlipErrorMap, CompareError> {
    let needed = u64::from(width) * u64::from(height) * 3;
    for (which, buffer) in [("actual", actual_srgb8), ("reference", reference_srgb8)] {
        if buffer.len() as u64 != needed {
            return Err(CompareError::InvalidFrame {
                which,
                width,
                height,
                len: buffer.len() / 3,
            });
        }
    }
    // nv-flip computes `width * height * 3` in u32 and would panic past that.
    if needed > u64::from(u32::MAX) {
        return Err(CompareError::InvalidFrame {
            which: "actual",
            width,
            height,
            len: actual_srgb8.len() / 3,
        });
    }
    Ok(flip_error_map_unchecked(
        actual_srgb8,
        reference_srgb8,
        width,
        height,
    ))
}

/// ꟻLIP on buffers already checked to be `width * height * 3` bytes.
fn flip_error_map_unchecked(
    actual: &[u8],
    reference: &[u8],
    width: u32,
    height: u32,
) -> FlipErrorMap {
    if width == 0 || height == 0 {
        // Nothing to differ; the C++ side is not asked about empty images.
        return FlipErrorMap {
            width,
            height,
            values: Vec::new(),
            mean: 0.0,
        };
    }
    let reference = nv_flip::FlipImageRgb8::with_data(width, height, reference);
    let test = nv_flip::FlipImageRgb8::with_data(width, height, actual);
    let map = nv_flip::flip(reference, test, nv_flip::DEFAULT_PIXELS_PER_DEGREE);
    let mean = nv_flip::FlipPool::from_image(&map).mean();
    FlipErrorMap {
        width,
        height,
        values: map.to_vec(),
        mean,
    }
}

/// Compares `actual` with the golden PNG `reference_png`, written with `encoding`.
///
/// - Reference missing: an error saying how to create it, unless `LAMPA_BLESS=1` is set; then this
///   run's image is written as the reference (creating its folder) and the check passes.
/// - Reference present: both images are compared as 8-bit images quantised through `encoding`, by
///   `metric`. On a failure, `<name>-actual.png` (this run's image, in the same encoding, ready to
///   become the reference) and `<name>-difference.png` (the ꟻLIP error map in magma, or for RMSE
///   the absolute difference scaled so the largest is white, NaN or infinite pixels in magenta)
///   are written beside the reference and the error names them, the value and the threshold.
///   With `LAMPA_BLESS=1` a failing reference is replaced by this run's image instead, and the
///   check passes with [`Comparison::blessed`] set.
/// - A frame with NaN or infinite pixels always fails and is never blessed.
/// - On a pass, stale `-actual` and `-difference` images from an earlier failure are removed.
///
/// Never blesses unless asked: a missing reference on a CI machine is a failure.
pub fn check_golden(
    actual: &Frame,
    reference_png: &Path,
    encoding: Encoding,
    metric: Metric,
) -> Result<Comparison, CompareError> {
    // `new` blesses only a missing reference; `all` (or `1`) a failing one too.
    let bless = match crate::golden::Bless::from_env() {
        crate::golden::Bless::All => true,
        crate::golden::Bless::New => !reference_png.exists(),
        crate::golden::Bless::Never => false,
    };
    check_golden_with(actual, reference_png, encoding, metric, bless)
}

/// [`check_golden`], panicking with its error message: for use in tests.
#[track_caller]
pub fn assert_golden(
    actual: &Frame,
    reference_png: &Path,
    encoding: Encoding,
    metric: Metric,
) -> Comparison {
    match check_golden(actual, reference_png, encoding, metric) {
        Ok(comparison) => comparison,
        Err(error) => panic!("{error}"),
    }
}

/// [`check_golden`] with the bless decision passed in, so tests need not touch the process-wide
/// environment while other tests run in parallel threads.
fn check_golden_with(
    actual: &Frame,
    reference_png: &Path,
    encoding: Encoding,
    metric: Metric,
    bless: bool,
) -> Result<Comparison, CompareError> {
    let actual = &*actual.to_linear();
    check_frame("actual", actual)?;
    let artifacts = Artifacts::beside(reference_png);

    // Only "not found" means missing; any other failure to look is reported by the read below.
    let missing = matches!(
        std::fs::metadata(reference_png),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound
    );
    if missing {
        if !bless {
            return Err(CompareError::MissingReference {
                path: reference_png.to_path_buf(),
            });
        }
        bless_reference(actual, reference_png, encoding, &artifacts)?;
        return Ok(Comparison::blessed_new(metric));
    }

    let decoded = image::open(reference_png).map_err(|source| CompareError::ReadReference {
        path: reference_png.to_path_buf(),
        source,
    })?;
    let reference_rgb = decoded.into_rgb8();
    let reference = decode_rgb8(
        reference_rgb.width(),
        reference_rgb.height(),
        reference_rgb.as_raw(),
        encoding,
    );

    if (reference.width, reference.height) != (actual.width, actual.height) {
        if bless {
            bless_reference(actual, reference_png, encoding, &artifacts)?;
            return Ok(Comparison::blessed_new(metric));
        }
        capture::write_png(&artifacts.actual, actual, encoding)?;
        return Err(CompareError::GoldenSizeMismatch {
            reference: reference_png.to_path_buf(),
            reference_size: (reference.width, reference.height),
            actual_size: (actual.width, actual.height),
            actual_path: artifacts.actual,
        });
    }

    // Quantise this run's image exactly as its PNG would store it, so both sides went through
    // the same clamping and rounding and a perfect match measures 0.
    let quantised = decode_rgb8(
        actual.width,
        actual.height,
        &encode_rgb8(actual, encoding),
        encoding,
    );
    let mut comparison = compare_frames(&quantised, &reference, metric)?;
    // Quantising turned NaN into 0, so count the non-finite pixels of the frame itself.
    comparison.non_finite = actual.pixels.iter().filter(|p| !p.is_finite()).count();
    comparison.passed = comparison.value() <= metric.threshold() && comparison.non_finite == 0;

    if comparison.passed {
        artifacts.remove_stale();
        return Ok(comparison);
    }
    if bless {
        bless_reference(actual, reference_png, encoding, &artifacts)?;
        comparison.passed = true;
        comparison.blessed = true;
        return Ok(comparison);
    }

    capture::write_png(&artifacts.actual, actual, encoding)?;
    match comparison.flip_error_map() {
        Some(map) => capture::write_png_rgb8(
            &artifacts.difference,
            map.width,
            map.height,
            &map.to_magma_rgb8(),
        )?,
        None => capture::write_png(
            &artifacts.difference,
            &amplified_difference(actual, &quantised, &reference, comparison.max_abs),
            Encoding::Srgb,
        )?,
    }
    Err(CompareError::Mismatch {
        reference: reference_png.to_path_buf(),
        comparison: Box::new(comparison),
        actual_path: artifacts.actual,
        difference_path: artifacts.difference,
    })
}

/// A frame quantised as its PNG would store it, compared with a stored 8-bit reference.
pub(crate) struct Quantised {
    pub(crate) comparison: Comparison,
    /// This run's image as stored, 8-bit RGB.
    pub(crate) actual_rgb: Vec<u8>,
    quantised: Frame,
    reference: Frame,
}

/// Compares `actual`, quantised through `encoding`, with the `width` x `height` 8-bit RGB
/// reference `reference_rgb` by `metric`: the check of [`check_golden`], for the golden builder.
pub(crate) fn compare_quantised(
    actual: &Frame,
    reference_rgb: &[u8],
    width: u32,
    height: u32,
    encoding: Encoding,
    metric: Metric,
) -> Result<Quantised, CompareError> {
    let actual = &*actual.to_linear();
    check_frame("actual", actual)?;
    let reference = decode_rgb8(width, height, reference_rgb, encoding);
    check_frame("reference", &reference)?;
    let actual_rgb = encode_rgb8(actual, encoding);
    let quantised = decode_rgb8(actual.width, actual.height, &actual_rgb, encoding);
    let mut comparison = compare_frames(&quantised, &reference, metric)?;
    comparison.non_finite = actual.pixels.iter().filter(|p| !p.is_finite()).count();
    comparison.passed = comparison.value() <= metric.threshold() && comparison.non_finite == 0;
    Ok(Quantised {
        comparison,
        actual_rgb,
        quantised,
        reference,
    })
}

/// Writes the difference image of a failed comparison (see [`check_golden`]).
pub(crate) fn write_difference(
    path: &Path,
    original: &Frame,
    q: &Quantised,
) -> Result<(), CompareError> {
    match q.comparison.flip_error_map() {
        Some(map) => capture::write_png_rgb8(path, map.width, map.height, &map.to_magma_rgb8())?,
        None => capture::write_png(
            path,
            &amplified_difference(original, &q.quantised, &q.reference, q.comparison.max_abs),
            Encoding::Srgb,
        )?,
    }
    Ok(())
}

/// Where a failed check puts its images: `<name>-actual.png` and `<name>-difference.png` beside
/// `<name>.png`.
struct Artifacts {
    actual: PathBuf,
    difference: PathBuf,
}

impl Artifacts {
    fn beside(reference: &Path) -> Artifacts {
        let stem = reference
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "golden".into());
        Artifacts {
            actual: reference.with_file_name(format!("{stem}-actual.png")),
            difference: reference.with_file_name(format!("{stem}-difference.png")),
        }
    }

    /// Removes the images of an earlier failure, which would otherwise suggest the check still
    /// fails. They may well not exist, so errors are not worth reporting.
    fn remove_stale(&self) {
        let _ = std::fs::remove_file(&self.actual);
        let _ = std::fs::remove_file(&self.difference);
    }
}

/// Writes this run's image as the reference. A frame with NaN or infinite pixels is refused: its
/// PNG would show them as black, and a reference that hides a bug makes every later run pass it.
fn bless_reference(
    actual: &Frame,
    reference: &Path,
    encoding: Encoding,
    artifacts: &Artifacts,
) -> Result<(), CompareError> {
    let non_finite = actual.pixels.iter().filter(|p| !p.is_finite()).count();
    if non_finite > 0 {
        return Err(CompareError::NonFiniteBless {
            path: reference.to_path_buf(),
            count: non_finite,
        });
    }
    if let Some(folder) = reference.parent().filter(|p| !p.as_os_str().is_empty()) {
        // Asking to bless is asking for the file, so a missing golden folder is created; a failure
        // here is reported by the write that follows, with its path.
        let _ = std::fs::create_dir_all(folder);
    }
    capture::write_png(reference, actual, encoding)?;
    artifacts.remove_stale();
    Ok(())
}

/// An 8-bit image decoded to linear radiance through `encoding`.
fn decode_rgb8(width: u32, height: u32, rgb: &[u8], encoding: Encoding) -> Frame {
    let lut: Vec<f32> = (0..=255u8).map(|b| decode_channel(b, encoding)).collect();
    let pixels = rgb
        .chunks_exact(3)
        .map(|c| {
            Vec3::new(
                lut[usize::from(c[0])],
                lut[usize::from(c[1])],
                lut[usize::from(c[2])],
            )
        })
        .collect();
    Frame::from_pixels(width, height, pixels)
}

/// |actual - reference| per channel, scaled so the largest difference is 1 (small differences
/// would otherwise be invisible); pixels that are NaN or infinite in the original frame are
/// magenta.
fn amplified_difference(
    original: &Frame,
    actual: &Frame,
    reference: &Frame,
    max_abs: f32,
) -> Frame {
    let gain = if max_abs > 0.0 { 1.0 / max_abs } else { 0.0 };
    let pixels = original
        .pixels
        .iter()
        .zip(actual.pixels.iter().zip(&reference.pixels))
        .map(|(o, (a, r))| {
            if o.is_finite() {
                (*a - *r).abs() * gain
            } else {
                Vec3::new(1.0, 0.0, 1.0)
            }
        })
        .collect();
    Frame::from_pixels(actual.width, actual.height, pixels)
}

fn check_frame(which: &'static str, frame: &Frame) -> Result<(), CompareError> {
    if frame.pixels.len() as u64 != u64::from(frame.width) * u64::from(frame.height) {
        return Err(CompareError::InvalidFrame {
            which,
            width: frame.width,
            height: frame.height,
            len: frame.pixels.len(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scene-like test image: a lit sphere with a highlight on a gradient, in linear radiance.
    fn sphere(width: u32, height: u32, shift: f32) -> Frame {
        let mut frame = Frame::new(width, height);
        for y in 0..height {
            for x in 0..width {
                let u = (x as f32 - shift) / width as f32 * 2.0 - 1.0;
                let v = y as f32 / height as f32 * 2.0 - 1.0;
                let r2 = u * u + v * v;
                let colour = if r2 < 0.5 {
                    let n = Vec3::new(u, -v, (0.5 - r2).sqrt()).normalize();
                    let l = Vec3::new(0.4, 0.6, 0.7).normalize();
                    let h = (l + Vec3::Z).normalize();
                    Vec3::new(0.8, 0.3, 0.2) * n.dot(l).max(0.0)
                        + Vec3::ONE * n.dot(h).max(0.0).powf(40.0)
                } else {
                    Vec3::splat(0.05 + 0.1 * (y as f32 / height as f32))
                };
                frame.set(x, y, colour);
            }
        }
        frame
    }

    fn noisy(frame: &Frame, amplitude: f32) -> Frame {
        let mut state = 0x2545_f491_u32;
        let mut out = frame.clone();
        for p in &mut out.pixels {
            for c in 0..3 {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                let r = (state as f32 / u32::MAX as f32) * 2.0 - 1.0;
                p[c] = (p[c] + r * amplitude).max(0.0);
            }
        }
        out
    }

    const FLIP: Metric = Metric::Flip { max_mean: 0.01 };

    #[test]
    fn identical_frames_pass_with_zero_error() {
        let a = sphere(64, 48, 0.0);
        for metric in [FLIP, Metric::Rmse { max: 0.0 }] {
            let c = compare_frames(&a, &a, metric).unwrap();
            assert!(c.passed, "{}", c.summary());
            assert_eq!((c.rmse, c.max_abs, c.non_finite), (0.0, 0.0, 0));
        }
        let c = compare_frames(&a, &a, FLIP).unwrap();
        assert_eq!(c.flip_mean, Some(0.0));
        let bytes = encode_rgb8(&a, Encoding::Srgb);
        assert_eq!(flip_mean(&bytes, &bytes, 64, 48), 0.0);
    }

    #[test]
    fn shifted_and_noisy_frames_fail() {
        let a = sphere(64, 48, 0.0);
        let shifted = compare_frames(&sphere(64, 48, 4.0), &a, FLIP).unwrap();
        assert!(!shifted.passed, "{}", shifted.summary());
        let noise = compare_frames(&noisy(&a, 0.2), &a, FLIP).unwrap();
        assert!(!noise.passed, "{}", noise.summary());
        let rmse = compare_frames(&noisy(&a, 0.2), &a, Metric::Rmse { max: 0.01 }).unwrap();
        assert!(!rmse.passed && rmse.rmse > 0.05 && rmse.flip_mean.is_none());
    }

    #[test]
    fn one_lsb_of_rounding_noise_passes_flip() {
        // Drivers round differently by one step of the 8-bit encoding; a FLIP threshold of 0.01
        // must forgive that on every pixel at once.
        let a = sphere(96, 64, 0.0);
        let bytes = encode_rgb8(&a, Encoding::Srgb);
        let nudged: Vec<u8> = bytes
            .iter()
            .enumerate()
            .map(|(i, &b)| {
                if i % 2 == 0 {
                    b.saturating_add(1)
                } else {
                    b.saturating_sub(1)
                }
            })
            .collect();
        let mean = flip_mean(&nudged, &bytes, 96, 64);
        eprintln!("1-LSB FLIP mean: {mean}");
        assert!(mean > 0.0 && mean < 0.01, "{mean}");
    }

    /// The sphere with its specular highlight painted out: a small region (about 0.5% of the
    /// pixels) with a large error.
    fn without_highlight(frame: &Frame) -> Frame {
        let mut out = frame.clone();
        for p in &mut out.pixels {
            if p.min_element() > 0.9 {
                *p = Vec3::new(0.5, 0.2, 0.1);
            }
        }
        out
    }

    #[test]
    fn a_missing_highlight_passes_the_mean_but_fails_the_percentile() {
        let a = sphere(192, 128, 0.0);
        let b = without_highlight(&a);
        let changed = a
            .pixels
            .iter()
            .zip(&b.pixels)
            .filter(|(x, y)| x != y)
            .count();
        assert!(
            changed > 0 && changed * 100 < a.pixels.len(),
            "{changed} of {} pixels changed",
            a.pixels.len()
        );
        // The mean over the whole frame stays under the usual golden threshold...
        let mean = compare_frames(&b, &a, FLIP).unwrap();
        assert!(mean.passed, "{}", mean.summary());
        // ...while the 99th percentile sees the highlight's pixels (about 0.6% of the frame, 1%
        // with the error ꟻLIP spreads around them): 0.28 here, far above the 1-LSB rounding
        // level (about 0.004, see one_lsb_of_rounding_noise_passes_flip), so 0.1 separates them.
        let p = Metric::FlipPercentile {
            percentile: 99.0,
            max: 0.1,
        };
        let c = compare_frames(&b, &a, p).unwrap();
        assert!(!c.passed, "{}", c.summary());
        assert!(c.flip_percentile.unwrap() > 0.1 && c.flip_mean == mean.flip_mean);
        assert!(
            c.summary().contains("99th-percentile FLIP"),
            "{}",
            c.summary()
        );
        // Identical frames pass it with zero.
        let same = compare_frames(&a, &a, p).unwrap();
        assert!(same.passed && same.flip_percentile == Some(0.0));
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let map = FlipErrorMap {
            width: 10,
            height: 1,
            values: (1..=10).rev().map(|v| v as f32 / 10.0).collect(),
            mean: 0.55,
        };
        assert_eq!(map.percentile(100.0), 1.0);
        assert_eq!(map.percentile(50.0), 0.5);
        assert_eq!(map.percentile(91.0), 1.0);
        assert_eq!(map.percentile(0.1), 0.1);
        assert!(map.percentile(0.0).is_nan() && map.percentile(101.0).is_nan());
        assert!(map.percentile(f32::NAN).is_nan());
    }

    #[test]
    fn non_finite_pixels_never_pass() {
        let a = sphere(16, 16, 0.0);
        let mut b = a.clone();
        b.set(3, 3, Vec3::new(f32::NAN, 0.0, 0.0));
        b.set(4, 3, Vec3::splat(f32::INFINITY));
        let c = compare_frames(&b, &a, Metric::Rmse { max: 1.0 }).unwrap();
        assert_eq!(c.non_finite, 2);
        assert!(!c.passed && c.rmse == 0.0 && c.summary().contains("NaN"));
    }

    #[test]
    fn bad_sizes_are_errors_not_panics() {
        let a = sphere(16, 16, 0.0);
        assert!(matches!(
            compare_frames(&a, &sphere(16, 15, 0.0), FLIP),
            Err(CompareError::SizeMismatch { .. })
        ));
        let broken = Frame::from_pixels(16, 16, vec![Vec3::ZERO; 3]);
        assert!(compare_frames(&broken, &a, FLIP).is_err());
        assert!(flip_mean(&[0; 9], &[0; 12], 2, 2).is_nan());
        assert!(flip_error_map(&[0; 12], &[0; 12], 2, 2).is_ok());
        assert_eq!(flip_mean(&[], &[], 0, 7), 0.0);
        assert!(
            compare_frames(&Frame::new(0, 0), &Frame::new(0, 0), FLIP)
                .unwrap()
                .passed
        );
    }

    #[test]
    fn magma_map_matches_nv_flip() {
        let a = encode_rgb8(&sphere(20, 10, 0.0), Encoding::Srgb);
        let b = encode_rgb8(&sphere(20, 10, 3.0), Encoding::Srgb);
        let map = flip_error_map(&a, &b, 20, 10).unwrap();
        let ours = map.to_magma_rgb8();
        let theirs = nv_flip::FlipImageFloat::with_data(20, 10, &map.values)
            .apply_color_lut(&nv_flip::magma_lut())
            .to_vec();
        assert_eq!(ours, theirs);
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn missing_reference_fails_unless_blessed() {
        let dir = tempfile::tempdir().unwrap();
        let reference = dir.path().join("golden/room.png");
        let frame = sphere(40, 30, 0.0);

        let err = check_golden_with(&frame, &reference, Encoding::Srgb, FLIP, false).unwrap_err();
        assert!(matches!(err, CompareError::MissingReference { .. }));
        assert!(err.to_string().contains("LAMPA_BLESS=1"), "{err}");
        assert!(names(dir.path()).is_empty(), "nothing is written silently");

        let blessed = check_golden_with(&frame, &reference, Encoding::Srgb, FLIP, true).unwrap();
        assert!(blessed.passed && blessed.blessed);
        assert_eq!(names(&dir.path().join("golden")), ["room.png"]);

        // The blessed reference now matches exactly, without blessing.
        let again = check_golden_with(&frame, &reference, Encoding::Srgb, FLIP, false).unwrap();
        assert!(again.passed && !again.blessed);
        assert_eq!((again.flip_mean, again.rmse), (Some(0.0), 0.0));
    }

    #[test]
    fn failed_check_writes_actual_and_difference() {
        for (metric, encoding) in [
            (FLIP, Encoding::Srgb),
            (Metric::Rmse { max: 0.01 }, Encoding::Linear),
        ] {
            let dir = tempfile::tempdir().unwrap();
            let reference = dir.path().join("room.png");
            let good = sphere(40, 30, 0.0);
            capture::write_png(&reference, &good, encoding).unwrap();
            let before = std::fs::read(&reference).unwrap();

            let bad = noisy(&sphere(40, 30, 3.0), 0.1);
            let err = check_golden_with(&bad, &reference, encoding, metric, false).unwrap_err();
            let message = err.to_string();
            let CompareError::Mismatch { comparison, .. } = &err else {
                panic!("{err:?}");
            };
            assert!(!comparison.passed);
            for needle in [
                "room-actual.png",
                "room-difference.png",
                "exceeds the threshold 0.01",
                "LAMPA_BLESS=1",
            ] {
                assert!(message.contains(needle), "{needle:?} not in {message}");
            }
            assert!(message.contains(&comparison.value().to_string()));
            assert_eq!(
                names(dir.path()),
                ["room-actual.png", "room-difference.png", "room.png"]
            );
            assert_eq!(
                std::fs::read(&reference).unwrap(),
                before,
                "reference untouched"
            );

            // The actual image is this run's, in the reference's encoding.
            let actual = image::open(dir.path().join("room-actual.png")).unwrap();
            assert_eq!(actual.into_rgb8().into_raw(), encode_rgb8(&bad, encoding));
            let diff = image::open(dir.path().join("room-difference.png")).unwrap();
            assert_eq!((diff.width(), diff.height()), (40, 30));

            // A later pass clears the stale failure images.
            check_golden_with(&good, &reference, encoding, metric, false).unwrap();
            assert_eq!(names(dir.path()), ["room.png"]);
        }
    }

    #[test]
    fn blessing_replaces_a_failing_reference() {
        let dir = tempfile::tempdir().unwrap();
        let reference = dir.path().join("room.png");
        capture::write_png(&reference, &sphere(40, 30, 0.0), Encoding::Srgb).unwrap();
        let new = sphere(40, 30, 5.0);
        let c = check_golden_with(&new, &reference, Encoding::Srgb, FLIP, true).unwrap();
        assert!(c.passed && c.blessed && c.flip_mean.unwrap() > 0.01);
        let now = check_golden_with(&new, &reference, Encoding::Srgb, FLIP, false).unwrap();
        assert_eq!(now.flip_mean, Some(0.0));
        assert_eq!(names(dir.path()), ["room.png"]);
    }

    #[test]
    fn golden_size_mismatch_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let reference = dir.path().join("room.png");
        capture::write_png(&reference, &sphere(40, 30, 0.0), Encoding::Srgb).unwrap();
        let err = check_golden_with(
            &sphere(41, 30, 0.0),
            &reference,
            Encoding::Srgb,
            FLIP,
            false,
        )
        .unwrap_err();
        assert!(
            matches!(err, CompareError::GoldenSizeMismatch { .. }),
            "{err}"
        );
        assert!(err.to_string().contains("40x30") && err.to_string().contains("41x30"));
        assert_eq!(names(dir.path()), ["room-actual.png", "room.png"]);
    }

    #[test]
    fn unreadable_reference_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let reference = dir.path().join("room.png");
        std::fs::write(&reference, b"not a png").unwrap();
        let err = check_golden_with(&sphere(8, 8, 0.0), &reference, Encoding::Srgb, FLIP, false)
            .unwrap_err();
        assert!(matches!(err, CompareError::ReadReference { .. }), "{err}");
    }

    #[test]
    fn golden_of_an_hdr_frame_compares_what_the_png_holds() {
        // Values above 1 clamp in the PNG; the comparison quantises this run the same way, so
        // the frame matches its own reference exactly.
        let dir = tempfile::tempdir().unwrap();
        let reference = dir.path().join("hdr.png");
        let mut frame = sphere(20, 20, 0.0);
        frame.set(10, 10, Vec3::splat(5.0));
        capture::write_png(&reference, &frame, Encoding::Srgb).unwrap();
        let c = check_golden_with(
            &frame,
            &reference,
            Encoding::Srgb,
            Metric::Rmse { max: 0.0 },
            false,
        )
        .unwrap();
        assert!(c.passed && c.rmse == 0.0);
        // A NaN in the frame fails even though its PNG would look identical where it is black.
        frame.set(0, 0, Vec3::NAN);
        let err = check_golden_with(
            &frame,
            &reference,
            Encoding::Srgb,
            Metric::Rmse { max: 1.0 },
            false,
        )
        .unwrap_err();
        assert!(err.to_string().contains("NaN"), "{err}");
        // Nor is it blessed over the reference, or written as a new one.
        let before = std::fs::read(&reference).unwrap();
        let err = check_golden_with(&frame, &reference, Encoding::Srgb, FLIP, true).unwrap_err();
        assert!(
            matches!(err, CompareError::NonFiniteBless { count: 1, .. }),
            "{err}"
        );
        assert_eq!(std::fs::read(&reference).unwrap(), before);
        let new = dir.path().join("new.png");
        assert!(check_golden_with(&frame, &new, Encoding::Srgb, FLIP, true).is_err());
        assert!(!new.exists());
    }

    #[test]
    #[should_panic(expected = "does not exist")]
    fn assert_golden_panics_with_the_message() {
        let dir = tempfile::tempdir().unwrap();
        // The process environment is shared with parallel tests; this one only reads it, and no
        // test sets LAMPA_BLESS.
        if std::env::var_os(BLESS_VAR).is_some() {
            panic!("does not exist (skipped: {BLESS_VAR} is set for this run)");
        }
        assert_golden(
            &sphere(8, 8, 0.0),
            &dir.path().join("x.png"),
            Encoding::Srgb,
            FLIP,
        );
    }
}
