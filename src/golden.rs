//! Golden-image tests, as users of insta or wgpu's test harness expect them: a builder that
//! names the reference, the metric and the encoding; references written only when asked; a
//! distinct outcome for a newly written reference; failure images under `target/`, never in the
//! source tree; the encoding and lampa's version recorded in the reference itself.
//!
//! ```
//! use lampa::{Bless, Frame, Golden, GoldenOutcome, Metric};
//! let frame = Frame::new(8, 8); // from Renderer::render in a real test
//! let dir = tempfile::tempdir()?; // tests/golden/ by default
//! let golden = Golden::new("black-square")
//!     .folder(dir.path())
//!     .metric(Metric::Flip { max_mean: 0.01 })
//!     .pixel_tolerance(2, 0.001); // and at most 0.1 % of pixels more than 2 levels off
//! let first = golden.clone().bless(Bless::New).check(&frame)?;
//! assert!(matches!(first, GoldenOutcome::WroteNew { .. }));
//! assert!(matches!(golden.assert(&frame), GoldenOutcome::Matched(_)));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! References live in `tests/golden/<name>.png` under the crate being tested (the folder of
//! `CARGO_MANIFEST_DIR`, else the current one), or in [`Golden::folder`]. A missing reference is
//! a failure unless blessing is asked for: [`Golden::bless`] in code, or `LAMPA_BLESS=new` (write
//! missing references) or `LAMPA_BLESS=all` (also replace failing ones; `1` means `all`).
//!
//! Each reference PNG holds two text chunks, `lampa-encoding` (`srgb` or `linear`) and
//! `lampa-version`. A reference recorded in another encoding than the check's is an error that
//! says so (comparing sRGB bytes as linear fails with no other hint); a reference from another
//! lampa version is compared as usual, and a failure names both versions.

use std::path::{Path, PathBuf};

use crate::compare::{self, CompareError, Comparison, Metric, BLESS_VAR};
use crate::{Encoding, Frame};

/// The text chunk keyword of a reference's encoding.
pub const ENCODING_KEY: &str = "lampa-encoding";
/// The text chunk keyword of the lampa version that wrote a reference.
pub const VERSION_KEY: &str = "lampa-version";

/// When a check may write its reference.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bless {
    /// Never: a missing or failing reference is a failure (CI).
    Never,
    /// Write missing references; compare existing ones.
    New,
    /// Write missing references and replace failing ones.
    All,
}

impl Bless {
    /// What `LAMPA_BLESS` asks for: `new`, `all` (or `1`), else [`Bless::Never`].
    pub fn from_env() -> Bless {
        match std::env::var(BLESS_VAR).as_deref() {
            Ok("new") => Bless::New,
            Ok("all") | Ok("1") => Bless::All,
            _ => Bless::Never,
        }
    }
}

/// How a golden check went, when it did not fail.
#[derive(Debug)]
pub enum GoldenOutcome {
    /// The reference existed and this run's image matched it.
    Matched(Comparison),
    /// There was no reference; this run's image was written as a new one (look at it, commit it).
    WroteNew {
        /// The reference written.
        path: PathBuf,
    },
    /// The reference did not match and was replaced by this run's image.
    Replaced {
        /// The reference replaced.
        path: PathBuf,
        /// How the old reference compared; `None` when its size differed.
        comparison: Option<Comparison>,
    },
}

/// At most `fraction` of the pixels may have a channel more than `levels` 8-bit steps from the
/// reference (as stored: after encoding).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelTolerance {
    /// Largest difference of a channel, in 8-bit steps, that does not count.
    pub levels: u8,
    /// The fraction of pixels (0 to 1) allowed beyond it.
    pub fraction: f64,
}

/// A golden-image check: see the [module](self) documentation.
#[derive(Clone, Debug)]
pub struct Golden {
    name: String,
    folder: PathBuf,
    artefacts: PathBuf,
    metric: Metric,
    encoding: Encoding,
    bless: Option<Bless>,
    tolerance: Option<PixelTolerance>,
}

fn crate_root() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR").map_or_else(|| PathBuf::from("."), PathBuf::from)
}

impl Golden {
    /// The check of reference `tests/golden/<name>.png`: ꟻLIP mean up to 0.01, sRGB, artefacts
    /// in `target/lampa-golden/` (under `CARGO_TARGET_DIR` when set), blessing as `LAMPA_BLESS`
    /// says.
    pub fn new(name: &str) -> Golden {
        let target = std::env::var_os("CARGO_TARGET_DIR")
            .map_or_else(|| crate_root().join("target"), PathBuf::from);
        Golden {
            name: name.to_string(),
            folder: crate_root().join("tests").join("golden"),
            artefacts: target.join("lampa-golden"),
            metric: Metric::Flip { max_mean: 0.01 },
            encoding: Encoding::Srgb,
            bless: None,
            tolerance: None,
        }
    }

    /// The folder the reference lives in.
    pub fn folder(self, folder: impl Into<PathBuf>) -> Golden {
        Golden {
            folder: folder.into(),
            ..self
        }
    }

    /// The folder a failure writes `<name>-actual.png` and `<name>-difference.png` into.
    pub fn artefacts(self, folder: impl Into<PathBuf>) -> Golden {
        Golden {
            artefacts: folder.into(),
            ..self
        }
    }

    /// The metric and threshold the comparison is judged by.
    pub fn metric(self, metric: Metric) -> Golden {
        Golden { metric, ..self }
    }

    /// The encoding the reference is stored in (and this run's image quantised through).
    pub fn encoding(self, encoding: Encoding) -> Golden {
        Golden { encoding, ..self }
    }

    /// Blessing decided in code, overriding `LAMPA_BLESS`.
    pub fn bless(self, bless: Bless) -> Golden {
        Golden {
            bless: Some(bless),
            ..self
        }
    }

    /// Also require that at most `fraction` of the pixels differ by more than `levels` 8-bit
    /// steps in any channel: the metric bounds the overall error, this a local one.
    pub fn pixel_tolerance(self, levels: u8, fraction: f64) -> Golden {
        Golden {
            tolerance: Some(PixelTolerance { levels, fraction }),
            ..self
        }
    }

    /// The reference's path.
    pub fn reference(&self) -> PathBuf {
        self.folder.join(format!("{}.png", self.name))
    }

    /// Compares `frame` with the reference, writing it or failure images as the module
    /// documentation says.
    pub fn check(&self, frame: &Frame) -> Result<GoldenOutcome, GoldenError> {
        // An 8-bit frame (an 8-bit target's) is held as the radiance its bytes decode to.
        let frame = &*frame.to_linear();
        let bless = self.bless.unwrap_or_else(Bless::from_env);
        let reference = self.reference();
        let missing = matches!(
            std::fs::metadata(&reference),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound
        );
        if missing {
            if bless == Bless::Never {
                return Err(GoldenError::Missing { path: reference });
            }
            self.write_reference(frame)?;
            return Ok(GoldenOutcome::WroteNew { path: reference });
        }
        let stored = read_reference(&reference)?;
        if let Some(recorded) = stored.encoding {
            if recorded != self.encoding {
                return Err(GoldenError::EncodingMismatch {
                    path: reference,
                    recorded,
                    asked: self.encoding,
                });
            }
        }
        if (stored.width, stored.height) != (frame.width, frame.height) {
            if bless == Bless::All {
                self.write_reference(frame)?;
                return Ok(GoldenOutcome::Replaced {
                    path: reference,
                    comparison: None,
                });
            }
            return Err(CompareError::SizeMismatch {
                actual: (frame.width, frame.height),
                reference: (stored.width, stored.height),
            }
            .into());
        }
        let quantised = compare::compare_quantised(
            frame,
            &stored.rgb,
            stored.width,
            stored.height,
            self.encoding,
            self.metric,
        )?;
        match self.judge(&quantised, &stored) {
            None => {
                let _ = std::fs::remove_file(self.actual_path());
                let _ = std::fs::remove_file(self.difference_path());
                Ok(GoldenOutcome::Matched(quantised.comparison))
            }
            Some(_) if bless == Bless::All && quantised.comparison.non_finite == 0 => {
                self.write_reference(frame)?;
                Ok(GoldenOutcome::Replaced {
                    path: reference,
                    comparison: Some(quantised.comparison),
                })
            }
            Some(summary) => {
                std::fs::create_dir_all(&self.artefacts).map_err(|e| GoldenError::Io {
                    path: self.artefacts.clone(),
                    error: e,
                })?;
                let actual = self.actual_path();
                write_tagged_png(&actual, frame, self.encoding)?;
                let difference = self.difference_path();
                compare::write_difference(&difference, frame, &quantised)?;
                Err(GoldenError::Mismatch {
                    reference,
                    summary,
                    versions: match stored.version {
                        Some(v) if v != env!("CARGO_PKG_VERSION") => format!(
                            " (the reference was written by lampa {v}, this is lampa {})",
                            env!("CARGO_PKG_VERSION")
                        ),
                        _ => String::new(),
                    },
                    actual,
                    difference,
                })
            }
        }
    }

    /// [`Golden::check`], panicking with its message: for tests.
    #[track_caller]
    pub fn assert(&self, frame: &Frame) -> GoldenOutcome {
        match self.check(frame) {
            Ok(outcome) => outcome,
            Err(error) => panic!("{error}"),
        }
    }

    fn actual_path(&self) -> PathBuf {
        self.artefacts.join(format!("{}-actual.png", self.name))
    }

    fn difference_path(&self) -> PathBuf {
        self.artefacts.join(format!("{}-difference.png", self.name))
    }

    fn write_reference(&self, frame: &Frame) -> Result<(), GoldenError> {
        let non_finite = frame.pixels.iter().filter(|p| !p.is_finite()).count();
        if non_finite > 0 {
            return Err(CompareError::NonFiniteBless {
                path: self.reference(),
                count: non_finite,
            }
            .into());
        }
        std::fs::create_dir_all(&self.folder).map_err(|e| GoldenError::Io {
            path: self.folder.clone(),
            error: e,
        })?;
        write_tagged_png(&self.reference(), frame, self.encoding)
    }

    /// What is wrong with the comparison, or `None` when it passes.
    fn judge(&self, q: &compare::Quantised, stored: &Stored) -> Option<String> {
        let mut summary = Vec::new();
        if !q.comparison.passed {
            summary.push(q.comparison.summary());
        }
        if let Some(t) = self.tolerance {
            let off = q
                .actual_rgb
                .chunks_exact(3)
                .zip(stored.rgb.chunks_exact(3))
                .filter(|(a, b)| a.iter().zip(*b).any(|(x, y)| x.abs_diff(*y) > t.levels))
                .count();
            let pixels = (stored.width as usize * stored.height as usize).max(1);
            let fraction = off as f64 / pixels as f64;
            if fraction > t.fraction {
                summary.push(format!(
                    "{off} pixels ({:.4} %) differ by more than {} levels, more than the {:.4} % \
                     allowed",
                    100.0 * fraction,
                    t.levels,
                    100.0 * t.fraction
                ));
            }
        }
        (!summary.is_empty()).then(|| summary.join("; "))
    }
}

/// Why a golden check failed.
#[derive(Debug, thiserror::Error)]
pub enum GoldenError {
    /// No reference, and blessing was not asked for.
    #[error("golden image {} does not exist; to create it from this run's image, run once with {BLESS_VAR}=new (e.g. `{BLESS_VAR}=new cargo test`) or Golden::bless(Bless::New), look at the image it writes and commit it", .path.display())]
    Missing {
        /// The reference looked for.
        path: PathBuf,
    },
    /// The reference was recorded in another encoding than the check asks for.
    #[error("golden image {} was recorded as {recorded:?} but is checked as {asked:?}: give Golden::encoding the reference's encoding, or bless a new reference", .path.display())]
    EncodingMismatch {
        /// The reference.
        path: PathBuf,
        /// The encoding its text chunk records.
        recorded: Encoding,
        /// The check's encoding.
        asked: Encoding,
    },
    /// The image did not match.
    #[error("golden image {} does not match: {summary}{versions}; wrote {} and {}; if the new image is right, run with {BLESS_VAR}=all to make it the reference", .reference.display(), .actual.display(), .difference.display())]
    Mismatch {
        /// The reference.
        reference: PathBuf,
        /// What was off, with the values and thresholds.
        summary: String,
        /// Which lampa versions wrote the reference and ran the check, where they differ.
        versions: String,
        /// This run's image.
        actual: PathBuf,
        /// The difference image.
        difference: PathBuf,
    },
    /// The reference could not be read or decoded.
    #[error("cannot read golden image {}: {reason}; it must be an 8-bit RGB PNG (delete it and bless a new one)", .path.display())]
    Read {
        /// The reference.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A folder could not be created.
    #[error("cannot create {}: {error}", .path.display())]
    Io {
        /// The folder.
        path: PathBuf,
        /// The error.
        error: std::io::Error,
    },
    /// Comparing or writing failed.
    #[error(transparent)]
    Compare(#[from] CompareError),
}

impl From<crate::capture::CaptureError> for GoldenError {
    fn from(e: crate::capture::CaptureError) -> Self {
        GoldenError::Compare(CompareError::Write(e))
    }
}

struct Stored {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
    encoding: Option<Encoding>,
    version: Option<String>,
}

fn read_reference(path: &Path) -> Result<Stored, GoldenError> {
    let read_error = |reason: String| GoldenError::Read {
        path: path.to_path_buf(),
        reason,
    };
    let file = std::fs::File::open(path).map_err(|e| read_error(e.to_string()))?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(|e| read_error(e.to_string()))?;
    let text = |key: &str| {
        let info = reader.info();
        info.uncompressed_latin1_text
            .iter()
            .find(|c| c.keyword == key)
            .map(|c| c.text.clone())
    };
    let encoding = match text(ENCODING_KEY).as_deref() {
        Some("srgb") => Some(Encoding::Srgb),
        Some("linear") => Some(Encoding::Linear),
        Some(other) => return Err(read_error(format!("unknown {ENCODING_KEY} `{other}`"))),
        None => None,
    };
    let version = text(VERSION_KEY);
    let mut buffer = vec![0; reader.output_buffer_size().unwrap_or(0)];
    let info = reader
        .next_frame(&mut buffer)
        .map_err(|e| read_error(e.to_string()))?;
    let bytes = &buffer[..info.buffer_size()];
    let rgb: Vec<u8> = match info.color_type {
        png::ColorType::Rgb => bytes.to_vec(),
        png::ColorType::Rgba => bytes
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => bytes.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => bytes
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        png::ColorType::Indexed => return Err(read_error("an indexed PNG".into())),
    };
    Ok(Stored {
        width: info.width,
        height: info.height,
        rgb,
        encoding,
        version,
    })
}

/// `frame` as an 8-bit RGB PNG in `encoding`, with the encoding and lampa's version in text
/// chunks, written whole or not at all.
fn write_tagged_png(path: &Path, frame: &Frame, encoding: Encoding) -> Result<(), GoldenError> {
    let rgb = crate::capture::encode_rgb8(frame, encoding);
    let mut bytes = Vec::new();
    let encode = |bytes: &mut Vec<u8>| -> Result<(), png::EncodingError> {
        let mut encoder = png::Encoder::new(&mut *bytes, frame.width, frame.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let name = match encoding {
            Encoding::Srgb => "srgb",
            Encoding::Linear => "linear",
        };
        encoder.add_text_chunk(ENCODING_KEY.into(), name.into())?;
        encoder.add_text_chunk(VERSION_KEY.into(), env!("CARGO_PKG_VERSION").into())?;
        let mut writer = encoder.write_header()?;
        writer.write_image_data(&rgb)?;
        writer.finish()
    };
    encode(&mut bytes).map_err(|e| crate::capture::CaptureError::Encode {
        path: path.to_path_buf(),
        format: "PNG",
        reason: e.to_string(),
    })?;
    crate::capture::write_bytes(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// A gradient with a bright disc: smooth areas and an edge.
    fn image(shift: f32) -> Frame {
        let mut frame = Frame::new(24, 16);
        for y in 0..16 {
            for x in 0..24 {
                let (u, v) = (x as f32 - 12.0 - shift, y as f32 - 8.0);
                let c = if u * u + v * v < 25.0 {
                    Vec3::new(0.9, 0.6, 0.3)
                } else {
                    Vec3::splat(0.02 * y as f32)
                };
                frame.set(x, y, c);
            }
        }
        frame
    }

    fn golden(dir: &tempfile::TempDir) -> Golden {
        Golden::new("g")
            .folder(dir.path().join("golden"))
            .artefacts(dir.path().join("artefacts"))
            .bless(Bless::Never)
    }

    #[test]
    fn a_missing_reference_fails_unless_blessing_is_asked_for() {
        let dir = tempfile::tempdir().expect("temp dir");
        let e = golden(&dir).check(&image(0.0)).expect_err("missing");
        assert!(matches!(e, GoldenError::Missing { .. }), "{e}");
        assert!(e.to_string().contains("LAMPA_BLESS=new"), "{e}");
        let wrote = golden(&dir)
            .bless(Bless::New)
            .check(&image(0.0))
            .expect("bless");
        assert!(matches!(wrote, GoldenOutcome::WroteNew { .. }), "{wrote:?}");
        let stored = read_reference(&golden(&dir).reference()).expect("readable");
        assert_eq!(stored.encoding, Some(Encoding::Srgb));
        assert_eq!(stored.version.as_deref(), Some(env!("CARGO_PKG_VERSION")));
        let again = golden(&dir).check(&image(0.0)).expect("matches itself");
        assert!(matches!(again, GoldenOutcome::Matched(_)), "{again:?}");
    }

    #[test]
    fn a_failure_writes_its_images_under_the_artefact_folder() {
        let dir = tempfile::tempdir().expect("temp dir");
        golden(&dir)
            .bless(Bless::New)
            .check(&image(0.0))
            .expect("bless");
        let e = golden(&dir).check(&image(3.0)).expect_err("moved disc");
        let GoldenError::Mismatch {
            actual, difference, ..
        } = &e
        else {
            panic!("{e}");
        };
        assert!(actual.starts_with(dir.path().join("artefacts")) && actual.exists());
        assert!(difference.exists());
        assert!(
            !dir.path().join("golden/g-actual.png").exists(),
            "not beside the reference"
        );
        // `new` does not replace a failing reference; `all` does, and says so.
        assert!(golden(&dir).bless(Bless::New).check(&image(3.0)).is_err());
        let replaced = golden(&dir)
            .bless(Bless::All)
            .check(&image(3.0))
            .expect("all");
        assert!(matches!(
            replaced,
            GoldenOutcome::Replaced {
                comparison: Some(_),
                ..
            }
        ));
        golden(&dir).check(&image(3.0)).expect("the new reference");
        assert!(!actual.exists(), "stale artefacts removed on a pass");
    }

    #[test]
    fn the_recorded_encoding_is_checked() {
        let dir = tempfile::tempdir().expect("temp dir");
        golden(&dir)
            .bless(Bless::New)
            .check(&image(0.0))
            .expect("bless");
        let e = golden(&dir)
            .encoding(Encoding::Linear)
            .check(&image(0.0))
            .expect_err("recorded as sRGB");
        assert!(matches!(e, GoldenError::EncodingMismatch { .. }), "{e}");
        assert!(
            e.to_string()
                .contains("recorded as Srgb but is checked as Linear"),
            "{e}"
        );
    }

    #[test]
    fn a_reference_without_text_chunks_is_compared_as_asked() {
        let dir = tempfile::tempdir().expect("temp dir");
        std::fs::create_dir_all(dir.path().join("golden")).expect("folder");
        crate::capture::write_png(&golden(&dir).reference(), &image(0.0), Encoding::Linear)
            .expect("write");
        let g = golden(&dir).encoding(Encoding::Linear);
        assert!(matches!(
            g.check(&image(0.0)),
            Ok(GoldenOutcome::Matched(_))
        ));
    }

    #[test]
    fn the_pixel_tolerance_bounds_the_fraction_of_pixels_off() {
        let dir = tempfile::tempdir().expect("temp dir");
        let loose = Metric::Rmse { max: 1.0 };
        golden(&dir)
            .bless(Bless::New)
            .check(&image(0.0))
            .expect("bless");
        let mut spoilt = image(0.0);
        for x in 0..4 {
            spoilt.set(x, 0, Vec3::ONE); // 4 of 384 pixels: 1.04 %
        }
        golden(&dir)
            .metric(loose)
            .check(&spoilt)
            .expect("the metric alone passes");
        let strict = golden(&dir).metric(loose).pixel_tolerance(2, 0.01);
        let e = strict.check(&spoilt).expect_err("more than 1 % off");
        assert!(
            e.to_string()
                .contains("4 pixels (1.0417 %) differ by more than 2 levels"),
            "{e}"
        );
        let enough = golden(&dir).metric(loose).pixel_tolerance(2, 0.011);
        enough.check(&spoilt).expect("within 1.1 %");
    }
}
