//! Screenshots: the frame on screen written through the same capture path as `lampa render`
//! (atomic; PNG or EXR by extension), and beside it a scene file that `lampa render` turns into
//! the same image: the scene as loaded, with the view's camera, size, samples, mode, shading and
//! shadows written in, mesh paths made absolute, and the time in its header and in the printed
//! command.

use crate::capture;
use crate::frame::Frame;
use crate::scene::{Mode, Scene, Shading};
use crate::Error;
use glam::DVec3;
use std::path::{Path, PathBuf};
use toml_edit::{value, Array, DocumentMut, Item, Table};

/// The scene file a screenshot was taken from, as it was when it last loaded cleanly.
#[derive(Clone, Debug)]
pub struct SourceText {
    /// Its text (for a model file: the scene lampa made around it).
    pub text: String,
    /// Where relative mesh paths in it are resolved from (the scene file, or the model file).
    pub path: PathBuf,
    /// Meshes that exist only inside lampa (the built-in room's teapot), by file name: a
    /// screenshot writes them beside its scene file, which names them there.
    pub embedded: &'static [(&'static str, &'static str)],
}

fn vec3(v: DVec3) -> Item {
    value(Array::from_iter([v.x, v.y, v.z]))
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Raster => "raster",
        Mode::Hybrid => "hybrid",
        Mode::Raytrace => "raytrace",
        Mode::Auto => "auto",
    }
}

fn shading_name(s: Shading) -> &'static str {
    match s {
        Shading::Vertex => "vertex",
        Shading::Pixel => "pixel",
    }
}

/// The scene file that reproduces `scene` (the one the view rendered) at `time`: `source` with
/// what the view changes written in.
///
/// `beside` names, for each mesh of [`SourceText::embedded`], the file written beside the scene
/// file (a name relative to it).
pub fn scene_toml(
    scene: &Scene,
    source: &SourceText,
    time: f64,
    beside: &dyn Fn(&str) -> Option<String>,
) -> Result<String, Error> {
    let mut doc: DocumentMut = source.text.parse().map_err(|e| {
        Error::Usage(format!(
            "{}: the scene's text no longer parses as TOML: {e}",
            source.path.display()
        ))
    })?;
    let table = |doc: &mut DocumentMut, name: &str| -> Result<(), Error> {
        if !doc.contains_key(name) {
            doc[name] = Item::Table(Table::new());
        }
        doc[name].as_table_mut().map(|_| ()).ok_or_else(|| {
            Error::Usage(format!(
                "{}: `{name}` is not a table",
                source.path.display()
            ))
        })
    };
    table(&mut doc, "output")?;
    doc["output"]["width"] = value(i64::from(scene.output.width));
    doc["output"]["height"] = value(i64::from(scene.output.height));
    doc["output"]["samples"] = value(i64::from(scene.output.samples));
    // The whole camera, replaced: every key the view may have moved, and the fixed ones as the
    // view used them.
    let c = &scene.camera;
    let mut camera = Table::new();
    camera["eye"] = vec3(c.eye);
    camera["target"] = vec3(c.target);
    camera["up"] = vec3(c.up);
    camera["fov_y"] = value(c.fov_y);
    camera["near"] = value(c.near);
    camera["far"] = value(c.far);
    doc["camera"] = Item::Table(camera);
    table(&mut doc, "render")?;
    doc["render"]["mode"] = value(mode_name(scene.render.mode));
    doc["render"]["shading"] = value(shading_name(scene.render.shading));
    doc["render"]["shadows"] = value(scene.render.shadows);
    // Mesh paths were relative to the scene's folder; the screenshot may be elsewhere.
    let folder = source.path.parent().unwrap_or(Path::new(""));
    if let Some(objects) = doc
        .get_mut("object")
        .and_then(|o| o.as_array_of_tables_mut())
    {
        for object in objects.iter_mut() {
            let Some(mesh) = object.get("mesh").and_then(|m| m.as_str()) else {
                continue;
            };
            let joined = folder.join(mesh);
            let name = joined.file_name().map(|n| n.to_string_lossy().into_owned());
            let embedded = name.filter(|_| !joined.exists()).and_then(|n| beside(&n));
            let written = match embedded {
                Some(file) => file,
                None => std::fs::canonicalize(&joined)
                    .or_else(|_| std::path::absolute(&joined))
                    .unwrap_or(joined)
                    .to_string_lossy()
                    .into_owned(),
            };
            object["mesh"] = value(written);
        }
    }
    let header = format!(
        "# lampa view screenshot of {} at t = {time:?} s: this scene at that time is the image.\n\
         # lampa render THIS_FILE --time {time:?}\n",
        source.path.display()
    );
    Ok(format!("{header}{doc}"))
}

/// The TOML written beside screenshot `image`.
pub fn toml_path(image: &Path) -> PathBuf {
    image.with_extension("toml")
}

/// Writes `frame` to `image` and the scene that reproduces it beside it; returns the line to
/// print (the files and the command that renders the same image).
pub fn write(
    image: &Path,
    frame: &Frame,
    scene: &Scene,
    source: &SourceText,
    time: f64,
) -> Result<String, Error> {
    let toml = toml_path(image);
    let stem = image
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let needed = std::cell::RefCell::new(Vec::new());
    let beside = |name: &str| {
        let (_, text) = source.embedded.iter().find(|(n, _)| *n == name)?;
        let file = format!("{stem}.{name}");
        needed
            .borrow_mut()
            .push((toml.with_file_name(&file), *text));
        Some(file)
    };
    let text = scene_toml(scene, source, time, &beside)?;
    capture::write_image(image, frame, scene.output.encoding)?;
    for (path, mesh) in needed.into_inner() {
        capture::write_bytes(&path, mesh.as_bytes())?;
    }
    capture::write_bytes(&toml, text.as_bytes())?;
    let ext = image
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_else(|| "png".into());
    let again = image.with_extension(format!("render.{ext}"));
    Ok(format!(
        "lampa: screenshot {} (t = {time:?} s, {}x{}); the same image: lampa render {} --time \
         {time:?} -o {}",
        image.display(),
        scene.output.width,
        scene.output.height,
        toml.display(),
        again.display()
    ))
}

/// A screenshot name that is not taken yet in the current folder: `lampa-view-0001.png`, ...
pub fn next_free_name(extension: &str) -> PathBuf {
    (1u32..)
        .map(|n| PathBuf::from(format!("lampa-view-{n:04}.{extension}")))
        .find(|p| !p.exists() && !toml_path(p).exists())
        .unwrap_or_else(|| PathBuf::from(format!("lampa-view.{extension}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_screenshot_scene_parses_back_to_the_viewed_scene() {
        let dir = tempfile::tempdir().unwrap();
        let models = dir.path().join("models");
        std::fs::create_dir(&models).unwrap();
        std::fs::write(
            models.join("tri.obj"),
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        )
        .unwrap();
        let path = dir.path().join("scene.toml");
        let text = "# mine\n[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n\n\
                    [[light]]\ntype = \"point\"\nposition = [1, 2, 3]\n\n\
                    [[object]]\nmesh = \"models/tri.obj\"\n";
        std::fs::write(&path, text).unwrap();
        let mut scene = crate::scene::load_scene(&path).unwrap();
        scene.camera.eye = DVec3::new(0.1 + 0.2, 1.0 / 3.0, 4.9);
        scene.output.width = 321;
        scene.render.mode = Mode::Raytrace;
        scene.render.shadows = true;
        let source = SourceText {
            text: text.into(),
            path: path.clone(),
            embedded: &[],
        };
        let out = scene_toml(&scene, &source, 0.1 + 0.7, &|_| None).unwrap();
        assert!(out.contains("--time 0.7999999999999999"), "{out}");
        // Written elsewhere, its mesh still resolves.
        let elsewhere = tempfile::tempdir().unwrap();
        let shot = elsewhere.path().join("shot.toml");
        std::fs::write(&shot, &out).unwrap();
        let back = crate::scene::load_scene(&shot).unwrap();
        assert_eq!(
            back.camera, scene.camera,
            "camera values round-trip exactly"
        );
        assert_eq!(back.output, scene.output);
        assert_eq!(back.render, scene.render);
        assert_eq!(back.lights, scene.lights);
        assert_eq!(back.objects.len(), 1);
    }

    #[test]
    fn a_model_files_scene_is_written_whole() {
        let dir = tempfile::tempdir().unwrap();
        let obj = dir.path().join("tri.obj");
        std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        let scene = crate::scene::load_scene(&obj).unwrap();
        let source = SourceText {
            text: crate::scene::model::model_scene_text(&obj).unwrap(),
            path: obj.clone(),
            embedded: &[],
        };
        let out = scene_toml(&scene, &source, 0.0, &|_| None).unwrap();
        let shot = dir.path().join("sub");
        std::fs::create_dir(&shot).unwrap();
        std::fs::write(shot.join("s.toml"), &out).unwrap();
        let back = crate::scene::load_scene(&shot.join("s.toml")).unwrap();
        assert_eq!(back.camera, scene.camera);
        assert_eq!(back.lights, scene.lights);
    }

    #[test]
    fn the_built_in_rooms_screenshot_carries_its_teapot() {
        let dir = tempfile::tempdir().unwrap();
        // Run from a folder without the repository's assets: the teapot exists only embedded.
        let scene = crate::scene::builtin::default_scene().unwrap();
        let (text, path) = crate::scene::builtin::default_scene_text();
        let source = SourceText {
            text: text.into(),
            path: dir.path().join(path),
            embedded: crate::scene::builtin::embedded_meshes(),
        };
        let image = dir.path().join("shot.png");
        let frame = Frame::new(scene.output.width, scene.output.height);
        write(&image, &frame, &scene, &source, 0.5).unwrap();
        assert!(dir.path().join("shot.teapot.obj").exists());
        let back = crate::scene::load_scene(&dir.path().join("shot.toml")).unwrap();
        assert_eq!(back.camera, scene.camera);
        let world = crate::scene::tessellate::build_world;
        assert_eq!(world(&back).positions, world(&scene).positions);
    }
}
