//! Interrupted renders through the binary (issue 12, and issue 15's temporary files): each signal
//! sent after some frames are written stops the run with 128 + the signal, validation-clean,
//! leaving only whole files and no temporary file; a resumed run (`--skip-existing`) completes
//! the set with the bytes of an uninterrupted run. A killed run (SIGKILL) leaves whole frames and
//! at most temporaries that the next run of the same frames removes.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// How long any one run may take before the test gives up on it (kills it and fails): far more
/// than the few seconds these small renders take, even on a loaded machine.
const RUN_LIMIT: Duration = Duration::from_secs(120);

/// Frames of every sequence here: enough that the run is still going when the test's signal
/// lands a few frames in (about 15 ms a frame), few enough that resuming stays quick.
const FRAMES: u32 = 120;
const RANGE: &str = "0..120";
const SIZE: [&str; 6] = ["--width", "48", "--height", "36", "--samples", "1"];

/// moving-light.toml, 40 s long at 25 fps (1000 frames), written into `dir`: its light orbits,
/// so every frame differs from the next.
fn long_scene(dir: &Path) -> String {
    let source = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/moving-light.toml");
    let text = std::fs::read_to_string(source).unwrap();
    let long = text.replace("duration = 4.0", "duration = 40.0");
    assert_ne!(
        text, long,
        "moving-light.toml no longer sets duration = 4.0"
    );
    let path = dir.join("long.toml");
    std::fs::write(&path, long).unwrap();
    path.display().to_string()
}

/// A running lampa whose stderr lines arrive on a channel (so the test can wait for one).
struct Run {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

fn start(args: &[&str], dir: &Path) -> Run {
    start_with(args, dir, libc::SIG_DFL)
}

/// Starts lampa with SIGHUP's disposition set to `sighup` (SIG_IGN: as under `nohup`), and
/// SIGINT's to the default a terminal gives, whatever this test process inherited (a shell
/// ignores SIGINT in a script's background jobs, and exec keeps an ignored signal ignored).
fn start_with(args: &[&str], dir: &Path, sighup: libc::sighandler_t) -> Run {
    use std::os::unix::process::CommandExt as _;
    let mut command = Command::new(env!("CARGO_BIN_EXE_lampa"));
    // SAFETY: between fork and exec the closure only calls signal(2), which is
    // async-signal-safe, and allocates nothing.
    unsafe {
        command.pre_exec(move || {
            libc::signal(libc::SIGINT, libc::SIG_DFL);
            libc::signal(libc::SIGHUP, sighup);
            Ok(())
        });
    }
    let mut child = command
        .args(args)
        .current_dir(dir)
        .env("LAMPA_VALIDATION", "1")
        .env("RUST_LOG", "lampa=info")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the lampa binary runs");
    let stderr = child.stderr.take().unwrap();
    let (send, lines) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if send.send(line).is_err() {
                break;
            }
        }
    });
    Run {
        child,
        lines,
        seen: Vec::new(),
    }
}

impl Run {
    fn signal(&self, signal: i32) {
        let pid = self.child.id() as i32;
        // SAFETY: kill(2) on a child this test started and has not reaped yet.
        assert_eq!(unsafe { libc::kill(pid, signal) }, 0, "kill {pid}");
    }

    /// Waits (bounded) for a stderr line containing `fragment`.
    fn wait_for_line(&mut self, fragment: &str) {
        let deadline = Instant::now() + RUN_LIMIT;
        while !self.seen.iter().any(|l| l.contains(fragment)) {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => self.seen.push(line),
                Err(_) => {
                    let _ = self.child.kill();
                    panic!("no line with `{fragment}` in: {:#?}", self.seen);
                }
            }
        }
    }

    /// Waits (bounded) until `ready` holds, polling every few milliseconds.
    fn wait_until(&mut self, what: &str, mut ready: impl FnMut() -> bool) {
        let deadline = Instant::now() + RUN_LIMIT;
        while !ready() {
            if Instant::now() > deadline || self.child.try_wait().unwrap().is_some() {
                let _ = self.child.kill();
                self.drain();
                panic!("never {what}; stderr: {:#?}", self.seen);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn drain(&mut self) {
        while let Ok(line) = self.lines.recv_timeout(Duration::from_millis(200)) {
            self.seen.push(line);
        }
    }

    /// Waits (bounded) for the exit; returns the status and all of stderr.
    fn finish(mut self) -> (ExitStatus, String) {
        let deadline = Instant::now() + RUN_LIMIT;
        let status = loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                break status;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("lampa did not exit within {RUN_LIMIT:?}");
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        // The reader thread ends at EOF; everything it read is on the channel.
        self.seen.extend(self.lines.iter());
        (status, self.seen.join("\n"))
    }
}

/// Runs lampa to the end (bounded), expecting success.
fn run_ok(args: &[&str], dir: &Path) {
    let (status, err) = start(args, dir).finish();
    assert!(status.success(), "lampa {args:?}: {status}: {err}");
    assert!(!err.contains("validation"), "{err}");
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn frame_names(dir: &Path, ext: &str) -> Vec<String> {
    names(dir)
        .into_iter()
        .filter(|n| n.starts_with("f_") && n.ends_with(ext))
        .collect()
}

fn temporaries(dir: &Path) -> Vec<String> {
    names(dir)
        .into_iter()
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

fn args<'a>(scene: &'a str, output: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["render", scene, "--frames", RANGE, "-o", output];
    args.extend(SIZE);
    args.extend(extra);
    args
}

/// The frames of an uninterrupted run, rendered once for every test here.
fn reference(ext: &str) -> PathBuf {
    static PNG: OnceLock<PathBuf> = OnceLock::new();
    static EXR: OnceLock<PathBuf> = OnceLock::new();
    let cell = if ext == "png" { &PNG } else { &EXR };
    cell.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("interrupted-{ext}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let scene = long_scene(&dir);
        let output = format!("f_{{frame:04}}.{ext}");
        run_ok(&args(&scene, &output, &[]), &dir);
        assert_eq!(frame_names(&dir, ext).len(), FRAMES as usize);
        dir
    })
    .clone()
}

/// Every frame in `dir` decodes and has the bytes of the same frame in the reference run.
fn assert_frames_match_reference(dir: &Path, ext: &str) -> usize {
    let reference = reference(ext);
    let frames = frame_names(dir, ext);
    for name in &frames {
        let bytes = std::fs::read(dir.join(name)).unwrap();
        image::load_from_memory(&bytes).unwrap_or_else(|e| panic!("{name} does not decode: {e}"));
        let expected = std::fs::read(reference.join(name)).unwrap();
        assert!(
            bytes == expected,
            "{name} differs from the same frame of an uninterrupted run"
        );
    }
    frames.len()
}

/// A sequence interrupted by `signal` once `after` frames are there, then resumed.
fn interrupt_and_resume(signal: i32, status: i32, name: &str, ext: &str) {
    let dir = tempfile::tempdir().unwrap();
    let scene = long_scene(dir.path());
    let output = format!("f_{{frame:04}}.{ext}");
    let mut run = start(&args(&scene, &output, &[]), dir.path());
    run.wait_until("wrote 3 frames", || frame_names(dir.path(), ext).len() >= 3);
    run.signal(signal);
    let (exit, err) = run.finish();
    assert_eq!(exit.code(), Some(status), "{err}");
    assert!(!err.contains("validation"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        temporaries(dir.path()).is_empty(),
        "{:?}",
        names(dir.path())
    );
    let written = assert_frames_match_reference(dir.path(), ext);
    assert!(
        written < FRAMES as usize,
        "the run finished before the signal came: the test needs a longer sequence"
    );
    // One line says how many frames were written and how to resume.
    let line = err
        .lines()
        .find(|l| l.starts_with("lampa: interrupted by"))
        .unwrap_or_else(|| panic!("no interrupt line in: {err}"));
    assert!(line.contains(name), "{line}");
    assert!(
        line.contains(&format!("{written} frames written")),
        "{line}"
    );
    assert!(line.contains("--skip-existing"), "{line}");

    // The last frame written equals the same frame rendered alone.
    let last = frame_names(dir.path(), ext).pop().unwrap();
    let k: u32 = last[2..6].parse().unwrap();
    let alone = tempfile::tempdir().unwrap();
    let range = format!("{k}..{}", k + 1);
    let mut alone_args = vec!["render", &scene, "--frames", &range, "-o", &output];
    alone_args.extend(SIZE);
    run_ok(&alone_args, alone.path());
    assert!(
        std::fs::read(alone.path().join(&last)).unwrap()
            == std::fs::read(dir.path().join(&last)).unwrap(),
        "{last} differs from the same frame rendered alone"
    );

    // Resuming renders only the rest and completes the set, byte for byte.
    let before = std::fs::metadata(dir.path().join(&last))
        .unwrap()
        .modified()
        .unwrap();
    run_ok(&args(&scene, &output, &["--skip-existing"]), dir.path());
    let after = std::fs::metadata(dir.path().join(&last))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(before, after, "--skip-existing rendered {last} again");
    assert_eq!(
        assert_frames_match_reference(dir.path(), ext),
        FRAMES as usize
    );
    assert!(temporaries(dir.path()).is_empty());
}

#[test]
fn sigint_during_a_png_sequence_exits_130_and_resumes_identically() {
    interrupt_and_resume(libc::SIGINT, 130, "SIGINT", "png");
}

#[test]
fn sigterm_during_an_exr_sequence_exits_143_and_resumes_identically() {
    interrupt_and_resume(libc::SIGTERM, 143, "SIGTERM", "exr");
}

#[test]
fn sighup_during_a_png_sequence_exits_129_and_resumes_identically() {
    interrupt_and_resume(libc::SIGHUP, 129, "SIGHUP", "png");
}

/// A GIF is written only when complete: an interrupted one leaves nothing, not even its
/// temporary file (issue 15: a 48 MB hidden `.tmp` was left behind).
#[test]
fn an_interrupted_gif_leaves_no_temporary_file() {
    for (signal, status) in [
        (libc::SIGINT, 130),
        (libc::SIGTERM, 143),
        (libc::SIGHUP, 129),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let scene = long_scene(dir.path());
        let mut run = start(&args(&scene, "anim.gif", &[]), dir.path());
        // The temporary file appears when the animation starts, and grows by a buffer of
        // frames at a time.
        run.wait_until("started the GIF", || {
            std::fs::read_dir(dir.path()).unwrap().flatten().any(|e| {
                e.file_name().to_string_lossy().ends_with(".tmp")
                    && e.metadata().is_ok_and(|m| m.len() > 0)
            })
        });
        run.signal(signal);
        let (exit, err) = run.finish();
        assert_eq!(exit.code(), Some(status), "{err}");
        assert!(!err.contains("validation"), "{err}");
        assert!(err.contains("anim.gif was not written"), "{err}");
        assert_eq!(names(dir.path()), ["long.toml"]);
    }
}

/// SIGKILL cannot be caught: what is left must still be only whole frames, and temporaries
/// that no frame pattern matches; the next run of the same frames removes those (and no one
/// else's) and completes the set.
#[test]
fn sigkill_leaves_whole_frames_and_the_next_run_removes_its_stale_temporaries() {
    let dir = tempfile::tempdir().unwrap();
    let scene = long_scene(dir.path());
    let output = "f_{frame:04}.png";
    let mut run = start(&args(&scene, output, &[]), dir.path());
    run.wait_until("wrote 3 frames", || {
        frame_names(dir.path(), "png").len() >= 3
    });
    run.signal(libc::SIGKILL);
    let (exit, _) = run.finish();
    assert_eq!(exit.code(), None, "killed by the signal");
    assert!(assert_frames_match_reference(dir.path(), "png") < FRAMES as usize);
    for name in names(dir.path()) {
        let frame = name.starts_with("f_") && name.ends_with(".png");
        let temporary = name.starts_with(".f_") && name.ends_with(".tmp");
        assert!(frame || temporary || name == "long.toml", "{name}");
    }
    // Temporaries as a killed run leaves them: one for a frame of this range, one for a frame
    // outside it (another process's), and one of another output.
    let ours = ".f_0100.png.Zq8xW2.tmp";
    let theirs = [".f_0500.png.Ab3dE4.tmp", ".other.png.Xy9zW8.tmp"];
    for name in [ours].iter().chain(&theirs) {
        std::fs::write(dir.path().join(name), b"half a frame").unwrap();
    }
    run_ok(&args(&scene, output, &["--skip-existing"]), dir.path());
    assert_eq!(
        assert_frames_match_reference(dir.path(), "png"),
        FRAMES as usize
    );
    let left = temporaries(dir.path());
    assert_eq!(left, theirs, "only this run's stale temporaries go");
}

/// Under `nohup` (SIGHUP ignored when lampa starts) a hang-up does not stop the render.
#[test]
fn an_ignored_sighup_stays_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let scene = long_scene(dir.path());
    let output = "f_{frame:04}.png";
    let mut run = start_with(&args(&scene, output, &[]), dir.path(), libc::SIG_IGN);
    run.wait_until("wrote 3 frames", || {
        frame_names(dir.path(), "png").len() >= 3
    });
    run.signal(libc::SIGHUP);
    let (exit, err) = run.finish();
    assert_eq!(exit.code(), Some(0), "{err}");
    assert_eq!(
        assert_frames_match_reference(dir.path(), "png"),
        FRAMES as usize
    );
}

/// Without --skip-existing too, a run removes the stale temporaries of its own frames.
#[test]
fn a_run_without_skip_existing_removes_its_stale_temporaries() {
    let dir = tempfile::tempdir().unwrap();
    let scene = long_scene(dir.path());
    for name in [".one.png.Qw3rT5.tmp", ".one.png.tmp", ".two.png.Qw3rT5.tmp"] {
        std::fs::write(dir.path().join(name), b"x").unwrap();
    }
    let mut args = vec!["render", scene.as_str(), "-o", "one.png"];
    args.extend(SIZE);
    run_ok(&args, dir.path());
    // `.one.png.tmp` lacks the random part, so it is not lampa's: kept, as is another output's.
    assert_eq!(
        temporaries(dir.path()),
        [".one.png.tmp", ".two.png.Qw3rT5.tmp"]
    );
}

/// The first SIGINT waits for the frame in flight; a second one stops at once, still leaving
/// only whole files and no temporary file.
#[test]
fn a_second_sigint_stops_at_once_leaving_only_whole_files() {
    let dir = tempfile::tempdir().unwrap();
    let scene = long_scene(dir.path());
    // Large frames, so that the first SIGINT's orderly stop (the frame in flight, the drain,
    // the teardown) takes long enough for the second to come during it.
    let mut args = vec![
        "render",
        &scene,
        "--all-frames",
        "-o",
        "f_{frame:04}.png",
        "--width",
        "1024",
        "--height",
        "768",
        "--samples",
        "8",
    ];
    args.push("--quiet");
    let mut run = start(&args, dir.path());
    run.wait_until("wrote a frame", || {
        !frame_names(dir.path(), "png").is_empty()
    });
    run.signal(libc::SIGINT);
    run.wait_for_line("stopping after the frame in flight");
    run.signal(libc::SIGINT);
    let (exit, err) = run.finish();
    assert_eq!(exit.code(), Some(130), "{err}");
    assert!(err.contains("SIGINT again: stopped at once"), "{err}");
    assert!(err.contains("--skip-existing"), "{err}");
    assert!(
        temporaries(dir.path()).is_empty(),
        "{:?}",
        names(dir.path())
    );
    for name in frame_names(dir.path(), "png") {
        image::open(dir.path().join(&name))
            .unwrap_or_else(|e| panic!("{name} is not a whole PNG: {e}"));
    }
}

/// `bench --frames 4294967295` once asked for the whole frame list up front (34 GB) and
/// aborted; now it runs, and SIGINT ends it cleanly.
#[test]
fn bench_with_a_huge_frame_count_runs_and_stops_on_sigint() {
    let dir = tempfile::tempdir().unwrap();
    let scene = long_scene(dir.path());
    let mut args = vec!["bench", &scene, "--frames", "4294967295"];
    args.extend(SIZE);
    let mut run = start(&args, dir.path());
    run.wait_for_line("timing 4294967295 frame(s)");
    run.signal(libc::SIGINT);
    let (exit, err) = run.finish();
    assert_eq!(exit.code(), Some(130), "{err}");
    assert!(!err.contains("validation"), "{err}");
    assert!(err.contains("interrupted by SIGINT after"), "{err}");
    assert!(err.contains("of 4294967295 timed frames"), "{err}");
}

/// An interrupted report writes none of its files.
#[test]
fn an_interrupted_report_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let scene = long_scene(dir.path());
    let mut args = vec![
        "report",
        &scene,
        "-o",
        "rep",
        "--frames",
        "200",
        "--truth-samples",
        "1",
        "--quiet",
    ];
    args.extend(SIZE);
    let mut run = start(&args, dir.path());
    run.wait_for_line("measuring 12 settings");
    run.signal(libc::SIGTERM);
    let (exit, err) = run.finish();
    assert_eq!(exit.code(), Some(143), "{err}");
    assert!(!err.contains("validation"), "{err}");
    assert!(err.contains("no report written"), "{err}");
    assert!(names(&dir.path().join("rep")).is_empty());
}

#[test]
fn skip_existing_with_a_gif_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let (exit, err) = start(&["render", "-o", "a.gif", "--skip-existing"], dir.path()).finish();
    assert_eq!(exit.code(), Some(2), "{err}");
    assert!(
        err.contains("--skip-existing") && err.contains("a.gif"),
        "{err}"
    );
    assert!(names(dir.path()).is_empty());
}

/// Existing frames are left as they are (even a file that is not a frame at all: lampa trusts
/// that an output that exists is whole), and the others are rendered.
#[test]
fn skip_existing_renders_only_the_missing_frames() {
    let dir = tempfile::tempdir().unwrap();
    let scene = long_scene(dir.path());
    std::fs::write(dir.path().join("f_0001.png"), b"kept").unwrap();
    let mut args = vec![
        "render",
        &scene,
        "--frames",
        "0..3",
        "-o",
        "f_{frame:04}.png",
        "--skip-existing",
    ];
    args.extend(SIZE);
    run_ok(&args, dir.path());
    assert_eq!(
        std::fs::read(dir.path().join("f_0001.png")).unwrap(),
        b"kept"
    );
    for name in ["f_0000.png", "f_0002.png"] {
        assert!(
            std::fs::read(dir.path().join(name)).unwrap()
                == std::fs::read(reference("png").join(name)).unwrap()
        );
    }
}
