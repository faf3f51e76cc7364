//! The `lampa` binary end to end, as a user runs it: exit statuses, messages, files written.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn lampa(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args(args)
        .current_dir(dir)
        .env("LAMPA_VALIDATION", "1")
        .output()
        .expect("the lampa binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn render_writes_a_png_of_the_asked_size_with_no_validation_message() {
    let dir = tempfile::tempdir().unwrap();
    let out = lampa(
        &[
            "render",
            "--width",
            "64",
            "--height",
            "48",
            "--samples",
            "1",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(!stderr(&out).contains("validation"), "{}", stderr(&out));
    let image = image::open(dir.path().join("lampa.png")).unwrap();
    assert_eq!((image.width(), image.height()), (64, 48));
    // The default room is lit: not a black (or single-colour) frame.
    let rgb = image.to_rgb8();
    let distinct: std::collections::HashSet<_> = rgb.pixels().map(|p| p.0).collect();
    assert!(
        distinct.len() > 50,
        "only {} distinct colours",
        distinct.len()
    );
}

#[test]
fn render_a_scene_file_to_exr() {
    let dir = tempfile::tempdir().unwrap();
    let scene = repo().join("assets/scenes/moving-light.toml");
    let out = lampa(
        &[
            "render",
            scene.to_str().unwrap(),
            "-o",
            "frame.exr",
            "--width",
            "40",
            "--height",
            "30",
            "--time",
            "1.0",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let image = image::open(dir.path().join("frame.exr"))
        .unwrap()
        .to_rgb32f();
    assert_eq!(image.dimensions(), (40, 30));
    assert!(image.pixels().all(|p| p.0.iter().all(|c| c.is_finite())));
}

/// lampa starts itself again for glibc's huge-page tunable (src/cli/heap.rs); run through the
/// dynamic loader, the executable is the loader, and that exec had started the loader with
/// lampa's arguments (`lampa render ...` exited 127, `--version` printed the loader's version).
#[test]
fn run_through_the_dynamic_loader_it_is_still_lampa() {
    let loader = Path::new("/lib64/ld-linux-x86-64.so.2");
    if !cfg!(all(target_os = "linux", target_arch = "x86_64")) || !loader.exists() {
        return;
    }
    for tunables in [None, Some("glibc.malloc.hugetlb=0")] {
        let mut command = Command::new(loader);
        command.arg(env!("CARGO_BIN_EXE_lampa")).arg("--version");
        command.env_remove("GLIBC_TUNABLES");
        if let Some(t) = tunables {
            command.env("GLIBC_TUNABLES", t);
        }
        let out = command.output().expect("the loader runs");
        assert!(out.status.success(), "{}", stderr(&out));
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.starts_with("lampa "), "{text}");
    }
}

#[test]
fn info_names_the_device() {
    let out = lampa(&["info"], &repo());
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    // CI runs on Mesa's lavapipe, which calls itself llvmpipe.
    assert!(text.contains("device 0:"), "{text}");
    assert!(
        text.to_lowercase().contains("llvmpipe") || text.contains("GPU"),
        "{text}"
    );
    // lampa asks for 1.3; lavapipe reports what it offers (Mesa 22.3: 1.3, 25.0: 1.4).
    let minor = text
        .split("Vulkan 1.")
        .nth(1)
        .and_then(|v| v.split('.').next())
        .and_then(|m| m.parse::<u32>().ok());
    assert!(minor.is_some_and(|m| m >= 3), "{text}");
}

#[test]
fn a_missing_scene_exits_2_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = lampa(&["render", "no-such-scene.toml"], dir.path());
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("no-such-scene.toml"),
        "{}",
        stderr(&out)
    );
    assert!(!dir.path().join("lampa.png").exists());
}

#[test]
fn check_prints_the_plan_as_json() {
    let out = lampa(&["check", "assets/scenes/room.toml", "--json"], &repo());
    assert!(out.status.success(), "{}", stderr(&out));
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(plan["passes"][0]["name"], "raster");
    assert!(plan["left_out"]
        .as_array()
        .unwrap()
        .iter()
        .any(|l| l["what"].as_str().unwrap().contains("trace")));
    assert!(plan["buffers"].as_array().unwrap().len() >= 4);
}

/// Issue 10: the plan's colour target follows the output named with -o, with its reason, in
/// --json and in the text.
#[test]
fn check_shows_the_colour_target_chosen_for_the_output() {
    let scene = "tests/bench/eight_lights.toml";
    let json = |args: &[&str]| -> serde_json::Value {
        let out = lampa(&[&["check", scene, "--json"], args].concat(), &repo());
        assert!(out.status.success(), "{}", stderr(&out));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    // A linear PNG by default (render's default output is lampa.png).
    let png = json(&[]);
    assert_eq!(png["target"]["format"], "rgba8_unorm");
    assert_eq!(png["target"]["readback"], "rgb8");
    let reason = png["target"]["reason"].as_str().unwrap();
    assert!(reason.contains("8-bit PNG"), "{reason}");
    let images = png["images"].as_array().unwrap();
    assert_eq!(images[0]["format"], "rgba8_unorm");
    let exr = json(&["-o", "frame.exr"]);
    assert_eq!(exr["target"]["format"], "rgba32_float");
    assert!(exr["target"]["reason"].as_str().unwrap().contains("EXR"));
    let gif = json(&["-o", "anim.gif"]);
    assert_eq!(gif["target"]["format"], "rgba8_unorm");
    assert!(gif["target"]["reason"]
        .as_str()
        .unwrap()
        .contains("8-bit GIF"));
    // A raytraced scene's kernel stores each pixel once, encoded: 8 bits for a PNG; hybrid's
    // trace pass composites in float, for a PNG too.
    let traced = |scene: &str| -> serde_json::Value {
        let out = lampa(&["check", scene, "--json"], &repo());
        assert!(out.status.success(), "{}", stderr(&out));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let raytraced = traced("assets/scenes/whitted.toml");
    assert_eq!(raytraced["target"]["format"], "rgba8_unorm");
    assert!(raytraced["target"]["reason"]
        .as_str()
        .unwrap()
        .contains("trace kernel writes each pixel once"));
    let dir = tempfile::tempdir().unwrap();
    let whitted = std::fs::read_to_string(repo().join("assets/scenes/whitted.toml")).unwrap();
    let hybrid_scene = dir.path().join("hybrid.toml");
    std::fs::write(
        &hybrid_scene,
        whitted.replace("mode = \"raytrace\"", "mode = \"hybrid\""),
    )
    .unwrap();
    let hybrid = traced(hybrid_scene.to_str().unwrap());
    assert_eq!(hybrid["target"]["format"], "rgba32_float");
    assert!(hybrid["target"]["reason"]
        .as_str()
        .unwrap()
        .contains("mode is"));
    let text = lampa(&["check", scene], &repo());
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("colour target: Rgba8Unorm, read back as rgb8"),
        "{text}"
    );
    let bad = lampa(&["check", scene, "-o", "frame.tiff"], &repo());
    assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
}

/// build.rs is run again (its compiled binary, from this very build) over a shader folder with a
/// deliberate error: it must fail and name the file and line.
#[test]
fn a_glsl_error_fails_the_shader_build_with_path_and_line() {
    let profile_dir = std::env::current_exe()
        .unwrap()
        .parent()
        .and_then(Path::parent)
        .unwrap()
        .to_path_buf();
    let script = std::fs::read_dir(profile_dir.join("build"))
        .unwrap()
        .flatten()
        .map(|e| e.path().join("build-script-build"))
        .filter(|p| {
            p.exists()
                && p.parent()
                    .unwrap()
                    .file_name()
                    .unwrap()
                    .to_string_lossy()
                    .starts_with("lampa-")
        })
        .max_by_key(|p| p.metadata().and_then(|m| m.modified()).ok())
        .expect("lampa's compiled build script");
    let root = tempfile::tempdir().unwrap();
    let shaders = root.path().join("shaders");
    std::fs::create_dir_all(shaders.join("include")).unwrap();
    std::fs::write(
        shaders.join("broken.frag"),
        "#version 460\nlayout(location = 0) out vec4 c;\nvoid main() {\n    c = vec4(undeclared);\n}\n",
    )
    .unwrap();
    let out_dir = root.path().join("out");
    std::fs::create_dir_all(&out_dir).unwrap();
    let out = Command::new(script)
        .env("CARGO_MANIFEST_DIR", root.path())
        .env("OUT_DIR", &out_dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let text = stderr(&out);
    assert!(text.contains("shaders/broken.frag:4:"), "{text}");
    assert!(text.contains("undeclared"), "{text}");
}

/// `lampa report` end to end on a small scene: the three files, a row per setting, and errors
/// that fall as the knobs go up (the ladder measures something real).
#[test]
fn report_writes_error_against_time_for_each_setting() {
    let dir = tempfile::tempdir().unwrap();
    let scene = repo().join("assets/scenes/materials.toml");
    let out = lampa(
        &[
            "report",
            scene.to_str().unwrap(),
            "-o",
            "rep",
            "--width",
            "96",
            "--height",
            "64",
            "--frames",
            "2",
            "--truth-samples",
            "3",
            "--quiet",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(!stderr(&out).contains("validation"), "{}", stderr(&out));
    let csv = std::fs::read_to_string(dir.path().join("rep/report.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    // shading x2, sphere segments x6, samples x4.
    assert_eq!(rows.len(), 12, "{csv}");
    let rmse = |knob: &str, value: &str| -> f64 {
        rows.iter()
            .find(|r| r[0] == knob && r[1] == value)
            .unwrap_or_else(|| panic!("no row {knob} = {value}"))[3]
            .parse()
            .unwrap()
    };
    assert!(
        rmse("sphere segments", "8") > rmse("sphere segments", "64"),
        "{csv}"
    );
    assert!(rmse("samples", "1") > rmse("samples", "8"), "{csv}");
    assert!(rows.iter().any(|r| r[7] == "true"), "a Pareto front: {csv}");
    let md = std::fs::read_to_string(dir.path().join("rep/report.md")).unwrap();
    assert!(
        md.contains("Not measured") && md.contains("max_depth"),
        "{md}"
    );
    let png = image::open(dir.path().join("rep/report.png")).unwrap();
    assert!(png.width() > 100 && png.height() > 100);
}

/// SPEC 5: `bench --json` reports the frame loop, and with `--no-encode` encodes nothing and says
/// so with a null `encode_ms`.
#[test]
fn bench_json_with_and_without_encoding() {
    let dir = tempfile::tempdir().unwrap();
    let scene = repo().join("tests/bench/eight_lights.toml");
    for no_encode in [false, true] {
        let mut args = vec![
            "bench",
            scene.to_str().unwrap(),
            "--frames",
            "3",
            "--width",
            "64",
            "--height",
            "36",
            "--json",
        ];
        if no_encode {
            args.push("--no-encode");
        }
        let out = lampa(&args, dir.path());
        assert!(out.status.success(), "{}", stderr(&out));
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(report["frames"], 3);
        assert_eq!(
            (report["width"].as_u64(), report["height"].as_u64()),
            (Some(64), Some(36))
        );
        assert!(report["wall_ms"]["median"]
            .as_f64()
            .is_some_and(|m| m > 0.0));
        assert_eq!(report["passes"][0]["name"], "raster");
        assert!(report["passes"][0]["gpu_ms"]["median"]
            .as_f64()
            .is_some_and(|m| m > 0.0));
        assert_eq!(
            report["encode_ms"].is_null(),
            no_encode,
            "encode_ms: {}",
            report["encode_ms"]
        );
    }
    assert!(
        std::fs::read_dir(dir.path()).unwrap().next().is_none(),
        "bench writes no file"
    );
}

/// `bench`'s text output gives the traced pass's ray tree level by level, and the levels add up
/// to the totals by kind (primary is depth 0's closest-hit rays, secondary the deeper ones).
#[test]
fn bench_text_prints_the_ray_tree_by_depth() {
    let dir = tempfile::tempdir().unwrap();
    let scene = repo().join("assets/scenes/whitted.toml");
    let args = [
        "bench",
        scene.to_str().unwrap(),
        "--frames",
        "1",
        "--width",
        "32",
        "--height",
        "24",
    ];
    let out = lampa(&args, dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    let number = |s: &str| s.trim().parse::<u64>().unwrap();
    let totals = text
        .lines()
        .find_map(|l| l.split_once("rays per frame: "))
        .map(|(_, r)| {
            r.split(", ")
                .map(|kind| number(kind.split_whitespace().next().unwrap()))
                .collect::<Vec<_>>()
        })
        .unwrap_or_else(|| panic!("no ray counts in {text}"));
    let levels: Vec<(u64, u64)> = text
        .lines()
        .find_map(|l| l.split_once("by depth (closest + shadow): "))
        .unwrap_or_else(|| panic!("no ray tree in {text}"))
        .1
        .split(", ")
        .map(|level| {
            let (_, counts) = level.split_once(": ").unwrap();
            let (closest, shadow) = counts.split_once(" + ").unwrap();
            (number(closest), number(shadow))
        })
        .collect();
    // Whitted's spheres reflect and refract: the tree is deeper than the primary level.
    assert!(levels.len() > 1, "{levels:?}");
    assert_eq!(levels[0].0, totals[0], "primary: {text}");
    assert_eq!(
        levels[1..].iter().map(|l| l.0).sum::<u64>(),
        totals[1],
        "{text}"
    );
    assert_eq!(levels.iter().map(|l| l.1).sum::<u64>(), totals[2], "{text}");
    // A list scene walks no tree, and the walks' line is left out.
    assert!(!text.contains("tree walks"), "{text}");
}

/// `bench` counts the rays in a second, untimed run over the timed frames (the timed pipeline
/// does not count them); `--no-rays` skips it, and the JSON's ray fields are then null.
#[test]
fn bench_no_rays_times_the_frames_only() {
    let dir = tempfile::tempdir().unwrap();
    let scene = repo().join("assets/scenes/whitted.toml");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "bench",
            scene.to_str().unwrap(),
            "--frames",
            "2",
            "--width",
            "32",
            "--height",
            "24",
            "--no-encode",
            "--json",
        ];
        args.extend_from_slice(extra);
        let out = lampa(&args, dir.path());
        assert!(out.status.success(), "{}", stderr(&out));
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let counted = run(&[]);
    assert_eq!(
        counted["rays"]["primary"].as_f64(),
        Some(32.0 * 24.0),
        "{counted}"
    );
    assert!(counted["passes"][0]["rays_per_second"].as_f64().unwrap() > 0.0);
    assert!(counted["per_frame"][1]["rays"].is_object(), "{counted}");
    // Whitted's five records are a list, which no ray walks a tree for.
    for kind in ["closest", "shadow"] {
        for count in ["nodes", "node_slots", "primitives", "primitive_slots"] {
            assert_eq!(
                counted["rays"]["walk"][kind][count].as_f64(),
                Some(0.0),
                "{counted}"
            );
        }
    }
    let timed = run(&["--no-rays"]);
    assert!(timed["rays"].is_null(), "{timed}");
    assert!(timed["passes"][0]["rays_per_second"].is_null(), "{timed}");
    assert!(timed["passes"][0]["gpu_ms"]["median"].as_f64().unwrap() > 0.0);
}
