//! Replays the fuzz seed corpus and the kept crash inputs (`tests/fuzz/corpus/<target>/`,
//! `tests/fuzz/regressions/<target>/`) through the fuzz targets' own code, without libFuzzer, so
//! that CI notices when a fixed crash comes back. See `tests/fuzz/README.md`.

use std::path::{Path, PathBuf};

fn inputs(target: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz");
    let mut files = Vec::new();
    for folder in ["corpus", "regressions"] {
        let Ok(entries) = std::fs::read_dir(root.join(folder).join(target)) else {
            continue;
        };
        for entry in entries {
            let path = entry.expect("readable folder entry").path();
            if path.is_file() {
                files.push(path);
            }
        }
    }
    files.sort();
    files
}

fn replay(target: &str, run: fn(&[u8])) {
    let files = inputs(target);
    assert!(!files.is_empty(), "no {target} inputs found");
    for path in files {
        let data = std::fs::read(&path).expect("readable input");
        // A panic names the input that caused it.
        let result = std::panic::catch_unwind(|| run(&data));
        if let Err(panic) = result {
            eprintln!("{target} input {} panicked", path.display());
            std::panic::resume_unwind(panic);
        }
    }
}

#[test]
fn scene_corpus_does_not_panic() {
    replay("scene", lampa::fuzzing::fuzz_scene);
}

#[test]
fn obj_corpus_does_not_panic() {
    replay("obj", lampa::fuzzing::fuzz_obj);
}
