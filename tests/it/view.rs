//! `lampa view` in an X server (issue 13): scripted sessions run validation-clean through a
//! resize, keys, a drag and a screenshot, and the screenshot is the offscreen render of the
//! scene file written beside it; a bad edit of the scene is reported and the last good scene
//! stays, a good one is shown. One session runs on Wayland too.
//!
//! The X display: `DISPLAY` where one is set, else an `Xvfb` this test starts (`-displayfd`
//! picks a free display). The Wayland one: a headless Weston this test starts on a socket of
//! its own. Without a server, a test says why and skips, except under `CI=true`, where it fails:
//! CI must run them (`.ci/run` installs xvfb and weston).

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A display for the session: an X display or a Wayland socket; the server the test started,
/// if any, ends with it.
struct Display {
    name: String,
    wayland: bool,
    server: Option<Child>,
    /// Weston's XDG_RUNTIME_DIR, where its socket lives.
    runtime: Option<tempfile::TempDir>,
}

impl Drop for Display {
    fn drop(&mut self) {
        if let Some(x) = &mut self.server {
            let _ = x.kill();
            let _ = x.wait();
        }
    }
}

/// Skips a test that has no server to run on, or fails it under `CI=true`.
fn no_server(reason: &str, package: &str) -> Option<Display> {
    assert!(
        std::env::var("CI").ok().as_deref() != Some("true"),
        "CI=true: the view test must run, but {reason}; install {package} (.ci/run does)"
    );
    eprintln!("skipping the lampa view test: {reason} (apt-get install {package} to run it)");
    None
}

/// A headless Weston on a socket of the test's own (its pixman renderer takes lavapipe's
/// wl_shm buffers), waited for until the socket exists.
fn wayland() -> Option<Display> {
    let runtime = tempfile::tempdir().unwrap();
    let socket = "lampa-test";
    let started = Command::new("weston")
        .args([
            "--backend=headless-backend.so",
            &format!("--socket={socket}"),
            "--width=1024",
            "--height=768",
            "--idle-time=0",
        ])
        .env("XDG_RUNTIME_DIR", runtime.path())
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn();
    let reason = match started {
        Ok(mut weston) => {
            let start = Instant::now();
            while start.elapsed() < Duration::from_secs(20) {
                if runtime.path().join(socket).exists() {
                    return Some(Display {
                        name: socket.to_string(),
                        wayland: true,
                        server: Some(weston),
                        runtime: Some(runtime),
                    });
                }
                if let Ok(Some(status)) = weston.try_wait() {
                    return no_server(&format!("weston exited ({status})"), "weston");
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = weston.kill();
            let _ = weston.wait();
            "weston made no socket within 20 s".to_string()
        }
        Err(e) => format!("weston cannot be started ({e})"),
    };
    no_server(&reason, "weston")
}

fn display() -> Option<Display> {
    if let Some(name) = std::env::var("DISPLAY").ok().filter(|d| !d.is_empty()) {
        return Some(Display {
            name,
            wayland: false,
            server: None,
            runtime: None,
        });
    }
    let started = Command::new("Xvfb")
        .args([
            "-displayfd",
            "1",
            "-screen",
            "0",
            "1024x768x24",
            "-nolisten",
            "tcp",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn();
    let reason = match started {
        Ok(mut xvfb) => {
            // Xvfb writes the display number it took once it accepts connections.
            let mut line = String::new();
            let stdout = xvfb.stdout.take().expect("piped");
            let _ = BufReader::new(stdout).read_line(&mut line);
            match line.trim().parse::<u32>() {
                Ok(n) => {
                    return Some(Display {
                        name: format!(":{n}"),
                        wayland: false,
                        server: Some(xvfb),
                        runtime: None,
                    })
                }
                Err(_) => {
                    let _ = xvfb.kill();
                    let _ = xvfb.wait();
                    "Xvfb started but reported no display".to_string()
                }
            }
        }
        Err(e) => format!("no DISPLAY is set and Xvfb cannot be started ({e})"),
    };
    no_server(&reason, "xvfb")
}

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// Starts `lampa view` on `display` in `dir` with validation, stdout and stderr piped.
fn view(display: &Display, dir: &Path, args: &[&str]) -> Child {
    let mut command = Command::new(env!("CARGO_BIN_EXE_lampa"));
    if display.wayland {
        let runtime = display.runtime.as_ref().expect("weston's runtime dir");
        command
            .env("WAYLAND_DISPLAY", &display.name)
            .env("XDG_RUNTIME_DIR", runtime.path())
            // winit takes X where DISPLAY is set and Wayland is not found first: leave it none.
            .env_remove("DISPLAY");
    } else {
        command
            .env("DISPLAY", &display.name)
            // winit would prefer a Wayland compositor where one runs: the test's server is X.
            .env_remove("WAYLAND_DISPLAY");
    }
    command
        .arg("view")
        .args(args)
        .current_dir(dir)
        .env("LAMPA_VALIDATION", "1")
        // The session's summary (frames submitted with another in flight) is an info line.
        .env("RUST_LOG", "lampa=info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("lampa runs")
}

/// Lines of a child's stream as they come, on a channel, so a test can wait for one.
fn lines(stream: impl Read + Send + 'static) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// Waits up to `limit` for the child to end; kills it past that.
fn finish(mut child: Child, limit: Duration) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            return status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("lampa view did not end within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Runs `scene` at `size` with the script `dir/session.txt` to its end and holds it to a clean
/// exit with no validation message; returns its stdout and stderr lines.
fn run_script(
    display: &Display,
    dir: &Path,
    scene: &Path,
    (width, height): (u32, u32),
) -> (Vec<String>, Vec<String>) {
    let (width, height) = (width.to_string(), height.to_string());
    let mut child = view(
        display,
        dir,
        &[
            scene.to_str().unwrap(),
            "--width",
            &width,
            "--height",
            &height,
            "--script",
            "session.txt",
        ],
    );
    let stdout = lines(child.stdout.take().unwrap());
    let stderr = lines(child.stderr.take().unwrap());
    let status = finish(child, Duration::from_secs(240));
    let err: Vec<String> = stderr.try_iter().collect();
    let out: Vec<String> = stdout.try_iter().collect();
    assert!(status.success(), "exit {status}: {}", err.join("\n"));
    assert!(
        !err.iter().any(|l| l.contains("validation")),
        "validation messages:\n{}",
        err.join("\n")
    );
    (out, err)
}

/// The `--time` of a screenshot's scene file, from its header.
fn shot_time(toml: &str) -> f64 {
    let line = toml
        .lines()
        .find(|l| l.starts_with("# lampa render"))
        .expect("the header says how to render it");
    line.rsplit("--time ")
        .next()
        .unwrap()
        .trim()
        .parse()
        .unwrap()
}

#[test]
fn a_scripted_session_is_validation_clean_and_its_screenshot_is_the_offscreen_render() {
    let Some(display) = display() else { return };
    scripted_session(&display);
}

#[test]
fn the_scripted_session_runs_on_wayland_too() {
    let Some(display) = wayland() else { return };
    scripted_session(&display);
}

/// A session through a resize, a mode key, a drag, a wheel and a screenshot, on `display`.
fn scripted_session(display: &Display) {
    let dir = tempfile::tempdir().unwrap();
    // Frames, not seconds: the animation advances one scene frame per redraw, so the session
    // is the same however fast the machine is. The room is raster; M makes it hybrid, whose
    // 4 samples the view renders as 1 (and says so in the scene file it writes).
    std::fs::write(
        dir.path().join("session.txt"),
        "2 resize 200 150\n4 key M\n5 drag left 30 -10\n6 wheel 1\n8 screenshot shot.png\n9 quit\n",
    )
    .unwrap();
    let scene = repo("assets/scenes/room.toml");
    let (out, err) = run_script(display, dir.path(), &scene, (160, 120));
    let system = if display.wayland { "Wayland" } else { "X11" };
    assert!(
        err.iter()
            .any(|l| l.contains(&format!("window on {system}"))),
        "not on {system}: {err:?}"
    );
    assert!(
        out.iter()
            .any(|l| l.contains("lampa render") && l.contains("shot.toml")),
        "the screenshot line says how to reproduce it: {out:?}"
    );

    let toml_path = dir.path().join("shot.toml");
    let toml = std::fs::read_to_string(&toml_path).unwrap();
    let shot = lampa::scene::load_scene(&toml_path).expect("the screenshot's scene loads");
    let room = lampa::scene::load_scene(&scene).unwrap();
    assert_eq!(
        (shot.output.width, shot.output.height),
        (200, 150),
        "the resize reached the swapchain and the renderer"
    );
    assert_eq!(shot.render.mode, lampa::scene::Mode::Hybrid, "M switched");
    assert_ne!(
        shot.camera.eye, room.camera.eye,
        "the drag and wheel moved the eye"
    );
    assert_eq!(
        shot.camera.target, room.camera.target,
        "an orbit keeps the target"
    );
    let t = shot_time(&toml);
    // Frame 8 is the 8th frame rendered after the first at t = 0 (the resize and the key take
    // effect between frames and stop nothing): 7 frames of 1/25 s, at most one fewer if a
    // recreation left a redraw out.
    assert!((0.2..=0.28 + 1e-9).contains(&t), "t = {t}");

    assert_shot_is_offscreen(&dir.path().join("shot.png"), &shot, t);
}

/// The screenshot `png` is `lampa render` of its scene file `shot` at time `t`.
fn assert_shot_is_offscreen(png: &Path, shot: &lampa::Scene, t: f64) {
    let ctx = crate::common::context();
    let mut renderer = lampa::Renderer::new(ctx.clone(), shot.clone()).unwrap();
    let frame = renderer.render(t).unwrap();
    let offscreen = lampa::capture::encode_rgb8(&frame, shot.output.encoding);
    let png = image::open(png).unwrap().to_rgb8();
    assert_eq!(png.dimensions(), (shot.output.width, shot.output.height));
    // The same renderer on the same device, at the same size, time and camera (the camera's
    // numbers round-trip exactly through the scene file's shortest float text): the images
    // should be equal. One 8-bit step is allowed, for lavapipe rounding a value differently
    // between two runs; anything more is a difference in what was rendered.
    let worst = png
        .as_raw()
        .iter()
        .zip(&offscreen)
        .map(|(a, b)| a.abs_diff(*b))
        .max()
        .unwrap();
    assert!(
        worst <= 1,
        "the screenshot differs from `lampa render` by up to {worst} steps"
    );
    crate::common::assert_no_validation_messages(&ctx);
}

/// How many frames the session submitted while an earlier one was still in flight, from its
/// closing info line.
fn overlapped(err: &[String]) -> u64 {
    let line = err
        .iter()
        .find(|l| l.contains("frames submitted"))
        .unwrap_or_else(|| panic!("no session summary on stderr: {err:?}"));
    let (_, rest) = line.split_once("submitted, ").expect("the summary's words");
    rest.split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn frames_stay_in_flight_across_resizes_and_mode_keys_validation_clean() {
    let Some(display) = display() else { return };
    let dir = tempfile::tempdir().unwrap();
    // Raster, then hybrid, a resize, raytrace and a smaller size: each change drains the frames
    // in flight and re-plans; between them frames overlap. The screenshot comes after frames
    // in flight, so it must wait for the newest one.
    std::fs::write(
        dir.path().join("session.txt"),
        "3 key M\n5 resize 96 72\n8 key M\n10 resize 80 60\n14 screenshot shot.png\n15 quit\n",
    )
    .unwrap();
    let scene = repo("assets/scenes/room.toml");
    let (_, err) = run_script(&display, dir.path(), &scene, (64, 48));
    // Frames 1, 2, 4 (or 6), 7, 9 (or 11), 12, 13 and 14 go while the one before is in flight, less
    // one for each change a slow window system delivers a frame late.
    let overlapped = overlapped(&err);
    assert!(overlapped >= 5, "{overlapped} frames overlapped: {err:?}");
    let toml_path = dir.path().join("shot.toml");
    let shot = lampa::scene::load_scene(&toml_path).expect("the screenshot's scene loads");
    assert_eq!((shot.output.width, shot.output.height), (80, 60));
    assert_eq!(shot.render.mode, lampa::scene::Mode::Raytrace, "M twice");
    let t = shot_time(&std::fs::read_to_string(&toml_path).unwrap());
    assert_shot_is_offscreen(&dir.path().join("shot.png"), &shot, t);
}

#[test]
fn a_bad_edit_is_reported_and_the_last_good_scene_stays() {
    let Some(display) = display() else { return };
    let dir = tempfile::tempdir().unwrap();
    let teapot = repo("assets/models/teapot.obj");
    let good = std::fs::read_to_string(repo("assets/scenes/room.toml"))
        .unwrap()
        .replace("../models/teapot.obj", teapot.to_str().unwrap());
    let scene = dir.path().join("room.toml");
    std::fs::write(&scene, &good).unwrap();
    // Seconds here: the edits come from this test, at the pace of the machine; the last lines
    // end the session long after them. The limits below add up to less than those 30 s and
    // leave room for a cold shader cache on a loaded 2-core machine, the other tests running
    // beside this one.
    std::fs::write(
        dir.path().join("session.txt"),
        "1 screenshot first.png\n30s screenshot last.png\n30s quit\n",
    )
    .unwrap();
    let mut child = view(
        &display,
        dir.path(),
        &[
            "room.toml",
            "--width",
            "48",
            "--height",
            "36",
            "--script",
            "session.txt",
        ],
    );
    let _stdout = lines(child.stdout.take().unwrap());
    let stderr = lines(child.stderr.take().unwrap());
    let wait_for = |what: &str, limit: Duration| -> Vec<String> {
        let start = Instant::now();
        let mut seen = Vec::new();
        while start.elapsed() < limit {
            if let Ok(line) = stderr.recv_timeout(Duration::from_millis(100)) {
                seen.push(line.clone());
                if line.contains(what) {
                    return seen;
                }
            }
        }
        panic!("no `{what}` on stderr within {limit:?}: {seen:?}");
    };
    let start = Instant::now();
    while !dir.path().join("first.toml").exists() {
        assert!(start.elapsed() < Duration::from_secs(15), "no first frame");
        std::thread::sleep(Duration::from_millis(20));
    }
    let bad = good.replace("fov_y = 50", "fov_y = 500");
    std::fs::write(&scene, &bad).unwrap();
    let seen = wait_for("fov_y", Duration::from_secs(6));
    // The same located text `lampa check` (and `render`) prints for the file.
    let check = Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args(["check", "room.toml"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert_eq!(check.status.code(), Some(2));
    let expected = String::from_utf8_lossy(&check.stderr).trim().to_string();
    assert_eq!(seen.last().unwrap().trim(), expected);
    let edited = good.replace("background = [0, 0, 0]", "background = [0.5, 0, 0]");
    std::fs::write(&scene, &edited).unwrap();
    wait_for("reloaded", Duration::from_secs(6));
    let status = finish(child, Duration::from_secs(60));
    let rest: Vec<String> = stderr.try_iter().collect();
    assert!(status.success(), "exit {status}: {rest:?}");
    assert!(!rest.iter().any(|l| l.contains("validation")), "{rest:?}");
    let first = lampa::scene::load_scene(&dir.path().join("first.toml")).unwrap();
    let last = lampa::scene::load_scene(&dir.path().join("last.toml")).unwrap();
    assert_eq!(first.output.background, glam::DVec3::ZERO);
    assert_eq!(last.output.background, glam::DVec3::new(0.5, 0.0, 0.0));
    let png = image::open(dir.path().join("last.png")).unwrap().to_rgb8();
    // A corner of the open room shows the background: the good edit is on screen.
    assert!(png.get_pixel(0, 0)[0] > 100, "{:?}", png.get_pixel(0, 0));
}

#[test]
fn without_a_display_or_with_a_bad_script_view_says_why_and_opens_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_lampa"))
            .arg("view")
            .args(args)
            .current_dir(dir.path())
            .env_remove("DISPLAY")
            .env_remove("WAYLAND_DISPLAY")
            .env_remove("WAYLAND_SOCKET")
            .output()
            .unwrap()
    };
    let out = run(&[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no display is set") && err.contains("xvfb-run"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "one paragraph: {err}");
    // A bad script is refused before any window, naming its file and line (exit 2).
    std::fs::write(dir.path().join("s.txt"), "1 key M\n2 jump\n").unwrap();
    let out = run(&["--script", "s.txt"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.starts_with("lampa: s.txt:2: `jump` is not a command"),
        "{err}"
    );
}

/// Twenty glass balls under a ring of `lights` shadowed point lights, in hybrid mode to
/// `max_depth` 8: a legal scene whose batches run past lavapipe's loop limit at the plan's four
/// pixels a lane (hybrid mode's; the glass's ray trees and a shadow walk per light per hit), and
/// fit it at two.
fn glass_among_lights(lights: usize) -> String {
    let mut text = String::from(
        "[output]\nwidth = 128\nheight = 96\n\
         [camera]\neye = [0, 3, 9]\ntarget = [0, 1, 0]\nfov_y = 45\n\
         [render]\nmode = \"hybrid\"\nmax_depth = 8\nshadows = true\n\
         [[material]]\nname = \"glass\"\ndiffuse = [0.1, 0.1, 0.1]\nspecular = [0.5, 0.5, 0.5]\n\
         shininess = 50\nior = 1.5\ntransparent = true\n\
         [[material]]\nname = \"floor\"\ndiffuse = [0.6, 0.6, 0.6]\n\
         [[object]]\nplane = { center = [0, 0, 0], normal = [0, 1, 0], size = [20, 20] }\n\
         material = \"floor\"\n",
    );
    for i in 0..lights {
        let a = std::f64::consts::TAU * i as f64 / lights as f64;
        text += &format!(
            "[[light]]\ntype = \"point\"\nposition = [{}, {}, {}]\n\
             diffuse = [0.02, 0.02, 0.02]\nspecular = [0.02, 0.02, 0.02]\n",
            6.0 * a.cos(),
            4 + i % 4,
            6.0 * a.sin()
        );
    }
    for i in 0..5 {
        for j in 0..4 {
            text += &format!(
                "[[object]]\nsphere = {{ center = [{}, 0.5, {}], radius = 0.45 }}\n\
                 material = \"glass\"\n",
                i as f64 - 2.0,
                j as f64 - 1.5
            );
        }
    }
    text
}

#[test]
fn a_frame_past_lavapipes_loop_limit_costs_the_view_that_frame_not_the_session() {
    let Some(display) = display() else { return };
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("glass.toml");
    std::fs::write(&scene, glass_among_lights(16)).unwrap();
    std::fs::write(
        dir.path().join("session.txt"),
        "8 screenshot shot.png\n9 quit\n",
    )
    .unwrap();
    // Before, the first frame's error ended the session (exit status 1).
    let (_, err) = run_script(&display, dir.path(), &scene, (128, 96));
    let ctx = crate::common::context();
    let lowered = err.iter().any(|l| {
        l.contains("loop limit at 4 pixel(s) per invocation")
            && l.contains("from now on take 2 pixel(s)")
    });
    match ctx.info().loop_limiter() {
        Some(true) => assert!(
            lowered,
            "the view said it lowered the pixels per invocation: {err:?}"
        ),
        Some(false) => assert!(!lowered, "no loop limit, nothing lowered: {err:?}"),
        None => {}
    }
    // The frames after it are whole: the screenshot is `lampa render` of its scene file, which
    // traces the failing frame again itself (and at two pixels a lane, byte for byte the same).
    let toml_path = dir.path().join("shot.toml");
    let toml = std::fs::read_to_string(&toml_path).unwrap();
    let shot = lampa::scene::load_scene(&toml_path).unwrap();
    assert_shot_is_offscreen(&dir.path().join("shot.png"), &shot, shot_time(&toml));
}
