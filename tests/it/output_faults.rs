//! Hostile output sides through the binary (issue 15): closed and full stdout, full stderr,
//! frame ranges past the animation, names too long for a temporary file, symbolic links,
//! unusable environment variables, placeholders in GIF names, OS errors said once.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn scene(name: &str) -> String {
    repo()
        .join("assets/scenes")
        .join(name)
        .display()
        .to_string()
}

fn lampa(args: &[&str], dir: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_lampa"));
    cmd.args(args)
        .current_dir(dir)
        .env("LAMPA_VALIDATION", "1")
        // A backtrace is exactly what must never reach a user: ask for one to see it if it did.
        .env("RUST_BACKTRACE", "1");
    cmd
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn no_panic(o: &Output) {
    let err = stderr(o);
    for bad in ["panicked", "internal error", "backtrace", "RUST_BACKTRACE"] {
        assert!(!err.contains(bad), "`{bad}` in: {err}");
    }
}

fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// Every command that prints to stdout, small and quick.
fn printing_commands(report_dir: &str) -> Vec<Vec<String>> {
    let room = scene("room.toml");
    let materials = scene("materials.toml");
    let tiny = ["--width", "16", "--height", "12"];
    let mut bench: Vec<String> = ["bench", &room, "--frames", "2"]
        .into_iter()
        .chain(tiny)
        .map(String::from)
        .collect();
    let mut bench_json = bench.clone();
    bench_json.push("--json".into());
    let report: Vec<String> = [
        "report",
        &materials,
        "-o",
        report_dir,
        "--frames",
        "1",
        "--truth-samples",
        "1",
    ]
    .into_iter()
    .chain(tiny)
    .map(String::from)
    .collect();
    let strings = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let mut all = vec![
        strings(&["check", &room]),
        strings(&["check", &room, "--json"]),
        strings(&["info"]),
        strings(&["info", "--json"]),
        strings(&["--help"]),
        report,
    ];
    all.push(std::mem::take(&mut bench));
    all.push(bench_json);
    all
}

/// `lampa check room.toml | head -3` once panicked ("failed printing to stdout: Broken
/// pipe"). A closed pipe now ends the output quietly, with the command's own status.
#[test]
fn a_closed_stdout_pipe_ends_quietly_with_status_0() {
    let dir = tempfile::tempdir().unwrap();
    for args in printing_commands("rep") {
        let mut child = lampa(
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
            dir.path(),
        )
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
        // The reader goes away before lampa writes a byte: every write meets a closed pipe.
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        assert_eq!(out.status.code(), Some(0), "{args:?}: {}", stderr(&out));
        assert_eq!(stderr(&out), "", "{args:?}");
    }
}

/// `lampa check room.toml > /dev/full` once panicked; a full device is an I/O error: exit 1
/// and one line saying so.
#[test]
fn a_full_stdout_is_an_io_error_with_status_1() {
    let dir = tempfile::tempdir().unwrap();
    for args in printing_commands("rep") {
        let full = File::options().write(true).open("/dev/full").unwrap();
        let out = lampa(
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
            dir.path(),
        )
        .stdout(full)
        .output()
        .unwrap();
        assert_eq!(out.status.code(), Some(1), "{args:?}: {}", stderr(&out));
        no_panic(&out);
        let err = stderr(&out);
        assert!(
            err.contains("cannot write to standard output") && err.contains("No space left"),
            "{args:?}: {err}"
        );
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}

/// `2>/dev/full` once turned every exit status into 101 (a panic while printing the error).
#[test]
fn a_full_stderr_keeps_the_exit_status() {
    let dir = tempfile::tempdir().unwrap();
    let full = || File::options().write(true).open("/dev/full").unwrap();
    let missing = lampa(&["render", "missing.toml"], dir.path())
        .stderr(full())
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(2));
    let spheres = scene("spheres.toml");
    let explain = lampa(
        &[
            "render",
            &spheres,
            "--explain",
            "-o",
            "e.png",
            "--width",
            "16",
            "--height",
            "12",
        ],
        dir.path(),
    )
    .stderr(full())
    .output()
    .unwrap();
    assert_eq!(explain.status.code(), Some(0));
    image::open(dir.path().join("e.png")).unwrap();
    let usage = lampa(&["render", "--frames", "x"], dir.path())
        .stderr(full())
        .output()
        .unwrap();
    assert_eq!(usage.status.code(), Some(2));
}

/// `--frames 1000..1002` on a 100-frame animation rendered frames that do not exist, and
/// `--frames 0..4294967295` listed four billion frames first and aborted.
#[test]
fn a_frame_range_past_the_animation_is_a_usage_error_naming_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let room = scene("room.toml");
    for range in ["1000..1002", "0..4294967295", "99..101"] {
        let out = lampa(
            &["render", &room, "--frames", range, "-o", "f{frame}.png"],
            dir.path(),
        )
        .output()
        .unwrap();
        assert_eq!(out.status.code(), Some(2), "{range}: {}", stderr(&out));
        no_panic(&out);
        assert!(stderr(&out).contains("within 0..100"), "{}", stderr(&out));
    }
    assert!(names(dir.path()).is_empty());
}

/// A 255-byte name once failed after the whole render: its temporary name is longer. It is
/// refused first now, and the longest name that works does.
#[test]
fn an_output_name_too_long_for_its_temporary_file_is_refused_before_rendering() {
    let dir = tempfile::tempdir().unwrap();
    let too_long = format!("{}.png", "a".repeat(251));
    let out = lampa(
        &["render", "-o", &too_long, "--width", "8", "--height", "8"],
        dir.path(),
    )
    .output()
    .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("allowed are 243"), "{}", stderr(&out));
    assert!(names(dir.path()).is_empty());
    // A sequence is checked at its longest name, the last frame's.
    let room = scene("room.toml");
    let template = format!("{}{{frame}}.png", "b".repeat(238));
    let sequence = |range: &str| {
        let args = ["render", &room, "--frames", range, "-o", &template];
        lampa(&args, dir.path())
            .args(["--width", "8", "--height", "8"])
            .output()
            .unwrap()
    };
    let out = sequence("5..10");
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let out = sequence("5..11");
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert_eq!(names(dir.path()).len(), 5, "frames 5 to 9 only");
    let longest = format!("{}.png", "a".repeat(239));
    let out = lampa(
        &["render", "-o", &longest, "--width", "8", "--height", "8"],
        dir.path(),
    )
    .output()
    .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    image::open(dir.path().join(&longest)).unwrap();
}

/// A symbolic link at OUT was replaced by a plain file; it is written through now, as editors
/// do, whether its target exists or not, and for a GIF too.
#[test]
fn a_symlink_output_is_written_through_to_its_target() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("real")).unwrap();
    std::fs::write(dir.path().join("real/old.png"), b"an old file").unwrap();
    let links = [
        ("existing.png", "real/old.png"),
        ("dangling.png", "real/new.png"),
        ("anim.gif", "real/anim.gif"),
    ];
    for (link, target) in links {
        std::os::unix::fs::symlink(target, dir.path().join(link)).unwrap();
        let mut args = vec!["render", "-o", link, "--width", "8", "--height", "8"];
        if link.ends_with(".gif") {
            args.extend(["--frames", "0..2"]);
        }
        let out = lampa(&args, dir.path()).output().unwrap();
        assert!(out.status.success(), "{link}: {}", stderr(&out));
        let meta = std::fs::symlink_metadata(dir.path().join(link)).unwrap();
        assert!(meta.file_type().is_symlink(), "{link} is no longer a link");
        image::open(dir.path().join(target)).unwrap();
    }
    assert_eq!(
        names(&dir.path().join("real")),
        ["anim.gif", "new.png", "old.png"]
    );
}

/// Bad `LAMPA_FENCE_TIMEOUT_MS` values and an empty `LAMPA_VULKAN_LOADER` were ignored silently.
#[test]
fn unusable_environment_variables_are_usage_errors_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("LAMPA_FENCE_TIMEOUT_MS", "abc"),
        ("LAMPA_FENCE_TIMEOUT_MS", "-1"),
        ("LAMPA_FENCE_TIMEOUT_MS", "1e3"),
        ("LAMPA_FENCE_TIMEOUT_MS", ""),
        ("LAMPA_VULKAN_LOADER", ""),
    ];
    for (var, value) in cases {
        for args in [&["render", "-o", "x.png"][..], &["info"][..]] {
            let out = lampa(args, dir.path()).env(var, value).output().unwrap();
            assert_eq!(
                out.status.code(),
                Some(2),
                "{var}={value:?}: {}",
                stderr(&out)
            );
            assert!(stderr(&out).contains(var), "{}", stderr(&out));
        }
    }
    assert!(names(dir.path()).is_empty());
    // A good value is still taken.
    let out = lampa(
        &["render", "-o", "x.png", "--width", "8", "--height", "8"],
        dir.path(),
    )
    .env("LAMPA_FENCE_TIMEOUT_MS", " 60000 ")
    .output()
    .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
}

/// `-o 'a_{frame:04}.gif'` once wrote a file of that very name. A GIF is one file: the
/// placeholder is refused rather than expanded with some frame's number.
#[test]
fn a_placeholder_in_a_gif_name_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = lampa(&["render", "-o", "a_{frame:04}.gif"], dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("one file"), "{}", stderr(&out));
    assert!(names(dir.path()).is_empty());
}

/// "No such file or directory (os error 2)" was printed twice: once in lampa's message, once
/// more as its cause.
#[test]
fn an_os_error_is_printed_once() {
    let dir = tempfile::tempdir().unwrap();
    // /proc accepts no new files: creating the temporary file there fails with ENOENT.
    let out = lampa(
        &[
            "render",
            "-o",
            "/proc/lampa-test.png",
            "--width",
            "8",
            "--height",
            "8",
        ],
        dir.path(),
    )
    .output()
    .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    assert_eq!(err.matches("(os error").count(), 1, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}
