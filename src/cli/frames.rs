//! Which frames `lampa render` is asked for and where each one goes. The frames are a range,
//! never a list: `--frames 0..4294967295` or a day-long animation at 1000 fps costs nothing
//! until a frame is rendered.

use lampa::capture::{self, CaptureError, OutputKind};
use lampa::scene::Animation;
use lampa::Error;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// The frames asked for.
#[derive(Clone, Debug, PartialEq)]
enum Frames {
    /// `--time T`: one frame at T seconds (numbered as the nearest frame, for `{frame}`).
    At { frame: u32, time: f64 },
    /// `--frames A..B`, `--all-frames`, a GIF's default, or frame 0.
    Range(Range<u32>),
}

/// The frames of one render and the file each goes to.
pub struct Selection {
    frames: Frames,
    animation: Animation,
    template: String,
    /// Whether the output name carries the frame number (`{frame}` expanded).
    numbered: bool,
}

impl Selection {
    /// Reads `--time`, `--frames` and `--all-frames` against the scene's animation and checks
    /// that OUT can name them: every error here is a usage error (exit 2), before any work.
    pub fn new(
        animation: &Animation,
        time: Option<f64>,
        range: Option<&str>,
        all_frames: bool,
        kind: OutputKind,
        output: &str,
    ) -> Result<Selection, Error> {
        let count = animation.frame_count();
        let frames = if let Some(t) = time {
            if !t.is_finite() {
                return Err(Error::Usage(format!(
                    "--time {t}: must be a finite number of seconds"
                )));
            }
            Frames::At {
                frame: (t * animation.fps).round().max(0.0) as u32,
                time: t,
            }
        } else if let Some(spec) = range {
            Frames::Range(parse_range(spec, count)?)
        } else if all_frames || kind == OutputKind::Gif {
            Frames::Range(0..count)
        } else {
            Frames::Range(0..1)
        };
        let placeholder = capture::has_frame_placeholder(output);
        if kind == OutputKind::Gif && placeholder {
            return Err(Error::Usage(format!(
                "-o {output}: a .gif holds every frame in one file, so a `{{frame}}` placeholder \
                 in its name would never be expanded; remove it, or write numbered frames \
                 (frames/room_{{frame:04}}.png)"
            )));
        }
        let len = match &frames {
            Frames::At { .. } => 1,
            Frames::Range(r) => r.len(),
        };
        if len > 1 && kind != OutputKind::Gif && !placeholder {
            return Err(Error::Usage(format!(
                "{len} frames asked for, but OUT `{output}` has no `{{frame}}` placeholder to \
                 number them (e.g. frames/room_{{frame:04}}.png), and is not a .gif"
            )));
        }
        Ok(Selection {
            frames,
            animation: animation.clone(),
            template: output.to_string(),
            numbered: kind != OutputKind::Gif && placeholder,
        })
    }

    /// How many frames there are.
    pub fn len(&self) -> u64 {
        match &self.frames {
            Frames::At { .. } => 1,
            Frames::Range(r) => u64::from(r.end - r.start),
        }
    }

    /// Each frame's number and time, in order, made as they are asked for.
    pub fn iter(&self) -> impl Iterator<Item = (u32, f64)> + '_ {
        let (at, range) = match &self.frames {
            Frames::At { frame, time } => (Some((*frame, *time)), 0..0),
            Frames::Range(r) => (None, r.clone()),
        };
        at.into_iter()
            .chain(range.map(|k| (k, self.animation.frame_time(k))))
    }

    /// The file frame `k` is written to.
    pub fn path(&self, k: u32) -> Result<PathBuf, CaptureError> {
        if self.numbered {
            capture::frame_path(&self.template, k)
        } else {
            Ok(PathBuf::from(&self.template))
        }
    }

    fn contains(&self, k: u32) -> bool {
        match &self.frames {
            Frames::At { frame, .. } => *frame == k,
            Frames::Range(r) => r.contains(&k),
        }
    }

    /// Checks the first and the last output before rendering: a missing folder, a file in the
    /// way or a name too long fails now, not after a long render (the last frame has the longest
    /// number, so the longest name).
    pub fn check_targets(&self) -> Result<(), Error> {
        let (first, last) = match &self.frames {
            Frames::At { frame, .. } => (*frame, *frame),
            Frames::Range(r) => (r.start, r.end - 1),
        };
        for k in [first, last] {
            capture::check_target(&self.path(k)?)?;
        }
        Ok(())
    }

    /// Whether `name`, a file in `folder`, is one of this render's outputs.
    fn is_output(&self, folder: &Path, name: &str) -> bool {
        let candidates: Vec<u32> = if self.numbered {
            let Some(name_template) = Path::new(&self.template)
                .file_name()
                .and_then(|n| n.to_str())
            else {
                return false;
            };
            frame_numbers(name_template, name)
        } else {
            vec![0]
        };
        candidates.into_iter().any(|k| {
            (!self.numbered || self.contains(k))
                && self.path(k).is_ok_and(|p| {
                    folder_of(&p) == folder && p.file_name().is_some_and(|n| n == name)
                })
        })
    }

    /// Removes from `folder` the temporary files a killed earlier run left for this render's
    /// outputs (never those of other frame ranges, which another process may be writing).
    pub fn remove_stale_temporaries(&self, folder: &Path) {
        for path in capture::remove_stale_temporaries(folder, |name| self.is_output(folder, name)) {
            log::info!(
                "removed {}, left by an earlier run that was killed",
                path.display()
            );
        }
    }
}

/// The folder a path is in (`.` for a bare name).
pub fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Reads `A..B` (end exclusive) and checks it lies within the animation's `count` frames.
fn parse_range(spec: &str, count: u32) -> Result<Range<u32>, Error> {
    let parsed = spec
        .split_once("..")
        .and_then(|(a, b)| Some((a.trim().parse::<u32>().ok()?, b.trim().parse::<u32>().ok()?)));
    match parsed {
        Some((a, b)) if a < b && b <= count => Ok(a..b),
        Some((a, b)) if a < b => Err(Error::Usage(format!(
            "--frames {spec}: the animation has {count} frames, so a range must lie within \
             0..{count} (end exclusive); raise animation.duration or fps for more"
        ))),
        _ => Err(Error::Usage(format!(
            "--frames {spec}: expected A..B with A < B, frame numbers from 0 (end exclusive; the \
             animation has {count} frames, 0..{count})"
        ))),
    }
}

/// The frame numbers `k` for which `template` (a file-name template with `{frame}`
/// placeholders) expands to `name`: read at the first placeholder, and confirmed by expanding
/// the template again (so widths and every other placeholder must agree).
fn frame_numbers(template: &str, name: &str) -> Vec<u32> {
    let Some(start) = template.find("{frame") else {
        return Vec::new();
    };
    let Some(rest) = name.strip_prefix(&template[..start]) else {
        return Vec::new();
    };
    let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
    // Every prefix of the digits: a literal digit may follow the placeholder (`{frame}0.png`).
    (1..=digits)
        .filter_map(|n| rest[..n].parse::<u32>().ok())
        .filter(|&k| capture::frame_path(template, k).is_ok_and(|p| p.as_os_str() == name))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn animation() -> Animation {
        Animation {
            duration: 4.0,
            fps: 25.0,
        }
    }

    fn select(range: &str, output: &str) -> Result<Selection, Error> {
        Selection::new(
            &animation(),
            None,
            Some(range),
            false,
            capture::output_kind(Path::new(output)).unwrap(),
            output,
        )
    }

    #[test]
    fn ranges_past_the_animation_name_the_range_allowed() {
        for spec in ["1000..1002", "0..4294967295", "99..101"] {
            let err = select(spec, "f_{frame}.png").err().unwrap().to_string();
            assert!(err.contains("within 0..100"), "{err}");
        }
        for spec in ["5..5", "7..3", "a..b", "1-3", "..4"] {
            let err = select(spec, "f_{frame}.png").err().unwrap().to_string();
            assert!(err.contains("expected A..B"), "{err}");
        }
        assert_eq!(select("0..100", "f_{frame}.png").unwrap().len(), 100);
    }

    #[test]
    fn a_huge_animation_is_a_range_not_a_list() {
        let day = Animation {
            duration: 86_400.0,
            fps: 1000.0,
        };
        let s = Selection::new(&day, None, None, true, OutputKind::Png, "f{frame}.png").unwrap();
        assert_eq!(s.len(), 86_400_000);
        let last: Vec<_> = s.iter().skip(86_399_998).collect();
        assert_eq!(last, [(86_399_998, 86_399.998), (86_399_999, 86_399.999)]);
    }

    #[test]
    fn a_gif_name_with_a_placeholder_is_refused() {
        let err = select("0..3", "a_{frame:04}.gif").err().unwrap();
        assert_eq!(err.exit_code(), 2);
        assert!(err.to_string().contains("one file"), "{err}");
    }

    #[test]
    fn frame_numbers_are_read_back_from_names() {
        assert_eq!(frame_numbers("room_{frame:04}.png", "room_0007.png"), [7]);
        assert_eq!(
            frame_numbers("room_{frame:04}.png", "room_7.png"),
            [] as [u32; 0]
        );
        assert_eq!(frame_numbers("{frame}0.png", "70.png"), [7]);
        assert_eq!(
            frame_numbers("a{frame}_{frame:03}.exr", "a12_012.exr"),
            [12]
        );
        assert_eq!(
            frame_numbers("a{frame}_{frame:03}.exr", "a12_013.exr"),
            [] as [u32; 0]
        );
        assert_eq!(
            frame_numbers("f{frame}.png", "f99999999999.png"),
            [] as [u32; 0]
        );
    }

    #[test]
    fn outputs_are_recognised_only_in_range_and_folder() {
        let s = select("10..20", "out/f_{frame:03}.png").unwrap();
        assert!(s.is_output(Path::new("out"), "f_010.png"));
        assert!(s.is_output(Path::new("out"), "f_019.png"));
        assert!(!s.is_output(Path::new("out"), "f_020.png"));
        assert!(!s.is_output(Path::new("out"), "f_10.png"));
        assert!(!s.is_output(Path::new("."), "f_010.png"));
        let one = select("0..1", "one.exr").unwrap();
        assert!(one.is_output(Path::new("."), "one.exr"));
        assert!(!one.is_output(Path::new("."), "two.exr"));
    }
}
