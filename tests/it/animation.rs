//! Frame sequences through the binary: frames are reproducible on their own (so a range can be
//! split over processes and joined), GIFs hold every requested frame at the scene's rate.

use std::path::{Path, PathBuf};
use std::process::Command;

fn lampa(args: &[&str], dir: &Path) {
    let out = Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args(args)
        .current_dir(dir)
        .env("LAMPA_VALIDATION", "1")
        .output()
        .expect("the lampa binary runs");
    assert!(
        out.status.success(),
        "lampa {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn scene(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("assets/scenes")
        .join(name)
        .display()
        .to_string()
}

const SIZE: [&str; 6] = ["--width", "48", "--height", "36", "--samples", "4"];

#[test]
fn frames_split_over_three_processes_are_byte_identical_to_one_process() {
    let one = tempfile::tempdir().unwrap();
    let split = tempfile::tempdir().unwrap();
    let room = scene("room.toml");
    let mut args = vec![
        "render",
        room.as_str(),
        "--frames",
        "0..6",
        "-o",
        "f_{frame:04}.png",
    ];
    args.extend(SIZE);
    lampa(&args, one.path());
    // Three processes, as three machines of a render farm would run them.
    let handles: Vec<_> = ["0..2", "2..4", "4..6"]
        .into_iter()
        .map(|range| {
            let dir = split.path().to_path_buf();
            let room = room.clone();
            std::thread::spawn(move || {
                let mut args = vec![
                    "render",
                    room.as_str(),
                    "--frames",
                    range,
                    "-o",
                    "f_{frame:04}.png",
                ];
                args.extend(SIZE);
                lampa(&args, &dir);
            })
        })
        .collect();
    for h in handles {
        h.join().unwrap();
    }
    for k in 0..6 {
        let name = format!("f_{k:04}.png");
        let a = std::fs::read(one.path().join(&name)).unwrap();
        let b = std::fs::read(split.path().join(&name)).unwrap();
        assert!(a == b, "frame {k} differs between one process and three");
    }
    // Frames differ from each other: the lights really moved.
    let first = std::fs::read(one.path().join("f_0000.png")).unwrap();
    let last = std::fs::read(one.path().join("f_0005.png")).unwrap();
    assert_ne!(first, last);
}

#[test]
fn a_frame_alone_equals_the_same_frame_in_a_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let ml = scene("moving-light.toml");
    let mut args = vec![
        "render",
        ml.as_str(),
        "--frames",
        "3..6",
        "-o",
        "seq_{frame}.png",
    ];
    args.extend(SIZE);
    lampa(&args, dir.path());
    // Frame 4 is at t = 4 / 25 s.
    let mut args = vec!["render", ml.as_str(), "--time", "0.16", "-o", "alone.png"];
    args.extend(SIZE);
    lampa(&args, dir.path());
    let seq = std::fs::read(dir.path().join("seq_4.png")).unwrap();
    let alone = std::fs::read(dir.path().join("alone.png")).unwrap();
    assert!(
        seq == alone,
        "frame 4 alone differs from frame 4 in a sequence"
    );
}

#[test]
fn a_gif_has_every_requested_frame_at_the_scene_rate() {
    let dir = tempfile::tempdir().unwrap();
    let ml = scene("moving-light.toml");
    let mut args = vec!["render", ml.as_str(), "--frames", "0..7", "-o", "anim.gif"];
    args.extend(SIZE);
    lampa(&args, dir.path());
    let file = std::fs::File::open(dir.path().join("anim.gif")).unwrap();
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options.read_info(file).unwrap();
    assert_eq!((decoder.width(), decoder.height()), (48, 36));
    let mut delays = Vec::new();
    while let Some(frame) = decoder.read_next_frame().unwrap() {
        delays.push(frame.delay);
    }
    // moving-light.toml runs at 25 fps: 4 centiseconds a frame, exactly.
    assert_eq!(delays, vec![4; 7]);
}

#[test]
fn all_frames_of_an_animation_need_a_placeholder_in_a_png_name() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args([
            "render",
            &scene("moving-light.toml"),
            "--all-frames",
            "-o",
            "frames.png",
        ])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("{frame}"), "{err}");
    assert!(
        std::fs::read_dir(dir.path()).unwrap().next().is_none(),
        "nothing is written"
    );
}
