//! Wavefront OBJ and MTL files, read through `tobj`, turned into a [`TriangleMesh`] and lampa
//! [`Material`]s.
//!
//! # How the work is split with `tobj`
//!
//! `tobj` reports neither line numbers nor smoothing groups, swallows some MTL errors, resolves an
//! unknown `usemtl` to no material silently, turns an `l` with three points into a triangle, and
//! panics on an MTL colour with fewer than three numbers (and, in debug builds, on a negative
//! texture index that reaches before the first `vt`). So every line first goes through a light
//! scan here, which
//!
//! - checks its syntax and values and reports the first fault with its file and line (a face may
//!   only refer to vertices defined above it, as relative indices assume anyway),
//! - records each face's line, smoothing group (`s N`; `s off` and `s 0` are flat; before any `s`
//!   line a face is flat, as the OBJ specification says) and which of its corners carry a `vn`,
//! - writes a canonical copy for `tobj` that holds only what it needs and parses without surprises:
//!   vertex colours and `w` are folded into plain `v x y z`, face references become absolute
//!   `v` or `v//vn` (texture coordinates are not used by lampa and are dropped), `l`, `p`, `o`,
//!   `g` and unknown statements become comments, and `mtllib` names a library the scan has
//!   already read (each library once).
//!
//! `tobj` then parses the canonical text (numbers, grouping, `usemtl` and the MTL values), and its
//! triangles are matched to the scan's faces by order: both walk the faces in file order and fan
//! each polygon the same way, and the counts are checked to agree.
//!
//! # Normals
//!
//! A corner's `vn` is used, normalised. A corner without one gets the sum of the area vectors of
//! all faces of its smoothing group that share its position: each face (the whole polygon, however
//! it was fanned into triangles) counts once, with its area as the weight. Vertices are matched by
//! exact coordinates, so an exporter's seam duplicates still smooth together. A flat face, or a sum
//! or `vn` of zero length, gives the triangle's own normal. Zero-area triangles are dropped: they
//! cover nothing and have no normal, so they can never introduce a NaN.
//!
//! All work is linear in the size of the text, so a small file cannot ask for a large allocation.
//!
//! # Materials
//!
//! `Ka Kd Ks Ns Ke` set ambient, diffuse, specular, shininess and emission; keys a material lacks
//! keep OpenGL's defaults. `Ni` is a refractive index only where the material is traced, so the
//! `Ni 1.45` that exporters write on every plain material does not turn it into a mirror:
//!
//! - `illum` 3 or 5 (reflection, ray traced): a Fresnel mirror with `ior = Ni`, or, without `Ni`, a
//!   constant mirror with `reflectance = Ks` (MTL's illum 3 reflects by `Ks`; then at most 1).
//! - `illum` 4, 6 or 7, or `d < 1`: transparent, `ior = Ni` (1 when absent: MTL's default, light
//!   passes unbent), transmittance `1 - d` when `d < 1` (else 1). This wins over illum 3 and 5: a
//!   transparent material reflects by Fresnel's `F` already.
//! - `Ni` of 0 or less is an error on a reflecting or transparent material (exporters write
//!   `Ni 0` on plain ones, where it is ignored).
//! - other `illum` values (0 to 10) only shade with the light model.
//!
//! Texture maps, `Tf`, `Tr` and other keys are ignored.

use crate::scene::mesh::TriangleMesh;
use crate::scene::types::Material;
use glam::DVec3;
use std::cell::RefCell;
use std::collections::{HashMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};

/// A loaded OBJ: its mesh, and the materials of its MTL libraries in the order they were defined.
/// `mesh.materials[t]` indexes `materials`; `None` where a face has no MTL material.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjMesh {
    pub mesh: TriangleMesh,
    pub materials: Vec<Material>,
}

/// What went wrong, where: the OBJ or MTL file at fault and, where one line is to blame, its
/// 1-based number.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObjError {
    pub file: PathBuf,
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for ObjError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{line}: {}", self.file.display(), self.message),
            None => write!(f, "{}: {}", self.file.display(), self.message),
        }
    }
}

impl std::error::Error for ObjError {}

impl ObjError {
    fn new(file: &Path, line: Option<usize>, message: impl Into<String>) -> Self {
        ObjError {
            file: file.to_path_buf(),
            line,
            message: message.into(),
        }
    }
}

/// Reads an OBJ file and the MTL libraries it names (relative to the OBJ's folder).
pub fn load(path: &Path) -> Result<ObjMesh, ObjError> {
    let text = read_text(path)
        .map_err(|e| ObjError::new(path, None, format!("cannot read the OBJ file: {e}")))?;
    load_with(&text, path, &read_text)
}

/// Parses OBJ text held in memory. `name` stands for its file in errors and locates its MTL
/// libraries: `mtl` is asked for each `mtllib` path resolved against `name`'s folder, as [`load`]
/// would open it, and returns its text or `None` where there is no such library.
pub fn load_from_str(
    obj_text: &str,
    name: &Path,
    mtl: &dyn Fn(&Path) -> Option<String>,
) -> Result<ObjMesh, ObjError> {
    load_with(obj_text, name, &|path| {
        mtl(path).ok_or_else(|| "no such file".to_string())
    })
}

/// Non-UTF-8 bytes (a Latin-1 comment, say) are replaced rather than refused: they can only be in
/// names and comments, which do not need to survive exactly.
fn read_text(path: &Path) -> Result<String, String> {
    crate::scene::read_capped(path, crate::scene::MAX_MESH_FILE_BYTES)
        .map(|bytes| String::from_utf8_lossy(&bytes).into_owned())
        .map_err(|e| e.to_string())
}

type TextSource<'a> = dyn Fn(&Path) -> Result<String, String> + 'a;

fn load_with(text: &str, name: &Path, mtl: &TextSource<'_>) -> Result<ObjMesh, ObjError> {
    // A byte-order mark would otherwise hide the first line's keyword.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let scan = scan_obj(text, name, mtl)?;
    if scan.faces.is_empty() {
        return Err(ObjError::new(name, None, "the mesh has no faces"));
    }

    let (models, materials) = parse_with_tobj(&scan, name)?;
    // The canonical text has served its purpose: free it before the triangle lists grow.
    let scan = Scan {
        canonical: String::new(),
        ..scan
    };
    let materials = map_materials(&scan.libraries, &materials, name)?;
    let triangles = match_triangles(&scan, &models, materials.len(), name)?;
    drop(scan);
    let mesh = build_mesh(&triangles, &models, name)?;
    Ok(ObjMesh { mesh, materials })
}

// ---------------------------------------------------------------------------------------------
// The scan

/// One `f` line.
struct Face {
    line: usize,
    /// Smoothing group; 0 is flat.
    group: u64,
    /// Index of its first corner in `Scan::corner_has_normal`.
    first_corner: usize,
    corners: usize,
}

/// One MTL library, read and checked.
struct Library {
    path: PathBuf,
    /// The canonical text `tobj` parses.
    text: String,
    /// Per `newmtl`, in order.
    materials: Vec<MaterialLines>,
}

/// Where a material's keys were, for errors about how they combine.
struct MaterialLines {
    name: String,
    newmtl: usize,
    ni: Option<usize>,
}

struct Scan {
    canonical: String,
    faces: Vec<Face>,
    corner_has_normal: Vec<bool>,
    libraries: Vec<Library>,
}

/// Counts of each kind of vertex data defined so far: face references may only point back.
#[derive(Default)]
struct Counts {
    v: usize,
    vt: usize,
    vn: usize,
}

fn scan_obj(text: &str, name: &Path, mtl: &TextSource<'_>) -> Result<Scan, ObjError> {
    let mut scan = Scan {
        canonical: String::with_capacity(text.len()),
        faces: Vec::new(),
        corner_has_normal: Vec::new(),
        libraries: Vec::new(),
    };
    let mut counts = Counts::default();
    let mut group = 0;
    let mut known_materials: HashSet<String> = HashSet::new();
    let mut unknown_usemtl: Option<(usize, String)> = None;
    let folder = name.parent().unwrap_or(Path::new(""));

    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let err = |message: String| ObjError::new(name, Some(line), message);
        let trimmed = raw.trim();
        let mut words = trimmed.split_whitespace();
        let keyword = words.next().unwrap_or("");
        let rest = trimmed[keyword.len()..].trim();
        let args: Vec<&str> = words.collect();
        let out = &mut scan.canonical;

        match keyword {
            "v" => {
                let xyz = numbers(&args, keyword).map_err(err)?;
                let position = match xyz[..] {
                    [x, y, z] | [x, y, z, _, _, _] => [x, y, z],
                    [x, y, z, w] => {
                        if w == 0.0 {
                            return Err(err("`v` with a weight w of 0".into()));
                        }
                        [x / w, y / w, z / w]
                    }
                    _ => {
                        return Err(err(format!(
                            "`v` takes x y z, x y z w or x y z r g b, not {} numbers",
                            xyz.len()
                        )))
                    }
                };
                single_precision(&position, "position").map_err(err)?;
                counts.v += 1;
                out.push_str(&format!(
                    "v {} {} {}\n",
                    position[0], position[1], position[2]
                ));
            }
            "vn" => {
                let n = numbers(&args, keyword).map_err(err)?;
                if n.len() != 3 {
                    return Err(err(format!("`vn` takes 3 numbers, not {}", n.len())));
                }
                single_precision(&n, "normal").map_err(err)?;
                counts.vn += 1;
                out.push_str(trimmed);
                out.push('\n');
            }
            "vt" => {
                let uvw = numbers(&args, keyword).map_err(err)?;
                if !(1..=3).contains(&uvw.len()) {
                    return Err(err(format!("`vt` takes 1 to 3 numbers, not {}", uvw.len())));
                }
                counts.vt += 1;
                out.push_str("#\n");
            }
            "f" => {
                if args.len() < 3 {
                    return Err(err(format!(
                        "a face needs at least 3 vertices, this one has {}",
                        args.len()
                    )));
                }
                out.push('f');
                let first_corner = scan.corner_has_normal.len();
                for reference in &args {
                    let (v, vn) = face_reference(reference, &counts).map_err(err)?;
                    match vn {
                        Some(vn) => out.push_str(&format!(" {}//{}", v + 1, vn + 1)),
                        None => out.push_str(&format!(" {}", v + 1)),
                    }
                    scan.corner_has_normal.push(vn.is_some());
                }
                out.push('\n');
                scan.faces.push(Face {
                    line,
                    group,
                    first_corner,
                    corners: args.len(),
                });
            }
            "s" => {
                group = match args[..] {
                    ["off"] => 0,
                    [n] => n.parse().map_err(|_| {
                        err(format!("`s` takes a group number or `off`, not `{n}`"))
                    })?,
                    _ => return Err(err("`s` takes one group number or `off`".into())),
                };
                out.push_str("#\n");
            }
            "mtllib" => {
                if rest.is_empty() {
                    return Err(err("`mtllib` needs a file name".into()));
                }
                // One name with spaces, or (as the OBJ specification allows) several names.
                let whole = folder.join(rest);
                // A library named again adds nothing, and reading it again for every mention
                // would let a short OBJ multiply a long MTL.
                if scan.libraries.iter().any(|l| l.path == whole) {
                    out.push_str("#\n");
                    continue;
                }
                let paths: Vec<PathBuf> = match mtl(&whole) {
                    Ok(mtl_text) => {
                        let library = scan_mtl(&mtl_text, &whole)?;
                        push_library(&mut scan.libraries, library, &mut known_materials, out);
                        Vec::new()
                    }
                    Err(_) if args.len() > 1 => args.iter().map(|a| folder.join(a)).collect(),
                    Err(e) => {
                        return Err(err(format!(
                            "cannot read the MTL file {}: {e}",
                            whole.display()
                        )))
                    }
                };
                for path in paths {
                    if scan.libraries.iter().any(|l| l.path == path) {
                        continue;
                    }
                    let mtl_text = mtl(&path).map_err(|e| {
                        err(format!("cannot read the MTL file {}: {e}", path.display()))
                    })?;
                    let library = scan_mtl(&mtl_text, &path)?;
                    push_library(&mut scan.libraries, library, &mut known_materials, out);
                }
            }
            "usemtl" => {
                if rest.is_empty() {
                    return Err(err("`usemtl` needs a material name".into()));
                }
                if !known_materials.contains(rest) && unknown_usemtl.is_none() {
                    unknown_usemtl = Some((line, rest.to_string()));
                }
                out.push_str("usemtl ");
                out.push_str(rest);
                out.push('\n');
            }
            // Comments, blank lines, polylines, points, free-form geometry and the rest of the
            // format that lampa does not draw. Object and group names go too: lampa does not use
            // them, and `tobj` copies the current name into every model it splits off at a
            // `usemtl`, which a long name and many switches would make quadratic.
            _ => out.push_str("#\n"),
        }
    }

    // A `usemtl` in a file without any `mtllib` is a leftover of the exporter, harmless; with
    // libraries present, an unknown name is almost always a typo.
    if let Some((line, material)) = unknown_usemtl {
        if !scan.libraries.is_empty() {
            return Err(ObjError::new(
                name,
                Some(line),
                format!(
                    "`usemtl {material}`: no material of that name in the MTL files loaded before \
                     this line"
                ),
            ));
        }
    }
    Ok(scan)
}

fn push_library(
    libraries: &mut Vec<Library>,
    library: Library,
    known: &mut HashSet<String>,
    out: &mut String,
) {
    for m in &library.materials {
        known.insert(m.name.clone());
    }
    // `tobj` hands this name back to the library loader, which looks the library up by it.
    out.push_str(&format!("mtllib {}\n", libraries.len()));
    libraries.push(library);
}

fn numbers(args: &[&str], keyword: &str) -> Result<Vec<f64>, String> {
    args.iter()
        .map(|a| match a.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            Ok(_) => Err(format!("`{keyword}`: `{a}` is not a finite number")),
            Err(_) => Err(format!("`{keyword}`: `{a}` is not a number")),
        })
        .collect()
}

/// `tobj` keeps single precision; a coordinate beyond it would come back infinite.
fn single_precision(values: &[f64], what: &str) -> Result<(), String> {
    match values.iter().find(|x| !(**x as f32).is_finite()) {
        Some(x) => Err(format!(
            "{what} coordinate {x:e} is beyond single precision (about 3.4e38)"
        )),
        None => Ok(()),
    }
}

/// One `v`, `v/vt`, `v//vn` or `v/vt/vn`, resolved to 0-based absolute indices (negative ones
/// count back from the latest vertex); the texture coordinate is checked and dropped.
fn face_reference(reference: &str, counts: &Counts) -> Result<(usize, Option<usize>), String> {
    let parts: Vec<&str> = reference.split('/').collect();
    if parts.len() > 3 || parts[0].is_empty() {
        return Err(format!(
            "`{reference}` is not a face vertex (v, v/vt, v//vn or v/vt/vn)"
        ));
    }
    let resolve = |text: &str, count: usize, what: &str| -> Result<Option<usize>, String> {
        if text.is_empty() {
            return Ok(None);
        }
        let index: i64 = text
            .parse()
            .map_err(|_| format!("`{reference}`: `{text}` is not a {what} index"))?;
        let resolved = if index > 0 {
            Some(index - 1)
        } else if index < 0 {
            index.checked_add(count as i64)
        } else {
            None
        };
        match resolved {
            Some(i) if i >= 0 && (i as u64) < count as u64 => Ok(Some(i as usize)),
            _ => Err(format!(
                "`{reference}`: {what} index {index} is out of range ({count} defined before this \
                 line)"
            )),
        }
    };
    let v = resolve(parts[0], counts.v, "vertex")?.unwrap_or(0);
    resolve(parts.get(1).copied().unwrap_or(""), counts.vt, "texture")?;
    let vn = resolve(parts.get(2).copied().unwrap_or(""), counts.vn, "normal")?;
    Ok((v, vn))
}

/// Checks an MTL library and writes the canonical copy `tobj` parses: only the keys lampa maps,
/// with a one-number colour widened to three (MTL's `Kd r` means grey).
fn scan_mtl(text: &str, path: &Path) -> Result<Library, ObjError> {
    let mut library = Library {
        path: path.to_path_buf(),
        text: String::with_capacity(text.len()),
        materials: Vec::new(),
    };
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let err = |message: String| ObjError::new(path, Some(line), message);
        let trimmed = raw.trim();
        let mut words = trimmed.split_whitespace();
        let keyword = words.next().unwrap_or("");
        let rest = trimmed[keyword.len()..].trim();
        let args: Vec<&str> = words.collect();
        let out = &mut library.text;

        let is_key = matches!(
            keyword,
            "Ka" | "Kd" | "Ks" | "Ke" | "Ns" | "Ni" | "d" | "illum"
        );
        if is_key && library.materials.is_empty() {
            return Err(err(format!("`{keyword}` before any `newmtl`")));
        }
        match keyword {
            "newmtl" => {
                if rest.is_empty() {
                    return Err(err("`newmtl` needs a material name".into()));
                }
                library.materials.push(MaterialLines {
                    name: rest.to_string(),
                    newmtl: line,
                    ni: None,
                });
                out.push_str("newmtl ");
                out.push_str(rest);
                out.push('\n');
            }
            "Ka" | "Kd" | "Ks" | "Ke" => {
                if matches!(args.first(), Some(&"spectral") | Some(&"xyz")) {
                    return Err(err(format!(
                        "`{keyword} {}` colours are not supported: give r g b",
                        args[0]
                    )));
                }
                let rgb = numbers(&args, keyword).map_err(err)?;
                let rgb = match rgb[..] {
                    [grey] => [grey; 3],
                    [r, g, b] => [r, g, b],
                    _ => {
                        return Err(err(format!(
                            "`{keyword}` takes r g b (or one grey value), not {} numbers",
                            rgb.len()
                        )))
                    }
                };
                if rgb.iter().any(|c| *c < 0.0) {
                    return Err(err(format!("`{keyword}`: colours must not be negative")));
                }
                single_precision(&rgb, "colour").map_err(err)?;
                out.push_str(&format!("{keyword} {} {} {}\n", rgb[0], rgb[1], rgb[2]));
            }
            "Ns" | "Ni" | "d" => {
                if args.first() == Some(&"-halo") {
                    return Err(err("`d -halo` is not supported".into()));
                }
                let value = match numbers(&args, keyword).map_err(err)?[..] {
                    [x] => x,
                    _ => return Err(err(format!("`{keyword}` takes one number"))),
                };
                let range = match keyword {
                    "Ns" => 0.0..=10000.0,
                    "d" => 0.0..=1.0,
                    _ => f64::MIN..=f64::MAX,
                };
                if !range.contains(&value) {
                    return Err(err(format!(
                        "`{keyword} {value}` is out of range ({} to {})",
                        range.start(),
                        range.end()
                    )));
                }
                single_precision(&[value], keyword).map_err(err)?;
                if keyword == "Ni" {
                    if let Some(m) = library.materials.last_mut() {
                        m.ni = Some(line);
                    }
                }
                out.push_str(&format!("{keyword} {value}\n"));
            }
            "illum" => {
                let model = match args[..] {
                    [n] => n.parse::<u8>().ok().filter(|n| *n <= 10),
                    _ => None,
                };
                match model {
                    Some(n) => out.push_str(&format!("illum {n}\n")),
                    None => return Err(err("`illum` takes one whole number, 0 to 10".into())),
                }
            }
            // Comments, texture maps and keys lampa does not map.
            _ => out.push_str("#\n"),
        }
    }
    Ok(library)
}

// ---------------------------------------------------------------------------------------------
// tobj

fn parse_with_tobj(
    scan: &Scan,
    name: &Path,
) -> Result<(Vec<tobj::Model>, Vec<tobj::Material>), ObjError> {
    // The update fills the fields behind tobj's optional `merging` and `reordering` features,
    // which another crate in the build may switch on.
    #[allow(clippy::needless_update)]
    let options = tobj::LoadOptions {
        single_index: false,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    // `tobj` keeps an MTL error to itself when another library loaded; catch it on the way.
    let mtl_error: RefCell<Option<ObjError>> = RefCell::new(None);
    let result = tobj::load_obj_buf(&mut scan.canonical.as_bytes(), &options, |p| {
        let library = p
            .to_str()
            .and_then(|k| k.parse::<usize>().ok())
            .and_then(|k| scan.libraries.get(k));
        let Some(library) = library else {
            return Err(tobj::LoadError::OpenFileFailed);
        };
        let result = tobj::load_mtl_buf(&mut library.text.as_bytes());
        if let Err(e) = &result {
            mtl_error
                .borrow_mut()
                .get_or_insert_with(|| ObjError::new(&library.path, None, e.to_string()));
        }
        result
    });
    if let Some(e) = mtl_error.into_inner() {
        return Err(e);
    }
    let (models, materials) = result.map_err(|e| ObjError::new(name, None, e.to_string()))?;
    let materials = materials.map_err(|e| ObjError::new(name, None, e.to_string()))?;
    Ok((models, materials))
}

fn map_materials(
    libraries: &[Library],
    materials: &[tobj::Material],
    name: &Path,
) -> Result<Vec<Material>, ObjError> {
    let lines: Vec<(&Library, &MaterialLines)> = libraries
        .iter()
        .flat_map(|l| l.materials.iter().map(move |m| (l, m)))
        .collect();
    if lines.len() != materials.len() {
        return Err(ObjError::new(
            name,
            None,
            format!(
                "the MTL reader found {} materials where {} were expected",
                materials.len(),
                lines.len()
            ),
        ));
    }
    materials
        .iter()
        .zip(lines)
        .map(|(m, (library, lines))| map_material(m, lines, &library.path))
        .collect()
}

/// Generic over `tobj`'s float type, which its `use_f64` feature widens to `f64`.
fn rgb<F: Copy + Into<f64>>(c: [F; 3]) -> DVec3 {
    DVec3::new(c[0].into(), c[1].into(), c[2].into())
}

/// One of `tobj`'s floats as `f64`, whichever width its `use_f64` feature picked.
fn wide<F: Into<f64>>(x: F) -> f64 {
    x.into()
}

fn map_material(
    m: &tobj::Material,
    lines: &MaterialLines,
    path: &Path,
) -> Result<Material, ObjError> {
    let mut out = Material::opengl_default(&m.name);
    if let Some(c) = m.ambient {
        out.ambient = rgb(c);
    }
    if let Some(c) = m.diffuse {
        out.diffuse = rgb(c);
    }
    if let Some(c) = m.specular {
        out.specular = rgb(c);
    }
    if let Some(c) = m.emissive {
        out.emission = rgb(c);
    }
    if let Some(s) = m.shininess {
        out.shininess = wide(s);
    }

    let dissolve = m.dissolve.map_or(1.0, wide);
    let illum = m.illumination_model;
    let transparent = matches!(illum, Some(4 | 6 | 7)) || dissolve < 1.0;
    let mirror = matches!(illum, Some(3 | 5));
    let ior = match m.optical_density.map(wide) {
        Some(n) if n <= 0.0 && (transparent || mirror) => {
            return Err(ObjError::new(
                path,
                lines.ni.or(Some(lines.newmtl)),
                format!(
                    "material `{}`: `Ni {n}` is not a refractive index (it must be above 0 for \
                     a reflecting or transparent material)",
                    m.name
                ),
            ))
        }
        n => n,
    };
    if transparent {
        out.transparent = true;
        out.ior = Some(DVec3::splat(ior.unwrap_or(1.0)));
        if dissolve < 1.0 {
            out.transmittance = DVec3::splat(1.0 - dissolve);
        }
    } else if mirror {
        match ior {
            Some(n) => out.ior = Some(DVec3::splat(n)),
            None if out.specular.max_element() > 1.0 => {
                return Err(ObjError::new(
                    path,
                    Some(lines.newmtl),
                    format!(
                        "material `{}`: illum {} without Ni reflects by Ks, which must then be at \
                         most 1, not {}",
                        m.name,
                        illum.unwrap_or(3),
                        out.specular
                    ),
                ))
            }
            None => out.reflectance = Some(out.specular),
        }
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Assembly

/// One triangle, before normals: the face it came from and what `tobj` read for its corners.
struct Triangle {
    /// Index of its face in `Scan::faces`.
    face: usize,
    line: usize,
    group: u64,
    /// Its `tobj` model, and its corners' position and normal indices there (`NO_NORMAL` for a
    /// corner without one): indices rather than values keep the list at 64 bytes a triangle
    /// rather than 200 (issue 15: a 248 MB OBJ asked for one 6.7 GB allocation here).
    model: u32,
    position_index: [u32; 3],
    normal_index: [u32; 3],
    material: Option<u32>,
}

const NO_NORMAL: u32 = u32::MAX;

impl Triangle {
    /// Its corners' positions; `match_triangles` checked every index and value.
    fn positions(&self, models: &[tobj::Model]) -> [DVec3; 3] {
        let mesh = models.get(self.model as usize).map(|m| &m.mesh);
        self.position_index.map(|i| {
            mesh.and_then(|m| vector(&m.positions, i as usize))
                .unwrap_or(DVec3::ZERO)
        })
    }

    /// Its corners' normals as the file gives them.
    fn normals(&self, models: &[tobj::Model]) -> [Option<DVec3>; 3] {
        let mesh = models.get(self.model as usize).map(|m| &m.mesh);
        self.normal_index.map(|i| {
            (i != NO_NORMAL)
                .then(|| mesh.and_then(|m| vector(&m.normals, i as usize)))
                .flatten()
        })
    }
}

/// Pairs `tobj`'s triangles, model by model in file order, with the scan's faces fanned the way
/// `tobj` fans them: (0, 1, 2), (0, 2, 3), ...
fn match_triangles(
    scan: &Scan,
    models: &[tobj::Model],
    material_count: usize,
    name: &Path,
) -> Result<Vec<Triangle>, ObjError> {
    let mismatch = || {
        ObjError::new(
            name,
            None,
            "the OBJ reader's triangles do not match the faces of the file",
        )
    };
    let fans =
        scan.faces.iter().enumerate().flat_map(|(index, face)| {
            (1..face.corners - 1).map(move |i| (index, face, [0, i, i + 1]))
        });
    let corners = models.iter().enumerate().flat_map(|(m, model)| {
        let mesh = &model.mesh;
        mesh.indices
            .chunks(3)
            .enumerate()
            .map(move |(t, chunk)| (m, mesh, t, chunk))
    });

    // Sized exactly up front: growing by doubling asked for twice the list at once (issue 15).
    let count: usize = models.iter().map(|m| m.mesh.indices.len() / 3).sum();
    let mut triangles = Vec::with_capacity(count);
    let mut fans = fans.fuse();
    for (model, mesh, t, chunk) in corners {
        let (face_index, face, fan) = fans.next().ok_or_else(mismatch)?;
        let mut position_index = [0; 3];
        let mut normal_index = [NO_NORMAL; 3];
        for k in 0..3 {
            let index = chunk.get(k).copied().ok_or_else(mismatch)?;
            let position = vector(&mesh.positions, index as usize).ok_or_else(mismatch)?;
            if !position.is_finite() {
                return Err(ObjError::new(
                    name,
                    Some(face.line),
                    "a vertex of this face has coordinates too large to represent",
                ));
            }
            position_index[k] = index;
            let has_normal = scan
                .corner_has_normal
                .get(face.first_corner + fan[k])
                .copied()
                .unwrap_or(false);
            if has_normal {
                let index = mesh
                    .normal_indices
                    .get(3 * t + k)
                    .copied()
                    .filter(|&i| i != NO_NORMAL && vector(&mesh.normals, i as usize).is_some())
                    .ok_or_else(mismatch)?;
                normal_index[k] = index;
            }
        }
        let material = match mesh.material_id {
            Some(m) if m < material_count => Some(m as u32),
            Some(_) => return Err(mismatch()),
            None => None,
        };
        triangles.push(Triangle {
            face: face_index,
            line: face.line,
            group: face.group,
            model: u32::try_from(model).map_err(|_| mismatch())?,
            position_index,
            normal_index,
            material,
        });
    }
    if fans.next().is_some() {
        return Err(mismatch());
    }
    Ok(triangles)
}

fn vector<F: Copy + Into<f64>>(values: &[F], index: usize) -> Option<DVec3> {
    let start = index.checked_mul(3)?;
    let xyz = values.get(start..start.checked_add(3)?)?;
    Some(DVec3::new(xyz[0].into(), xyz[1].into(), xyz[2].into()))
}

/// Exact coordinates as a hash key; `+ 0.0` makes -0 and +0 the same point.
fn key(p: DVec3) -> [u64; 3] {
    (p + DVec3::ZERO).to_array().map(f64::to_bits)
}

fn build_mesh(
    triangles: &[Triangle],
    models: &[tobj::Model],
    name: &Path,
) -> Result<TriangleMesh, ObjError> {
    // Twice the area, along the counter-clockwise normal; None for a zero-area triangle.
    let faces: Vec<Option<(DVec3, DVec3)>> = triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.positions(models);
            let cross = (b - a).cross(c - a);
            cross.try_normalize().map(|unit| (cross, unit))
        })
        .collect();

    // Each face adds its whole area vector (the sum over its fan) once to each of its corners, so
    // the weights do not depend on how a polygon was split into triangles.
    let mut smooth: HashMap<([u64; 3], u64), DVec3> = HashMap::new();
    let mut start = 0;
    while start < triangles.len() {
        let face = triangles[start].face;
        let end = start
            + triangles[start..]
                .iter()
                .take_while(|t| t.face == face)
                .count();
        let run = &triangles[start..end];
        start = end;
        let group = run[0].group;
        if group == 0 {
            continue;
        }
        let area: DVec3 = faces[start - run.len()..start]
            .iter()
            .flatten()
            .map(|(cross, _)| *cross)
            .sum();
        let mut corners: Vec<[u64; 3]> = run
            .iter()
            .flat_map(|t| t.positions(models).map(key))
            .collect();
        corners.sort_unstable();
        corners.dedup();
        for corner in corners {
            *smooth.entry((corner, group)).or_insert(DVec3::ZERO) += area;
        }
    }

    let mut mesh = TriangleMesh::default();
    let mut vertices: HashMap<([u64; 3], [u64; 3]), u32> = HashMap::new();
    for (t, face) in triangles.iter().zip(&faces) {
        let Some((_, face_normal)) = face else {
            continue;
        };
        let mut triangle = [0; 3];
        for ((index, p), given) in triangle
            .iter_mut()
            .zip(t.positions(models))
            .zip(t.normals(models))
        {
            let normal = match given {
                Some(n) => n.try_normalize(),
                None if t.group != 0 => smooth
                    .get(&(key(p), t.group))
                    .and_then(|n| n.try_normalize()),
                None => None,
            }
            .unwrap_or(*face_normal);
            *index = *vertices.entry((key(p), key(normal))).or_insert_with(|| {
                mesh.positions.push(p);
                mesh.normals.push(normal);
                mesh.positions.len() as u32 - 1
            });
        }
        mesh.triangles.push(triangle);
        mesh.materials.push(t.material);
    }

    if mesh.triangles.is_empty() {
        let lines = triangles.first().map(|t| t.line);
        return Err(ObjError::new(
            name,
            lines,
            format!(
                "all {} triangles of the mesh have zero area",
                triangles.len()
            ),
        ));
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obj(text: &str) -> Result<ObjMesh, ObjError> {
        load_from_str(text, Path::new("dir/test.obj"), &|_| None)
    }

    fn obj_with_mtl(text: &str, mtl: &'static str) -> Result<ObjMesh, ObjError> {
        load_from_str(text, Path::new("dir/test.obj"), &move |p| {
            (p == Path::new("dir/test.mtl")).then(|| mtl.to_string())
        })
    }

    fn error(result: Result<ObjMesh, ObjError>) -> ObjError {
        match result {
            Ok(_) => panic!("expected an error"),
            Err(e) => e,
        }
    }

    fn assert_error(
        result: Result<ObjMesh, ObjError>,
        file: &str,
        line: Option<usize>,
        text: &str,
    ) {
        let e = error(result);
        assert_eq!(e.file, Path::new(file), "{e}");
        assert_eq!(e.line, line, "{e}");
        assert!(e.message.contains(text), "`{}` lacks `{text}`", e.message);
    }

    const CUBE_POSITIONS: &str = "\
v -1 -1 -1
v 1 -1 -1
v 1 1 -1
v -1 1 -1
v -1 -1 1
v 1 -1 1
v 1 1 1
v -1 1 1
";

    /// Faces counter-clockwise seen from outside.
    const CUBE_FACES: [[usize; 4]; 6] = [
        [1, 4, 3, 2], // -z
        [5, 6, 7, 8], // +z
        [1, 2, 6, 5], // -y
        [4, 8, 7, 3], // +y
        [1, 5, 8, 4], // -x
        [2, 3, 7, 6], // +x
    ];

    fn cube(smoothing: &str, with_normals: bool) -> String {
        let mut text = format!("# a cube\n{CUBE_POSITIONS}");
        if with_normals {
            text += "vn 0 0 -2\nvn 0 0 1\nvn 0 -1 0\nvn 0 1 0\nvn -1 0 0\nvn 1 0 0\n";
        }
        text += smoothing;
        for (i, f) in CUBE_FACES.iter().enumerate() {
            text += "f";
            for v in f {
                if with_normals {
                    text += &format!(" {v}//{}", i + 1);
                } else {
                    text += &format!(" {v}");
                }
            }
            text += "\n";
        }
        text
    }

    fn assert_ccw_outward(mesh: &TriangleMesh) {
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
            let face = (b - a).cross(c - a);
            assert!(face.dot(a + b + c) > 0.0, "outward winding");
            for &i in t {
                let n = mesh.normals[i as usize];
                assert!((n.length() - 1.0).abs() < 1e-12);
                assert!(n.dot(face) > 0.0);
            }
        }
    }

    #[test]
    fn cube_with_normals() {
        let m = obj(&cube("", true)).unwrap();
        assert_eq!(m.mesh.triangles.len(), 12);
        assert_eq!(
            m.mesh.positions.len(),
            24,
            "a vertex per corner and face normal"
        );
        assert_eq!(m.mesh.materials, vec![None; 12]);
        assert!(m.materials.is_empty());
        assert_ccw_outward(&m.mesh);
        // The -z normal was written with length 2; it comes back unit.
        assert!(m.mesh.normals.contains(&DVec3::NEG_Z));
        for (p, n) in m.mesh.positions.iter().zip(&m.mesh.normals) {
            assert_eq!(n.abs().max_element(), 1.0);
            assert_eq!(p.dot(*n), 1.0, "each face's own normal");
        }
    }

    #[test]
    fn cube_without_normals_is_flat_by_default_and_with_s_off() {
        for smoothing in ["", "s off\n", "s 0\n"] {
            let m = obj(&cube(smoothing, false)).unwrap();
            assert_eq!(m.mesh.triangles.len(), 12);
            assert_eq!(m.mesh.positions.len(), 24);
            assert_ccw_outward(&m.mesh);
            for (p, n) in m.mesh.positions.iter().zip(&m.mesh.normals) {
                assert_eq!(p.dot(*n), 1.0);
            }
        }
    }

    #[test]
    fn smoothing_group_averages_by_area() {
        let m = obj(&cube("s 1\n", false)).unwrap();
        // One smoothing group over the whole cube: one vertex per corner, normal along the
        // diagonal (three faces of equal area meet at each corner).
        assert_eq!(m.mesh.positions.len(), 8);
        for (p, n) in m.mesh.positions.iter().zip(&m.mesh.normals) {
            assert!((*n - p.normalize()).length() < 1e-12, "{p}: {n}");
        }
        // Area weighting: a quad split into two triangles contributes its full area once,
        // whichever way it was split.
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nv 3 0 0\ns 2\n\
                    f 1 3 2\nf 1 2 4\nf 2 5 4\n";
        let m = obj(text).unwrap();
        let origin = m
            .mesh
            .positions
            .iter()
            .position(|p| *p == DVec3::ZERO)
            .unwrap();
        // At the origin: -z face of area 1/2 and -y face of area 1/2 (the second -y triangle does
        // not touch it): equal weights.
        let expected = DVec3::new(0.0, -1.0, -1.0).normalize();
        assert!((m.mesh.normals[origin] - expected).length() < 1e-12);
        let at_x1 = m
            .mesh
            .positions
            .iter()
            .position(|p| *p == DVec3::X)
            .unwrap();
        // At (1, 0, 0): -z (area 1/2) and -y (area 1/2 + 1): weighted 1 : 3.
        let expected = DVec3::new(0.0, -3.0, -1.0).normalize();
        assert!((m.mesh.normals[at_x1] - expected).length() < 1e-12);
    }

    #[test]
    fn smoothing_groups_keep_creases() {
        // Two groups: the top (+y) alone, the rest together.
        let mut text = format!("{CUBE_POSITIONS}s 1\n");
        for (i, f) in CUBE_FACES.iter().enumerate() {
            if i == 3 {
                text += "s 2\n";
            } else if i == 4 {
                text += "s 1\n";
            }
            text += &format!("f {} {} {} {}\n", f[0], f[1], f[2], f[3]);
        }
        let m = obj(&text).unwrap();
        assert_ccw_outward(&m.mesh);
        for t in &m.mesh.triangles {
            let [a, b, c] = t.map(|i| m.mesh.positions[i as usize]);
            let top = a.y == 1.0 && b.y == 1.0 && c.y == 1.0;
            for &i in t {
                let (p, n) = (m.mesh.positions[i as usize], m.mesh.normals[i as usize]);
                if top {
                    assert!((n - DVec3::Y).length() < 1e-12);
                } else if p.y == 1.0 {
                    // Top corners in group 1: the two side faces only.
                    assert!((n - DVec3::new(p.x, 0.0, p.z).normalize()).length() < 1e-12);
                } else {
                    assert!((n - p.normalize()).length() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn zero_normals_and_degenerate_triangles_fall_back() {
        // A zero `vn` falls back to the face normal; a zero-area triangle is dropped and no NaN
        // appears, smoothing or not.
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nvn 0 0 0\ns 1\n\
                    f 1//1 2//1 3//1\nf 1 2 4\nf 1 1 3\n";
        let m = obj(text).unwrap();
        assert_eq!(m.mesh.triangles.len(), 1);
        assert!(m.mesh.normals.iter().all(|n| *n == DVec3::Z));
        // A smoothing group whose normals cancel (a sheet folded flat onto itself).
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\ns 1\nf 1 2 3\nf 1 3 2\n";
        let m = obj(text).unwrap();
        assert_eq!(m.mesh.triangles.len(), 2);
        assert!(m
            .mesh
            .normals
            .iter()
            .all(|n| n.is_finite() && (n.length() - 1.0).abs() < 1e-12));
    }

    #[test]
    fn polygons_relative_indices_and_weights() {
        let text = "v 0 0 0 2\nv 2 0 0\nv 2 2 0\nv 1 3 0\nv 0 2 0 1 0.5 0.25\n\
                    vt 0 0\nvt 0.5\nf -5/1 -4/2 -3/1 -2 -1\nl 1 2 3\np 1\n";
        let m = obj(text).unwrap();
        assert_eq!(
            m.mesh.triangles.len(),
            3,
            "a pentagon fans into 3 triangles; `l` is no face"
        );
        assert!(m.mesh.positions.contains(&DVec3::ZERO));
        assert!(m.mesh.positions.iter().all(|p| p.z == 0.0));
        assert!(m.mesh.normals.iter().all(|n| *n == DVec3::Z));
    }

    const MTL: &str = "\
# every key
newmtl plain
Ka 0.1 0.2 0.3
Kd 0.4 0.5 0.6
Ks 0.7 0.8 0.9
Ns 96
Ke 0.01 0.02 0.03
Ni 1.45
illum 2
map_Kd texture.png

newmtl grey
Kd 0.5

newmtl fresnel
Ks 0.5 0.5 0.5
Ni 2.5
illum 3

newmtl chrome
Ks 0.9 0.8 0.7
illum 5

newmtl glass
Ni 1.5
illum 7

newmtl glass4
illum 4

newmtl glass6
Ni 1.33
illum 6

newmtl ghost
Kd 1 0 0
d 0.25
";

    #[test]
    fn mtl_maps_every_key() {
        let text = format!(
            "mtllib test.mtl\no thing\n{CUBE_POSITIONS}f 1 4 3\nusemtl plain\nf 1 3 2\n\
             g part\nusemtl ghost\nf 5 6 7\nmtllib test.mtl\nusemtl plain\ng\nf 5 7 8\n"
        );
        let m = obj_with_mtl(&text, MTL).unwrap();
        assert_eq!(m.mesh.materials, vec![None, Some(0), Some(7), Some(0)]);
        let names: Vec<&str> = m.materials.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(
            names,
            ["plain", "grey", "fresnel", "chrome", "glass", "glass4", "glass6", "ghost"]
        );
        let by_name = |n: &str| m.materials.iter().find(|m| m.name == n).unwrap();
        let close = |a: DVec3, b: [f64; 3]| (a - DVec3::from_array(b)).length() < 1e-6;

        let plain = by_name("plain");
        assert!(close(plain.ambient, [0.1, 0.2, 0.3]));
        assert!(close(plain.diffuse, [0.4, 0.5, 0.6]));
        assert!(close(plain.specular, [0.7, 0.8, 0.9]));
        assert!(close(plain.emission, [0.01, 0.02, 0.03]));
        assert_eq!(plain.shininess, 96.0);
        assert!(!plain.is_traced(), "Ni on a plain material is no mirror");

        let grey = by_name("grey");
        assert!(close(grey.diffuse, [0.5; 3]));
        assert_eq!(
            grey.ambient,
            DVec3::splat(0.2),
            "OpenGL's default where MTL is silent"
        );
        assert_eq!(grey.specular, DVec3::ZERO);

        let fresnel = by_name("fresnel");
        assert_eq!(fresnel.ior, Some(DVec3::splat(2.5)));
        assert_eq!(fresnel.reflectance, None);
        assert!(!fresnel.transparent);

        let chrome = by_name("chrome");
        assert_eq!(chrome.ior, None);
        assert!(close(chrome.reflectance.unwrap(), [0.9, 0.8, 0.7]));

        for (name, ior) in [("glass", 1.5), ("glass4", 1.0), ("glass6", 1.33)] {
            let g = by_name(name);
            assert!(g.transparent, "{name}");
            assert!(
                (g.ior.unwrap() - DVec3::splat(ior)).length() < 1e-6,
                "{name}"
            );
            assert_eq!(g.transmittance, DVec3::ONE);
            assert_eq!(g.reflectance, None);
        }

        let ghost = by_name("ghost");
        assert!(ghost.transparent);
        assert_eq!(ghost.ior, Some(DVec3::ONE));
        assert!(close(ghost.transmittance, [0.75; 3]));
    }

    #[test]
    fn mtl_libraries_resolve_against_the_obj_folder_and_may_be_several() {
        let text = "mtllib a.mtl b.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl second\nf 1 2 3\n";
        let m = load_from_str(text, Path::new("models/x.obj"), &|p| match p.to_str() {
            Some("models/a.mtl") => Some("newmtl first\n".into()),
            Some("models/b.mtl") => Some("newmtl second\nKd 1 0 0\n".into()),
            _ => None,
        })
        .unwrap();
        assert_eq!(m.materials.len(), 2);
        assert_eq!(m.mesh.materials, vec![Some(1)]);
        // A library named twice is read once.
        let reads = std::cell::Cell::new(0);
        let text = "mtllib a.mtl\nmtllib a.mtl\nmtllib ./a.mtl b.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
        let m = load_from_str(text, Path::new("x.obj"), &|p| {
            reads.set(reads.get() + 1);
            (p != Path::new("./a.mtl b.mtl")).then(|| "newmtl first\n".into())
        })
        .unwrap();
        assert_eq!(m.materials.len(), 3, "a.mtl, ./a.mtl and b.mtl");
        assert_eq!(reads.get(), 4);
        // Without any mtllib, a leftover usemtl means no material.
        let m = obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl gone\nf 1 2 3\n").unwrap();
        assert_eq!(m.mesh.materials, vec![None]);
    }

    #[test]
    fn load_reads_files_and_their_mtl() {
        let dir = std::env::temp_dir().join(format!("lampa-obj-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cube.obj");
        std::fs::write(
            &path,
            format!("mtllib cube.mtl\nusemtl grey\n{}", cube("s 1\n", false)),
        )
        .unwrap();
        std::fs::write(dir.join("cube.mtl"), MTL).unwrap();
        let m = load(&path).unwrap();
        assert_eq!(m.mesh.triangles.len(), 12);
        assert_eq!(m.mesh.materials, vec![Some(1); 12]);

        std::fs::remove_file(dir.join("cube.mtl")).unwrap();
        assert_error(
            load(&path),
            path.to_str().unwrap(),
            Some(1),
            "cannot read the MTL file",
        );
        let missing = dir.join("missing.obj");
        assert_error(
            load(&missing),
            missing.to_str().unwrap(),
            None,
            "cannot read the OBJ file",
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    const TRI: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";

    #[test]
    fn obj_errors_name_their_line() {
        let f = "dir/test.obj";
        let cases: &[(&str, usize, &str)] = &[
            ("v 1 2\n", 1, "`v` takes"),
            ("v 1 2 x\n", 1, "not a number"),
            ("v 1 nan 0\n", 1, "not a finite number"),
            ("v 1 inf 0\n", 1, "not a finite number"),
            ("v 1e39 0 0\n", 1, "beyond single precision"),
            ("v 1 0 0 0\n", 1, "weight"),
            ("vn 0 1\n", 1, "`vn` takes 3"),
            ("vn 0 -inf 1\n", 1, "not a finite"),
            ("vt 0 1 2 3\n", 1, "`vt` takes"),
            ("# ok\nv 0 0 0\nf 1 1\n", 3, "at least 3"),
            ("v 0 0 0\nf 1 1 x\n", 2, "not a vertex index"),
            ("v 0 0 0\nf 1 1 /1\n", 2, "not a face vertex"),
            ("v 0 0 0\nf 1 1 1/2/3/4\n", 2, "not a face vertex"),
            (
                "v 0 0 0\nv 0 0 0\nf 1 2 3\nv 0 0 0\n",
                3,
                "vertex index 3 is out of range",
            ),
            ("v 0 0 0\nf 1 1 0\n", 2, "index 0 is out of range"),
            ("v 0 0 0\nf 1 1 -2\n", 2, "index -2 is out of range"),
            (
                "v 0 0 0\nf 1 1 99999999999999999999\n",
                2,
                "not a vertex index",
            ),
            (
                &format!("{TRI}f 1//1 2//1 3//1\n"),
                4,
                "normal index 1 is out of range",
            ),
            (
                &format!("{TRI}vt 0 0\nf 1/2 2/1 3/1\n"),
                5,
                "texture index 2 is out of range",
            ),
            (&format!("{TRI}s on\nf 1 2 3\n"), 4, "group number"),
            (&format!("{TRI}s\nf 1 2 3\n"), 4, "`s` takes"),
            ("mtllib\n", 1, "needs a file name"),
            (
                &format!("{TRI}usemtl\nf 1 2 3\n"),
                4,
                "needs a material name",
            ),
        ];
        for (text, line, message) in cases {
            assert_error(obj(text), f, Some(*line), message);
        }
    }

    #[test]
    fn mesh_level_errors() {
        let f = "dir/test.obj";
        assert_error(obj(""), f, None, "no faces");
        assert_error(obj("# only\nv 0 0 0\nv 1 1 1\n"), f, None, "no faces");
        assert_error(
            obj("v 0 0 0\nv 1 1 1\nv 2 2 2\nf 1 2 3\nf 1 1 2\n"),
            f,
            Some(4),
            "all 2 triangles of the mesh have zero area",
        );
        // A coordinate that only overflows after the weight divides it.
        assert_error(
            obj("v 3e38 0 0 0.1\n"),
            f,
            Some(1),
            "beyond single precision",
        );
    }

    #[test]
    fn mtl_errors_name_the_mtl_file_and_line() {
        let with = |mtl: &'static str| {
            obj_with_mtl(&format!("mtllib test.mtl\n{TRI}usemtl m\nf 1 2 3\n"), mtl)
        };
        let m = "dir/test.mtl";
        let cases: &[(&'static str, usize, &str)] = &[
            ("Kd 1 1 1\n", 1, "before any `newmtl`"),
            ("newmtl\n", 1, "needs a material name"),
            ("newmtl m\nKd 1 1\n", 2, "takes r g b"),
            ("newmtl m\nKd 1 1 1 1\n", 2, "takes r g b"),
            ("newmtl m\nKa spectral file.rfl\n", 2, "not supported"),
            ("newmtl m\nKs 1 nan 1\n", 2, "not a finite number"),
            ("newmtl m\nKe 1 -1 1\n", 2, "negative"),
            ("newmtl m\nNs\n", 2, "one number"),
            ("newmtl m\nNs 20000\n", 2, "out of range"),
            ("newmtl m\nd 1.5\n", 2, "out of range"),
            ("newmtl m\nd -halo 0.5\n", 2, "not supported"),
            ("newmtl m\n\nillum 11\n", 3, "0 to 10"),
            ("newmtl m\nillum two\n", 2, "0 to 10"),
            ("newmtl m\nNi 0\nillum 4\n", 2, "not a refractive index"),
            ("# x\nnewmtl m\nKs 1.5 1 1\nillum 3\n", 2, "at most 1"),
        ];
        for (text, line, message) in cases {
            assert_error(with(text), m, Some(*line), message);
        }
        // Ni 0 on a material that does not trace rays is harmless.
        assert!(with("newmtl m\nNi 0\nillum 2\n").is_ok());
        // A missing library, and an unknown material, are the OBJ's errors.
        let missing = load_from_str(
            &format!("# x\nmtllib other.mtl\n{TRI}f 1 2 3\n"),
            Path::new("dir/test.obj"),
            &|_| None,
        );
        assert_error(missing, "dir/test.obj", Some(2), "dir/other.mtl");
        assert_error(
            obj_with_mtl(
                &format!("mtllib test.mtl\n{TRI}usemtl n\nf 1 2 3\n"),
                "newmtl m\n",
            ),
            "dir/test.obj",
            Some(5),
            "`usemtl n`",
        );
        assert_error(
            obj_with_mtl(
                &format!("usemtl m\nmtllib test.mtl\n{TRI}f 1 2 3\n"),
                "newmtl m\n",
            ),
            "dir/test.obj",
            Some(1),
            "loaded before this line",
        );
    }

    #[test]
    fn error_display_names_file_and_line() {
        let e = error(obj("v 0 0 0\nf 1 2 3\n"));
        assert_eq!(
            e.to_string(),
            "dir/test.obj:2: `2`: vertex index 2 is out of range (1 defined before this line)"
        );
        let e = error(obj(""));
        assert_eq!(e.to_string(), "dir/test.obj: the mesh has no faces");
    }

    /// Inputs that have made OBJ readers panic or allocate without bound.
    #[test]
    fn hostile_inputs_do_not_panic() {
        let long_face = format!("{TRI}f {}\n", "1 2 3 ".repeat(10_000));
        let inputs = [
            "f",
            "f 1 2 3",
            "v\nv\nv\nf 1 2 3",
            "o\ng\nusemtl\n",
            "  o  name  \n  v 0 0 0\n\tv 1 0 0\nv 0 1 0\n f 1 2 3 ",
            "v 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\nf 1 2 3\r\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/ 2/ 3/\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -9223372036854775808\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9223372036854775807\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/-9223372036854775808 2 3\n",
            "mtllib \u{0}\u{1}\n",
            "v 0 0 0 0 0\n",
            "\u{feff}v 0 0 0\n",
            "s 18446744073709551616\n",
            &long_face,
        ];
        for input in inputs {
            let _ = obj(input);
            let _ = obj_with_mtl(
                input,
                "newmtl\nKd\nKd 1\nKd 1 2\nNs\nillum\nillum 300\nmap_Kd\n",
            );
        }
        for mtl in [
            "Kd",
            "newmtl m\nKd",
            "newmtl m\nKa 1\nKs\n",
            "newmtl m\nmap_Ka\nbump\n",
        ] {
            let _ = obj_with_mtl(&format!("mtllib test.mtl\n{TRI}f 1 2 3\n"), mtl);
        }
        // Fanned from vertex 1, only every third triangle of `1 2 3 1 2 3 ...` has an area.
        assert_eq!(obj(&long_face).unwrap().mesh.triangles.len(), 10_000);
    }

    /// Random lines built from OBJ and MTL vocabulary: whatever comes out, no panic, and every
    /// mesh that loads is well formed (indices in range, unit finite normals).
    #[test]
    fn random_inputs_never_panic() {
        const WORDS: &[&str] = &[
            "v", "vn", "vt", "f", "l", "p", "s", "o", "g", "mtllib", "usemtl", "newmtl", "Kd",
            "Ka", "Ks", "Ke", "Ns", "Ni", "d", "illum", "map_Kd", "#", "off", "test.mtl", "m", "0",
            "1", "2", "3", "-1", "-2", "4", "1/1", "2//1", "3/1/1", "//", "/", "0.5", "-0.5",
            "1e38", "1e39", "nan", "inf", "-0", "1e-300", "\\", "\t", " ",
        ];
        let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut next = move |n: usize| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % n as u64) as usize
        };
        let mut loaded = 0;
        for case in 0..3000 {
            // Half the cases are a valid mesh and library with random lines mixed in, so that
            // the paths past the first error are exercised too.
            let (mut text, mut mtl) = if case % 2 == 0 {
                (
                    "mtllib test.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\ns 1\n".to_string(),
                    "newmtl m\nKd 1 1 1\n".to_string(),
                )
            } else {
                (String::new(), String::new())
            };
            for _ in 0..next(8) {
                for target in [&mut text, &mut mtl] {
                    for _ in 0..next(6) {
                        target.push_str(WORDS[next(WORDS.len())]);
                        target.push(' ');
                    }
                    target.push('\n');
                }
            }
            if case % 2 == 0 {
                text.push_str("usemtl m\nf 1 2//1 3\n");
            }
            let mtl: &'static str = Box::leak(mtl.into_boxed_str());
            if let Ok(m) = obj_with_mtl(&text, mtl) {
                loaded += 1;
                let mesh = &m.mesh;
                assert_eq!(mesh.normals.len(), mesh.positions.len());
                assert_eq!(mesh.materials.len(), mesh.triangles.len());
                assert!(mesh.positions.iter().all(|p| p.is_finite()));
                assert!(mesh
                    .normals
                    .iter()
                    .all(|n| (n.length() - 1.0).abs() < 1e-12));
                assert!(mesh
                    .triangles
                    .iter()
                    .flatten()
                    .all(|&i| (i as usize) < mesh.positions.len()));
                assert!(mesh
                    .materials
                    .iter()
                    .flatten()
                    .all(|&i| (i as usize) < m.materials.len()));
            }
        }
        assert!(loaded > 100, "{loaded}");
    }
}
