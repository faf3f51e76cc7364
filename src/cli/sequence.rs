//! The frame loops of `lampa render`: numbered files (resumable with `--skip-existing`) or one
//! GIF, rendered in batches so that memory does not grow with the number of frames, and
//! stopped cleanly by an interrupt between frames.

use super::frames::{folder_of, Selection};
use super::interrupt;
use lampa::capture::{self, GifWriter};
use lampa::scene::Encoding;
use lampa::{Error, Renderer};
use std::path::{Path, PathBuf};

/// Frames handed to the renderer at once. Its two frame slots overlap within a batch; between
/// batches they drain once, which costs one frame's overlap in 256.
const BATCH: usize = 256;

/// What a render did, for the message an interrupt prints.
#[derive(Default)]
pub struct Tally {
    pub written: u64,
    pub skipped: u64,
}

/// Renders the selection into numbered files (or the one file a single frame goes to). With
/// `skip_existing`, a frame whose file exists is counted as done and not rendered. Stale
/// temporary files of these outputs are removed from each folder before its first frame.
pub fn render_files(
    renderer: &mut Renderer,
    selection: &Selection,
    encoding: Encoding,
    skip_existing: bool,
    progress: &indicatif::ProgressBar,
    tally: &mut Tally,
) -> Result<(), Error> {
    interrupt::set_stop_note(
        true,
        "; to resume, run the same command with --skip-existing".into(),
    );
    let mut frames = selection.iter();
    let mut cleaned: Option<PathBuf> = None;
    // The encoding buffers live as long as the whole render: no frame-sized allocation per frame.
    let mut png = capture::PngBuffers::default();
    loop {
        let batch = next_batch(
            selection,
            &mut frames,
            &mut cleaned,
            skip_existing,
            progress,
            tally,
        )?;
        if batch.is_empty() {
            return Ok(());
        }
        interrupt::check()?;
        let times: Vec<f64> = batch.iter().map(|(t, _)| *t).collect();
        renderer.render_each(&times, |i, frame| {
            // A frame that arrives after the signal is discarded, not written.
            interrupt::check()?;
            let path = &batch[i].1;
            match capture::output_kind(path)? {
                capture::OutputKind::Png => png.write(path, frame, encoding)?,
                _ => capture::write_image(path, frame, encoding)?,
            }
            tally.written += 1;
            interrupt::note_written();
            progress.inc(1);
            Ok(())
        })?;
        // Timings are kept per frame for `bench`; a long render has no use for them.
        renderer.take_timings();
    }
}

/// The next frames to render (time and file), at most [`BATCH`]. With `skip_existing` a frame
/// whose file exists is counted as skipped and as done on the progress bar. Before the first
/// frame of each folder (`cleaned` remembers the last), its stale temporaries are removed.
fn next_batch(
    selection: &Selection,
    frames: &mut impl Iterator<Item = (u32, f64)>,
    cleaned: &mut Option<PathBuf>,
    skip_existing: bool,
    progress: &indicatif::ProgressBar,
    tally: &mut Tally,
) -> Result<Vec<(f64, PathBuf)>, Error> {
    let mut batch = Vec::with_capacity(BATCH);
    for (k, t) in frames.by_ref() {
        let path = selection.path(k)?;
        let folder = folder_of(&path);
        if cleaned.as_deref() != Some(folder) {
            selection.remove_stale_temporaries(folder);
            *cleaned = Some(folder.to_path_buf());
        }
        // Outputs are written whole or not at all, so a file that exists is complete.
        if skip_existing && path.exists() {
            tally.skipped += 1;
            progress.inc(1);
            continue;
        }
        batch.push((t, path));
        if batch.len() == BATCH {
            break;
        }
    }
    Ok(batch)
}

/// Renders the selection into one GIF at `path`, which appears only when every frame is in.
pub fn render_gif(
    renderer: &mut Renderer,
    selection: &Selection,
    path: &Path,
    fps: f64,
    encoding: Encoding,
    progress: &indicatif::ProgressBar,
    tally: &mut Tally,
) -> Result<(), Error> {
    interrupt::set_stop_note(
        false,
        format!(
            "; {} was not written (a GIF is written only when complete)",
            path.display()
        ),
    );
    selection.remove_stale_temporaries(folder_of(path));
    let (w, h) = (
        renderer.scene().output.width,
        renderer.scene().output.height,
    );
    let mut gif = GifWriter::create_with_fps(path, w, h, fps)?;
    let mut frames = selection.iter().map(|(_, t)| t);
    loop {
        let times: Vec<f64> = frames.by_ref().take(BATCH).collect();
        if times.is_empty() {
            break;
        }
        interrupt::check()?;
        renderer.render_each(&times, |_, frame| {
            interrupt::check()?;
            gif.add_frame(frame, encoding)?;
            progress.inc(1);
            Ok(())
        })?;
        renderer.take_timings();
    }
    interrupt::check()?;
    gif.finish()?;
    tally.written = 1;
    interrupt::note_written();
    Ok(())
}

/// The line an interrupted render ends with: what was written, and how to resume.
pub fn interrupted_line(
    signal: &str,
    gif: Option<&Path>,
    tally: &Tally,
    total: u64,
    skip_existing: bool,
) -> String {
    if let Some(gif) = gif {
        return format!(
            "lampa: interrupted by {signal}: {} was not written (a GIF is written only when \
             complete); run the command again to render it",
            gif.display()
        );
    }
    let frames = |n: u64| if n == 1 { "frame" } else { "frames" };
    let done = tally.written + tally.skipped;
    let there = if tally.skipped > 0 {
        format!(
            " ({} more {} already there)",
            tally.skipped,
            if tally.skipped == 1 { "was" } else { "were" }
        )
    } else {
        String::new()
    };
    let rest = if done >= total {
        "; every frame asked for is written".to_string()
    } else {
        let flag = if skip_existing {
            ""
        } else {
            " with --skip-existing"
        };
        format!(
            "; {} {} not rendered: to resume, run the same command{flag}",
            total - done,
            frames(total - done)
        )
    };
    format!(
        "lampa: interrupted by {signal}: {} {} written, each whole{there}{rest}",
        tally.written,
        frames(tally.written)
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use lampa::capture::OutputKind;
    use lampa::scene::Animation;

    /// Frames 0..600 into `dir`, with frames 1, 2 and 300 there already and a stale temporary
    /// of frame 5.
    fn partly_done(dir: &Path) -> Selection {
        for k in [1, 2, 300] {
            std::fs::write(dir.join(format!("f_{k:04}.png")), b"done").unwrap();
        }
        std::fs::write(dir.join(".f_0005.png.Ab3dE4.tmp"), b"half").unwrap();
        let anim = Animation {
            duration: 24.0,
            fps: 25.0,
        };
        let template = dir.join("f_{frame:04}.png").display().to_string();
        Selection::new(
            &anim,
            None,
            Some("0..600"),
            false,
            OutputKind::Png,
            &template,
        )
        .unwrap()
    }

    #[test]
    fn skipped_frames_count_as_done_and_batches_hold_only_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        let selection = partly_done(dir.path());
        let progress = indicatif::ProgressBar::hidden();
        let mut tally = Tally::default();
        let (mut frames, mut cleaned) = (selection.iter(), None);
        let mut batches = Vec::new();
        loop {
            let batch = next_batch(
                &selection,
                &mut frames,
                &mut cleaned,
                true,
                &progress,
                &mut tally,
            )
            .unwrap();
            if batch.is_empty() {
                break;
            }
            batches.push(batch);
        }
        assert_eq!(
            batches.iter().map(Vec::len).collect::<Vec<_>>(),
            [BATCH, BATCH, 600 - 3 - 2 * BATCH]
        );
        assert_eq!(tally.skipped, 3);
        assert_eq!(progress.position(), 3);
        let first = &batches[0];
        assert_eq!(first[0].1, dir.path().join("f_0000.png"));
        assert_eq!(first[1].1, dir.path().join("f_0003.png"));
        assert_eq!(first[1].0, 3.0 / 25.0);
        assert!(!dir.path().join(".f_0005.png.Ab3dE4.tmp").exists());
    }

    #[test]
    fn without_skip_existing_every_frame_is_rendered() {
        let dir = tempfile::tempdir().unwrap();
        let selection = partly_done(dir.path());
        let progress = indicatif::ProgressBar::hidden();
        let mut tally = Tally::default();
        let (mut frames, mut cleaned) = (selection.iter(), None);
        let batch = next_batch(
            &selection,
            &mut frames,
            &mut cleaned,
            false,
            &progress,
            &mut tally,
        )
        .unwrap();
        assert_eq!(batch.len(), BATCH);
        assert_eq!(batch[1].1, dir.path().join("f_0001.png"));
        assert_eq!((tally.skipped, progress.position()), (0, 0));
        assert!(!dir.path().join(".f_0005.png.Ab3dE4.tmp").exists());
    }

    #[test]
    fn the_interrupt_line_says_what_was_written_and_how_to_resume() {
        let t = Tally {
            written: 7,
            skipped: 0,
        };
        let line = interrupted_line("SIGINT", None, &t, 100, false);
        assert_eq!(
            line,
            "lampa: interrupted by SIGINT: 7 frames written, each whole; 93 frames not \
             rendered: to resume, run the same command with --skip-existing"
        );
        let t = Tally {
            written: 1,
            skipped: 3,
        };
        let line = interrupted_line("SIGTERM", None, &t, 5, true);
        assert!(line.contains("1 frame written"), "{line}");
        assert!(line.contains("3 more were already there"), "{line}");
        assert!(line.ends_with("run the same command"), "{line}");
        let gif = interrupted_line("SIGHUP", Some(Path::new("a.gif")), &t, 5, false);
        assert!(gif.contains("a.gif was not written"), "{gif}");
    }
}
