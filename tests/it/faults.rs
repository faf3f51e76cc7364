//! Runtime faults through the binary: each exits 1 with a message that says what to do, writes no
//! partial file, and leaves an existing file at OUT as it was.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn lampa(args: &[&str], dir: &Path, env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_lampa"));
    cmd.args(args).current_dir(dir).env("LAMPA_VALIDATION", "1");
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("the lampa binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A folder holding only `old.png`, a good file that a failed run must not touch.
fn folder_with_old_file() -> (tempfile::TempDir, PathBuf, Vec<u8>) {
    let dir = tempfile::tempdir().unwrap();
    let old = dir.path().join("old.png");
    let bytes = b"an image from an earlier, good run".to_vec();
    std::fs::write(&old, &bytes).unwrap();
    (dir, old, bytes)
}

fn assert_untouched(dir: &Path, old: &Path, bytes: &[u8]) {
    assert_eq!(
        std::fs::read(old).unwrap(),
        bytes,
        "the existing file changed"
    );
    let names: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let old_name = old.file_name().unwrap().to_string_lossy().into_owned();
    assert_eq!(names, vec![old_name], "stray files: {names:?}");
}

fn assert_fault(out: &Output, fragments: &[&str]) {
    assert_eq!(out.status.code(), Some(1), "{}", stderr(out));
    let err = stderr(out);
    for f in fragments {
        assert!(err.contains(f), "`{f}` missing from: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn no_vulkan_loader() {
    let (dir, old, bytes) = folder_with_old_file();
    let out = lampa(
        &["render", "-o", "old.png"],
        dir.path(),
        &[("LAMPA_VULKAN_LOADER", "/nonexistent/libvulkan.so.1")],
    );
    assert_fault(&out, &["Vulkan loader", "apt-get install libvulkan1"]);
    assert_untouched(dir.path(), &old, &bytes);
}

#[test]
fn no_vulkan_device() {
    let (dir, old, bytes) = folder_with_old_file();
    // The loader finds no driver manifest at all: as on a machine without mesa-vulkan-drivers.
    let out = lampa(
        &["render", "-o", "old.png"],
        dir.path(),
        &[
            ("VK_ICD_FILENAMES", "/nonexistent.json"),
            ("VK_DRIVER_FILES", "/nonexistent.json"),
        ],
    );
    assert_fault(&out, &["no Vulkan 1.3 device", "mesa-vulkan-drivers"]);
    assert_untouched(dir.path(), &old, &bytes);
}

#[test]
fn an_unknown_device_lists_the_ones_there_are() {
    let (dir, old, bytes) = folder_with_old_file();
    let out = lampa(
        &["render", "--device", "no-such-gpu", "-o", "old.png"],
        dir.path(),
        &[],
    );
    assert_fault(&out, &["no-such-gpu", "0: "]);
    assert_untouched(dir.path(), &old, &bytes);
}

#[test]
fn out_of_device_memory_is_reported_before_allocating() {
    let (dir, old, bytes) = folder_with_old_file();
    let out = lampa(
        &[
            "render",
            "--width",
            "16384",
            "--height",
            "16384",
            "--samples",
            "8",
            "-o",
            "old.png",
        ],
        dir.path(),
        &[],
    );
    assert_fault(&out, &["not enough device memory", "MiB", "--samples"]);
    assert_untouched(dir.path(), &old, &bytes);
}

#[test]
fn a_fence_time_out_is_an_error_not_a_hang() {
    let (dir, old, bytes) = folder_with_old_file();
    // A zero time-out: the first wait on unfinished work times out.
    let out = lampa(
        &[
            "render", "--width", "640", "--height", "480", "-o", "old.png",
        ],
        dir.path(),
        &[("LAMPA_FENCE_TIMEOUT_MS", "0")],
    );
    assert_fault(&out, &["fence time-out", "LAMPA_FENCE_TIMEOUT_MS"]);
    // Teardown after the time-out waited for the GPU before freeing: no validation message.
    assert!(!stderr(&out).contains("validation"), "{}", stderr(&out));
    assert_untouched(dir.path(), &old, &bytes);
}

#[test]
fn a_missing_output_folder_fails_before_rendering() {
    let (dir, old, bytes) = folder_with_old_file();
    let out = lampa(&["render", "-o", "no/such/folder/out.png"], dir.path(), &[]);
    assert_fault(&out, &["no/such/folder", "does not exist"]);
    assert_untouched(dir.path(), &old, &bytes);
}

#[test]
fn an_output_through_a_file_fails() {
    let (dir, old, bytes) = folder_with_old_file();
    let out = lampa(&["render", "-o", "old.png/out.png"], dir.path(), &[]);
    assert_fault(&out, &["old.png", "not a folder"]);
    assert_untouched(dir.path(), &old, &bytes);
}

/// A real full disk: a 64 KiB tmpfs, too small for the frame. Needs root (CI runs as root).
#[test]
fn a_full_disk_leaves_no_partial_file_and_the_old_file_intact() {
    let dir = tempfile::tempdir().unwrap();
    let mount = dir.path().join("tiny");
    std::fs::create_dir(&mount).unwrap();
    let status = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=64k", "tmpfs"])
        .arg(&mount)
        .status()
        .expect("mount runs");
    assert!(status.success(), "mounting a tmpfs needs root, as CI has");
    struct Unmount(PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(&self.0).status();
        }
    }
    let _unmount = Unmount(mount.clone());
    let old = mount.join("frame.png");
    let bytes = b"an image from an earlier, good run".to_vec();
    std::fs::write(&old, &bytes).unwrap();
    // A noisy-enough 512x512 PNG is well over 64 KiB.
    let out = lampa(
        &[
            "render",
            "--width",
            "512",
            "--height",
            "512",
            "-o",
            "tiny/frame.png",
        ],
        dir.path(),
        &[],
    );
    assert_fault(&out, &["disk is full", "frame.png"]);
    assert_untouched(&mount, &old, &bytes);
}
