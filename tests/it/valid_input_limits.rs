//! Issue 15, the input side: valid but extreme scenes through the binary. Each either renders
//! right, in bounded time and with finite values, or is refused with exit status 2 and a message
//! naming the file, line and key and saying why.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const CAMERA: &str =
    "[output]\nwidth = 24\nheight = 16\n[camera]\neye = [0, 1, 6]\ntarget = [0, 1, 0]\n";

struct Run {
    code: Option<i32>,
    stderr: String,
    elapsed: Duration,
    dir: tempfile::TempDir,
}

impl Run {
    fn file(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
}

/// Runs `lampa ARGS` with `scene` as scene.toml in a fresh folder, killed after `limit` (a hang
/// fails the test rather than the suite).
fn lampa(scene: &str, args: &[&str], limit: Duration) -> Run {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("scene.toml"), scene).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args(args)
        .current_dir(dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait(child, limit, dir)
}

fn wait(mut child: std::process::Child, limit: Duration, dir: tempfile::TempDir) -> Run {
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("lampa ran past {limit:?}: a hang");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let elapsed = start.elapsed();
    let Output { status, stderr, .. } = child.wait_with_output().unwrap();
    Run {
        code: status.code(),
        stderr: String::from_utf8_lossy(&stderr).into_owned(),
        elapsed,
        dir,
    }
}

#[track_caller]
fn refused(run: &Run, fragments: &[&str]) {
    assert_eq!(run.code, Some(2), "exit status; stderr: {}", run.stderr);
    for f in fragments {
        assert!(run.stderr.contains(f), "{:?} lacks {f:?}", run.stderr);
    }
    assert_eq!(
        run.stderr.trim().lines().count(),
        1,
        "one paragraph: {}",
        run.stderr
    );
}

fn pendulum(extra: &str) -> String {
    format!(
        "{CAMERA}[[light]]\ntype = \"point\"\nposition = [0, 3, 0]\n\
         motion = {{ type = \"pendulum\", pivot = [0, 4, 0], length = 2, amplitude = 60{extra} }}\n\
         [[object]]\nsphere = {{ center = [0, 1, 0], radius = 1 }}\n"
    )
}

fn lit_pixels(path: &Path) -> usize {
    let image = image::open(path).unwrap().to_rgb8();
    image
        .pixels()
        .filter(|p| p.0.iter().any(|&c| c > 0))
        .count()
}

#[test]
fn issue15_huge_times_on_an_undamped_pendulum_do_not_hang() {
    // --time 1e300 ran forever and 1e9 took 1.5 s: the pendulum was integrated from t = 0.
    for t in ["1e300", "1e9", "1e7"] {
        let run = lampa(
            &pendulum(""),
            &["render", "scene.toml", "--time", t, "-o", "p.png"],
            Duration::from_secs(60),
        );
        assert_eq!(run.code, Some(0), "--time {t}: {}", run.stderr);
        // Far below the minutes an integration from 0 takes; the bound only catches a relapse.
        assert!(
            run.elapsed < Duration::from_secs(30),
            "--time {t} took {:?}",
            run.elapsed
        );
        assert!(lit_pixels(&run.file("p.png")) > 0);
    }
}

#[test]
fn issue15_a_damped_pendulum_past_its_step_cap_is_refused_not_hung() {
    let run = lampa(
        &pendulum(", damping = 1e-5"),
        &["render", "scene.toml", "--time", "1e300", "-o", "p.png"],
        Duration::from_secs(60),
    );
    refused(
        &run,
        &[
            "scene.toml",
            "time 1e300 s",
            "light[0].motion",
            "step by step",
        ],
    );
    assert!(!run.file("p.png").exists(), "nothing written");
    // With damping that brings it to rest, every time is reachable.
    let run = lampa(
        &pendulum(", damping = 1"),
        &["render", "scene.toml", "--time", "1e300", "-o", "p.png"],
        Duration::from_secs(60),
    );
    assert_eq!(run.code, Some(0), "{}", run.stderr);
}

#[test]
fn issue15_stiff_pendulums_are_refused_at_validation() {
    // length = 1e-300 or gravity = 1e300 passed validation and hung at any t > 0.
    let run = lampa(
        &pendulum("").replace("length = 2", "length = 1e-300"),
        &["check", "scene.toml"],
        Duration::from_secs(30),
    );
    refused(
        &run,
        &[
            "scene.toml:",
            "light[0].motion.length = 1e-300",
            "small-angle period",
        ],
    );
    let run = lampa(
        &pendulum(", gravity = 1e300"),
        &["check", "scene.toml"],
        Duration::from_secs(30),
    );
    refused(
        &run,
        &["light[0].motion.length = 2 with light[0].motion.gravity = 1e300"],
    );
}

fn sphere_scene(light: &str, material: &str) -> String {
    format!(
        "{CAMERA}[lighting]\nambient = [0, 0, 0]\n[[light]]\ntype = \"point\"\n{light}\n\
         [[material]]\nname = \"m\"\n{material}\n\
         [[object]]\nsphere = {{ center = [0, 1, 0], radius = 1 }}\nmaterial = \"m\"\n"
    )
}

#[test]
fn issue15_colours_beyond_single_precision_are_refused() {
    // diffuse = 1e39 gave NaN and infinite pixels.
    let run = lampa(
        &sphere_scene("position = [2, 3, 4]\ndiffuse = [1e39, 1e39, 1e39]", ""),
        &["check", "scene.toml"],
        Duration::from_secs(30),
    );
    refused(
        &run,
        &[
            "scene.toml:12:",
            "light[0].diffuse[0] = 1e39",
            "allowed 0 to 1e30",
        ],
    );
    let run = lampa(
        &CAMERA.replace("width = 24", "background = [1e300, 0, 0]\nwidth = 24"),
        &["check", "scene.toml"],
        Duration::from_secs(30),
    );
    refused(&run, &["output.background[0] = 1e300"]);
}

#[test]
fn issue15_the_largest_colours_shade_finite() {
    let run = lampa(
        &sphere_scene(
            "position = [2, 3, 4]\nambient = [1e30, 1e30, 1e30]\ndiffuse = [1e30, 1e30, 1e30]\n\
             specular = [1e30, 1e30, 1e30]\nattenuation = [0, 0, 1e-30]",
            "ambient = [1e30, 1e30, 1e30]\ndiffuse = [1e30, 1e30, 1e30]\n\
             specular = [1e30, 1e30, 1e30]\nemission = [1e30, 0, 0]\nshininess = 0",
        )
        .replace(
            "width = 24",
            "background = [1e30, 1e30, 1e30]\nsamples = 4\nwidth = 24",
        ),
        &["render", "scene.toml", "-o", "big.exr"],
        Duration::from_secs(60),
    );
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let image = image::open(run.file("big.exr")).unwrap().to_rgb32f();
    let bad = image
        .pixels()
        .filter(|p| !p.0.iter().all(|c| c.is_finite()))
        .count();
    assert_eq!(bad, 0, "NaN or infinite pixels");
    // Saturated, not wrapped around or zeroed: every pixel is at the colour bound.
    assert!(image.pixels().all(|p| p.0.iter().all(|&c| c >= 0.99e30)));
}

#[test]
fn issue15_a_far_light_still_lights() {
    // A point light at 3.5e19 lit nothing (its squared distance overflowed f32) while one at
    // 3.5e18 lit the sphere.
    let mut counts = Vec::new();
    for p in ["3.5e18", "3.5e19", "3.5e36"] {
        let run = lampa(
            &sphere_scene(
                &format!("position = [{p}, {p}, {p}]"),
                "diffuse = [1, 1, 1]",
            ),
            &["render", "scene.toml", "-o", "far.png"],
            Duration::from_secs(60),
        );
        assert_eq!(run.code, Some(0), "{}", run.stderr);
        counts.push(lit_pixels(&run.file("far.png")));
    }
    assert!(counts[0] > 0, "the nearer light lights the sphere");
    assert_eq!(counts[1], counts[0], "the far one lights the same half");
    assert_eq!(
        counts[2], counts[0],
        "so does one far beyond f32's squared range"
    );
    // check lists as kept only lights that light something: a far light with attenuation is
    // left out, with the reason; the far one without attenuation is kept.
    let check = |light: &str| {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("scene.toml"), sphere_scene(light, "")).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_lampa"))
            .args(["check", "--json", "scene.toml"])
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let plan = check("position = [1e30, 0, 0]\nattenuation = [1, 0, 1]");
    assert_eq!(plan["lights"], serde_json::json!([]), "{plan}");
    let reason = plan["left_out"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["what"] == "light[0]")
        .map(|l| l["reason"].to_string())
        .unwrap_or_default();
    assert!(reason.contains("from the nearest geometry"), "{plan}");
    let plan = check("position = [3.5e19, 3.5e19, 3.5e19]");
    assert_eq!(plan["lights"], serde_json::json!([0]), "{plan}");
    let run = lampa(
        &sphere_scene("position = [1e39, 0, 0]", ""),
        &["check", "scene.toml"],
        Duration::from_secs(30),
    );
    refused(&run, &["light[0].position[0] = 1e39", "single precision"]);
}

#[test]
fn issue15_precision_cliffs_are_refused_with_the_reason() {
    let camera = |line: &str| format!("{CAMERA}{line}\n");
    let run = lampa(
        &camera("near = 1e-39"),
        &["check", "scene.toml"],
        Duration::from_secs(30),
    );
    refused(
        &run,
        &[
            "scene.toml:7:",
            "camera.near = 1e-39",
            "normal single-precision",
        ],
    );
    let run = lampa(
        &camera("fov_y = 1e-300"),
        &["check", "scene.toml"],
        Duration::from_secs(30),
    );
    refused(&run, &["camera.fov_y = 1e-300", "single precision"]);
    let run = lampa(
        &camera("near = 1e-30\nfar = 1e10"),
        &["check", "scene.toml"],
        Duration::from_secs(30),
    );
    refused(&run, &["camera.near / camera.far", "flushed to zero"]);
    let floor = |size: &str| {
        format!("{CAMERA}far = 1e12\n[[object]]\nplane = {{ center = [0, -1, 0], size = [{size}, {size}] }}\n")
    };
    let run = lampa(
        &floor("2e10"),
        &["check", "scene.toml"],
        Duration::from_secs(30),
    );
    refused(&run, &["object[0].plane", "from camera.eye", "camera.near"]);
    let run = lampa(
        &floor("2e4"),
        &["render", "scene.toml", "-o", "floor.png"],
        Duration::from_secs(60),
    );
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    assert!(lit_pixels(&run.file("floor.png")) > 0, "the floor is drawn");
}

#[test]
fn issue15_unknown_keys_are_escaped_and_cut_short() {
    let run = lampa(
        &format!("{CAMERA}\"ab\u{202e}cd\" = 1\n"),
        &["check", "scene.toml"],
        Duration::from_secs(30),
    );
    refused(&run, &["unknown key `ab\\u{202e}cd`"]);
    assert!(
        !run.stderr.contains('\u{202e}'),
        "no raw override character"
    );
    let run = lampa(
        &format!("{CAMERA}{} = 1\n", "x".repeat(5_000_000)),
        &["check", "scene.toml"],
        Duration::from_secs(30),
    );
    refused(&run, &["unknown key `xxx", "...`"]);
    assert!(run.stderr.len() < 400, "{} bytes", run.stderr.len());
}

#[test]
fn issue15_eye_and_target_close_together_are_told_apart() {
    // 1e-300 apart: double precision resolves it, so it is a valid camera.
    let scene = "[camera]\neye = [0, 0, 1e-300]\ntarget = [0, 0, 0]\n";
    let run = lampa(scene, &["check", "scene.toml"], Duration::from_secs(30));
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let scene = "[camera]\neye = [1, 0, 1]\ntarget = [1, 0, 1.0000000000000002]\n";
    let run = lampa(scene, &["check", "scene.toml"], Duration::from_secs(30));
    refused(
        &run,
        &["camera.target", "is only 2.220e-16 from camera.eye"],
    );
    let scene = "[camera]\neye = [1, 0, 1]\ntarget = [1, 0, 1]\n";
    let run = lampa(scene, &["check", "scene.toml"], Duration::from_secs(30));
    refused(&run, &["is the same point as camera.eye"]);
}

#[test]
fn issue15_host_memory_exhaustion_is_an_error_not_an_abort() {
    // Under a 2 GB address-space limit a 4000x4000 frame aborted with SIGABRT in Frame::new. The
    // limits span where, on lavapipe, the device targets, the frame being averaged and the PNG
    // encoding buffer each run out first; whichever it is, the run ends with a message.
    for limit in [1_300_000, 1_600_000, 1_900_000, 2_000_000] {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("scene.toml"), pendulum("")).unwrap();
        let child = Command::new("sh")
            .args([
                "-c",
                &format!(
                    "ulimit -v {limit}; exec \"$0\" render scene.toml --width 4000 --height 4000 \
                     -o big.png"
                ),
                env!("CARGO_BIN_EXE_lampa"),
            ])
            .current_dir(dir.path())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let run = wait(child, Duration::from_secs(120), dir);
        match run.code {
            Some(0) => assert!(run.file("big.png").exists()),
            Some(1) => {
                assert!(run.stderr.contains("memory"), "{limit}: {}", run.stderr);
                assert_eq!(
                    run.stderr.trim().lines().count(),
                    1,
                    "{limit}: {}",
                    run.stderr
                );
                assert!(!run.file("big.png").exists(), "nothing written");
            }
            other => panic!(
                "ulimit -v {limit}: exit {other:?} (None: a signal): {}",
                run.stderr
            ),
        }
    }
}
