//! Hot reload: a `notify` watch on the scene file, its OBJ files and the MTL files beside them.
//! Folders are watched rather than files, because editors save by writing a new file and renaming
//! it over the old one, which ends a watch on the file itself.

use crate::scene::{Geometry, Scene};
use notify::{RecommendedWatcher, RecursiveMode, Watcher as _};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// How long the files must be quiet before a reload: an editor's save is several events (write,
/// rename, attributes), and a reload in the middle would read a half-written file.
pub const SETTLE: Duration = Duration::from_millis(150);

/// The files a scene is made of: the scene file itself (or the model file) and each mesh.
pub fn scene_files(source: &Path, scene: &Scene) -> BTreeSet<PathBuf> {
    let mut files = BTreeSet::new();
    files.insert(absolute(source));
    for o in &scene.objects {
        if let Geometry::Mesh { path, .. } = &o.geometry {
            files.insert(absolute(path));
        }
    }
    files
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

/// Whether a change to `changed` can change the scene made of `files`: one of them, or an MTL
/// file in one of their folders (an OBJ names its MTL libraries relative to itself).
pub fn is_relevant(changed: &Path, files: &BTreeSet<PathBuf>) -> bool {
    let changed = absolute(changed);
    if files.contains(&changed) {
        return true;
    }
    let mtl = changed
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mtl"));
    mtl && files.iter().any(|f| f.parent() == changed.parent())
}

/// The watch and what it has seen since the last reload.
pub struct Watch {
    watcher: RecommendedWatcher,
    events: mpsc::Receiver<notify::Result<notify::Event>>,
    folders: BTreeSet<PathBuf>,
    files: BTreeSet<PathBuf>,
    changed_at: Option<Instant>,
}

impl Watch {
    /// Watches the folders of `files`.
    pub fn new(files: BTreeSet<PathBuf>) -> notify::Result<Watch> {
        let (tx, events) = mpsc::channel();
        let watcher = notify::recommended_watcher(move |e| {
            // The receiver goes with the view; a send after that has no one to tell.
            let _ = tx.send(e);
        })?;
        let mut watch = Watch {
            watcher,
            events,
            folders: BTreeSet::new(),
            files: BTreeSet::new(),
            changed_at: None,
        };
        watch.follow(files)?;
        Ok(watch)
    }

    /// Follows a new set of files (a reload may add or drop meshes).
    pub fn follow(&mut self, files: BTreeSet<PathBuf>) -> notify::Result<()> {
        let folders: BTreeSet<PathBuf> = files
            .iter()
            .filter_map(|f| f.parent().map(Path::to_path_buf))
            .collect();
        for gone in self.folders.difference(&folders) {
            let _ = self.watcher.unwatch(gone);
        }
        for new in folders.difference(&self.folders) {
            self.watcher.watch(new, RecursiveMode::NonRecursive)?;
        }
        self.folders = folders;
        self.files = files;
        Ok(())
    }

    /// Whether the scene should be reloaded now: something relevant changed, and nothing has
    /// since for [`SETTLE`].
    pub fn due(&mut self) -> bool {
        while let Ok(event) = self.events.try_recv() {
            let Ok(event) = event else { continue };
            if matches!(event.kind, notify::EventKind::Access(_)) {
                continue;
            }
            if event.paths.iter().any(|p| is_relevant(p, &self.files)) {
                self.changed_at = Some(Instant::now());
            }
        }
        match self.changed_at {
            Some(t) if t.elapsed() >= SETTLE => {
                self.changed_at = None;
                true
            }
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scene_its_meshes_and_their_mtl_files_are_relevant() {
        let files: BTreeSet<PathBuf> = ["/s/room.toml", "/s/models/pot.obj"]
            .into_iter()
            .map(PathBuf::from)
            .collect();
        assert!(is_relevant(Path::new("/s/room.toml"), &files));
        assert!(is_relevant(Path::new("/s/models/pot.obj"), &files));
        assert!(is_relevant(Path::new("/s/models/pot.mtl"), &files));
        assert!(is_relevant(Path::new("/s/other.MTL"), &files));
        assert!(!is_relevant(Path::new("/s/notes.txt"), &files));
        assert!(!is_relevant(Path::new("/elsewhere/pot.mtl"), &files));
    }

    #[test]
    fn an_edit_is_seen_once_it_settles() {
        let dir = tempfile::tempdir().unwrap();
        let scene = dir.path().join("s.toml");
        std::fs::write(&scene, "a").unwrap();
        let files = [absolute(&scene)].into_iter().collect();
        let mut watch = Watch::new(files).unwrap();
        assert!(!watch.due());
        std::fs::write(dir.path().join("unrelated.txt"), "x").unwrap();
        std::fs::write(&scene, "b").unwrap();
        let start = Instant::now();
        while !watch.due() {
            assert!(start.elapsed() < Duration::from_secs(10), "no event seen");
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(start.elapsed() >= SETTLE);
        assert!(!watch.due(), "one edit, one reload");
    }
}
