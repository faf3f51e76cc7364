//! Every class of bad scene through the binary: exit status 2, one message naming the file, line
//! and key with what is allowed, and nothing written.

use std::path::Path;
use std::process::Command;

const GOOD: &str = r#"
[camera]
eye = [0, 1, 5]
target = [0, 0, 0]

[[light]]
type = "point"
position = [2, 3, 4]

[[material]]
name = "red"
diffuse = [0.8, 0.1, 0.1]

[[object]]
sphere = { center = [0, 0, 0], radius = 1 }
material = "red"
"#;

/// Runs `lampa render` on `text` (written as scene.toml) in a fresh folder; returns the exit
/// code, stderr, and whether any file besides the inputs appeared.
fn render(text: &[u8], extra: &[(&str, &[u8])]) -> (Option<i32>, String, bool) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("scene.toml"), text).unwrap();
    for (name, data) in extra {
        std::fs::write(dir.path().join(name), data).unwrap();
    }
    let before = std::fs::read_dir(dir.path()).unwrap().count();
    let out = Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args([
            "render",
            "scene.toml",
            "-o",
            "out.png",
            "--width",
            "16",
            "--height",
            "16",
        ])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let after = std::fs::read_dir(dir.path()).unwrap().count();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        after != before || Path::new(&dir.path().join("out.png")).exists(),
    )
}

fn expect_error(label: &str, text: &str, fragments: &[&str]) {
    expect_error_bytes(label, text.as_bytes(), &[], fragments);
}

fn expect_error_bytes(label: &str, text: &[u8], extra: &[(&str, &[u8])], fragments: &[&str]) {
    let (code, stderr, wrote) = render(text, extra);
    assert_eq!(code, Some(2), "{label}: exit status; stderr: {stderr}");
    for f in fragments {
        assert!(stderr.contains(f), "{label}: `{f}` missing from: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{label}: {stderr}");
    assert_eq!(
        stderr.trim().lines().count(),
        1,
        "{label}: one paragraph: {stderr}"
    );
    assert!(!wrote, "{label}: a file was written");
}

#[test]
fn the_good_scene_renders() {
    let (code, stderr, wrote) = render(GOOD.as_bytes(), &[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(wrote);
}

#[test]
fn toml_syntax_error() {
    // The unclosed array on line 3 is noticed where the next line begins.
    expect_error(
        "syntax",
        &GOOD.replace("eye = [0, 1, 5]", "eye = [0, 1, 5"),
        &["scene.toml:4:1", "expected"],
    );
}

#[test]
fn invalid_utf8() {
    let mut bytes = GOOD.as_bytes().to_vec();
    bytes.extend_from_slice(b"# \xff\xfe\n");
    expect_error_bytes("utf-8", &bytes, &[], &["scene.toml:17:3", "UTF-8"]);
}

#[test]
fn unknown_key_suggests_the_closest() {
    expect_error(
        "unknown key",
        &GOOD.replace("diffuse = [0.8", "difuse = [0.8"),
        &["scene.toml:12:1", "difuse", "did you mean `diffuse`"],
    );
}

#[test]
fn wrong_type() {
    expect_error(
        "type",
        &GOOD.replace("radius = 1", "radius = \"big\""),
        &["scene.toml:15:", "radius"],
    );
}

#[test]
fn nan_and_infinity() {
    expect_error(
        "nan",
        &GOOD.replace("position = [2, 3, 4]", "position = [2, nan, 4]"),
        &["scene.toml:8:", "position"],
    );
    expect_error(
        "inf",
        &GOOD.replace("radius = 1", "radius = inf"),
        &["scene.toml:15:", "radius"],
    );
}

#[test]
fn out_of_range_values() {
    let cases = [
        (
            "[[light]]\ntype = \"point\"",
            "[[light]]\ncutoff = 95\ntype = \"point\"",
            "cutoff",
            "90",
        ),
        (
            "name = \"red\"",
            "name = \"red\"\nshininess = 20000",
            "shininess",
            "10000",
        ),
        (
            "[camera]",
            "[output]\nsamples = 3\n[camera]",
            "samples",
            "8",
        ),
        ("[camera]", "[output]\nwidth = 0\n[camera]", "width", ""),
        (
            "target = [0, 0, 0]",
            "target = [0, 0, 0]\nfov_y = 180",
            "fov_y",
            "180",
        ),
        ("radius = 1", "radius = -1", "radius", ""),
        (
            "position = [2, 3, 4]",
            "position = [2, 3, 4]\nattenuation = [0, 0, 0]",
            "attenuation",
            "",
        ),
    ];
    for (from, to, key, allowed) in cases {
        expect_error(
            key,
            &GOOD.replacen(from, to, 1),
            &["scene.toml:", key, allowed],
        );
    }
}

#[test]
fn duplicate_and_undefined_material_names() {
    expect_error(
        "duplicate",
        &format!("{GOOD}\n[[material]]\nname = \"red\"\n"),
        &["scene.toml:19:8", "red", "line 11"],
    );
    expect_error(
        "undefined",
        &GOOD.replace("material = \"red\"", "material = \"rde\""),
        &["scene.toml:16:", "rde", "red"],
    );
}

#[test]
fn degenerate_vectors_and_cameras() {
    expect_error(
        "zero direction",
        &GOOD.replace(
            "type = \"point\"\nposition = [2, 3, 4]",
            "type = \"directional\"\ndirection = [0, 0, 0]",
        ),
        &["scene.toml:8:", "direction"],
    );
    expect_error(
        "up parallel",
        &GOOD.replace("target = [0, 0, 0]", "target = [0, 0, 0]\nup = [0, 1, 5]"),
        &["scene.toml:", "up"],
    );
    expect_error(
        "eye is target",
        &GOOD.replace("eye = [0, 1, 5]", "eye = [0, 0, 0]"),
        &["scene.toml:", "eye"],
    );
}

#[test]
fn missing_required_keys() {
    expect_error(
        "no eye",
        &GOOD.replace("eye = [0, 1, 5]\n", ""),
        &["scene.toml:2:", "eye"],
    );
    expect_error(
        "no light type",
        &GOOD.replace("type = \"point\"\n", ""),
        &["scene.toml:", "type"],
    );
    expect_error(
        "no geometry",
        &GOOD.replace("sphere = { center = [0, 0, 0], radius = 1 }\n", ""),
        &["scene.toml:", "object[0]"],
    );
}

#[test]
fn a_motion_on_a_directional_light() {
    expect_error(
        "motion",
        &GOOD.replace(
            "type = \"point\"\nposition = [2, 3, 4]",
            "type = \"directional\"\ndirection = [0, -1, 0]\nmotion = { type = \"orbit\", center = [0, 0, 0], radius = 1, period = 2 }",
        ),
        &["scene.toml:9:", "motion"],
    );
}

#[test]
fn meshes_that_do_not_load() {
    let scene = GOOD.replace(
        "sphere = { center = [0, 0, 0], radius = 1 }",
        "mesh = \"model.obj\"",
    );
    expect_error("missing obj", &scene, &["scene.toml:15:", "model.obj"]);
    let cases: [(&str, &[u8], &str); 5] = [
        (
            "malformed face",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 two 3\n",
            "model.obj:4",
        ),
        (
            "bad index",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
            "model.obj:4",
        ),
        (
            "nan",
            b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n",
            "model.obj:2",
        ),
        ("no faces", b"v 0 0 0\nv 1 0 0\n", "model.obj"),
        (
            "missing mtl",
            b"mtllib nothere.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
            "nothere.mtl",
        ),
    ];
    for (label, obj, fragment) in cases {
        expect_error_bytes(
            label,
            scene.as_bytes(),
            &[("model.obj", obj)],
            &["scene.toml:15:", fragment],
        );
    }
}

#[test]
fn a_missing_scene_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args(["render", "nowhere.toml"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nowhere.toml"));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn an_unreadable_scene_path() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("scene.toml")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args(["render", "scene.toml"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("scene.toml"), "{err}");
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "only the folder itself"
    );
}

#[test]
fn an_unknown_output_extension() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("scene.toml"), GOOD).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args(["render", "scene.toml", "-o", "out.jpg"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("out.jpg") && err.contains(".png"), "{err}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

/// A scene file that never ends is refused at the size limit instead of filling memory.
#[test]
fn an_endless_scene_file_hits_the_size_limit() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args(["render", "/dev/zero"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/dev/zero") && err.contains("16 MiB"), "{err}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}
