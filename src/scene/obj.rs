//! Wavefront OBJ and MTL files, turned into a [`TriangleMesh`] and lampa [`Material`]s.
//!
//! # How the work is split with `tobj`
//!
//! Every OBJ line goes through one scan here, which
//!
//! - checks its syntax and values and reports the first fault with its file and line (a face may
//!   only refer to vertices defined above it, as relative indices assume anyway),
//! - keeps what lampa draws: positions (`w` and vertex colours folded away), normals, and per
//!   face its line, corners, smoothing group (`s N`; `s off` and `s 0` are flat), `o` object and
//!   `usemtl` material. Texture coordinates are checked and dropped; `l`, `p`, `g` and unknown
//!   statements are skipped.
//!
//! The scan has to parse every number to check it, so it keeps the numbers rather than handing
//! a canonical copy of the text to `tobj` to be parsed a second time: that second parse, and
//! matching its triangles back to the scan's faces, made up half of the load (see
//! `tests/benches/obj.rs`). `tobj` reads the MTL libraries, from a canonical copy the MTL scan
//! writes: `tobj` reports no line numbers, swallows some MTL errors and panics on a colour with
//! fewer than three numbers, so the scan checks each line first.
//!
//! # Normals
//!
//! A corner's `vn` is used, normalised, whatever [`NormalMode`] says. A corner without one gets
//! the sum of the area vectors of the faces of its smoothing group that share its position: each
//! face (the whole polygon, however it is fanned into triangles) counts once, with its area as
//! the weight. Vertices are matched by exact coordinates, so an exporter's seam duplicates still
//! smooth together. With a crease angle below 180 degrees, only the faces whose normals are
//! within that angle of the corner's own face are summed, so a CAD part's edges stay sharp while
//! its curved faces are smooth. A flat face, or a sum or `vn` of zero length, gives the
//! triangle's own normal. Zero-area triangles are dropped: they cover nothing and have no
//! normal, so they can never introduce a NaN.
//!
//! Smoothing groups, by [`NormalMode`]: `Auto` keeps a file's `s` groups (a face before any `s`
//! line is flat, as the OBJ specification says) and, in a file with no `s` line at all, smooths
//! each `o` object as one group, as scanned meshes expect; `Smooth` ignores the `s` lines and
//! does the same; `Flat` gives every triangle its own normal.
//!
//! All work is linear in the size of the text, so a small file cannot ask for a large allocation
//! or a long computation; the one exception, crease angles at a vertex shared by very many faces,
//! is bounded by [`MAX_CREASE_WORK`].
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
//! A `usemtl` names the latest material of that name in the libraries loaded before it.
//! Texture maps, `Tf`, `Tr` and other keys are ignored.

use crate::scene::mesh::TriangleMesh;
use crate::scene::types::Material;
use glam::DVec3;
use rustc_hash::FxHashMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// A loaded OBJ: its mesh, and the materials of its MTL libraries in the order they were defined.
/// `mesh.materials[t]` indexes `materials`; `None` where a face has no MTL material.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjMesh {
    /// The triangles, with per-face material indices into `materials`.
    pub mesh: TriangleMesh,
    /// The MTL materials, in definition order.
    pub materials: Vec<Material>,
}

/// How normals are made where the file gives no `vn` (SPEC 2, an object's `normals`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum NormalMode {
    /// The file's smoothing groups; with no `s` line at all, each object smooths as one group.
    #[default]
    Auto,
    /// Every object smooths as one group, whatever its `s` lines say.
    Smooth,
    /// Every triangle gets its face normal.
    Flat,
}

/// An object's `normals` and `crease_angle`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalOptions {
    /// Whether normals come from the file, are faceted, or are smoothed within the crease angle.
    pub mode: NormalMode,
    /// Degrees, 0 to 180: faces whose normals differ by more are not smoothed together.
    pub crease_angle: f64,
}

impl Default for NormalOptions {
    fn default() -> Self {
        NormalOptions {
            mode: NormalMode::Auto,
            crease_angle: 180.0,
        }
    }
}

/// The most face pairs that crease angles may compare, all vertices together: a vertex shared
/// by `k` faces costs `k * k` comparisons, so a fan of many faces around one point would
/// otherwise take hours. 2^28 comparisons take about a second; real meshes need far fewer (a
/// 100,000-triangle sphere with two poles of 224 faces needs 4 million).
pub const MAX_CREASE_WORK: u64 = 1 << 28;

/// What went wrong, where: the OBJ or MTL file at fault and, where one line is to blame, its
/// 1-based number.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObjError {
    /// The OBJ or MTL file at fault.
    pub file: PathBuf,
    /// The 1-based line to blame, where one is.
    pub line: Option<usize>,
    /// What is wrong, for the user.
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

/// Reads an OBJ file and the MTL libraries it names (relative to the OBJ's folder), with the
/// default normals (`auto`, no crease angle).
pub fn load(path: &Path) -> Result<ObjMesh, ObjError> {
    load_with_options(path, &NormalOptions::default())
}

/// [`load`] with an object's `normals` and `crease_angle`.
pub fn load_with_options(path: &Path, options: &NormalOptions) -> Result<ObjMesh, ObjError> {
    let text = read_text(path)
        .map_err(|e| ObjError::new(path, None, format!("cannot read the OBJ file: {e}")))?;
    load_text(&text, path, &read_text, options)
}

/// Parses OBJ text held in memory. `name` stands for its file in errors and locates its MTL
/// libraries: `mtl` is asked for each `mtllib` path resolved against `name`'s folder, as [`load`]
/// would open it, and returns its text or `None` where there is no such library.
pub fn load_from_str(
    obj_text: &str,
    name: &Path,
    mtl: &dyn Fn(&Path) -> Option<String>,
) -> Result<ObjMesh, ObjError> {
    load_from_str_with_options(obj_text, name, mtl, &NormalOptions::default())
}

/// [`load_from_str`] with an object's `normals` and `crease_angle`.
pub fn load_from_str_with_options(
    obj_text: &str,
    name: &Path,
    mtl: &dyn Fn(&Path) -> Option<String>,
    options: &NormalOptions,
) -> Result<ObjMesh, ObjError> {
    load_text(
        obj_text,
        name,
        &|path| mtl(path).ok_or_else(|| "no such file".to_string()),
        options,
    )
}

/// Non-UTF-8 bytes (a Latin-1 comment, say) are replaced rather than refused: they can only be in
/// names and comments, which do not need to survive exactly.
fn read_text(path: &Path) -> Result<String, String> {
    crate::scene::read_capped(path, crate::scene::MAX_MESH_FILE_BYTES)
        .map(|bytes| match String::from_utf8(bytes) {
            Ok(text) => text,
            // Only a file with bad bytes pays for the lossy copy.
            Err(e) => String::from_utf8_lossy(e.as_bytes()).into_owned(),
        })
        .map_err(|e| e.to_string())
}

type TextSource<'a> = dyn Fn(&Path) -> Result<String, String> + 'a;

fn load_text(
    text: &str,
    name: &Path,
    mtl: &TextSource<'_>,
    options: &NormalOptions,
) -> Result<ObjMesh, ObjError> {
    // A byte-order mark would otherwise hide the first line's keyword.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let scan = scan_obj(text, name, mtl)?;
    if scan.faces.is_empty() {
        return Err(ObjError::new(name, None, "the mesh has no faces"));
    }
    let materials = parse_libraries(&scan.libraries)?;
    let materials = map_materials(&scan.libraries, &materials, name)?;
    let mesh = build_mesh(&scan, options, name)?;
    Ok(ObjMesh { mesh, materials })
}

// ---------------------------------------------------------------------------------------------
// The scan

/// Marks a corner without a `vn`.
const NO_NORMAL: u32 = u32::MAX;

/// One `f` line.
struct Face {
    line: usize,
    /// Index of its first corner in `Scan::corners`.
    first_corner: usize,
    corners: u32,
    /// Smoothing group as written; 0 is flat.
    group: u64,
    /// How many `o` lines came before it.
    object: u32,
    /// Index into the materials of all libraries, in order.
    material: Option<u32>,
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
    positions: Vec<DVec3>,
    normals: Vec<DVec3>,
    /// Per face corner: its position index and its normal index (or [`NO_NORMAL`]).
    corners: Vec<[u32; 2]>,
    faces: Vec<Face>,
    /// Whether any `s` line was seen (`NormalMode::Auto` smooths a file without any).
    has_groups: bool,
    libraries: Vec<Library>,
}

fn scan_obj(text: &str, name: &Path, mtl: &TextSource<'_>) -> Result<Scan, ObjError> {
    let mut scan = Scan {
        positions: Vec::new(),
        normals: Vec::new(),
        corners: Vec::new(),
        faces: Vec::new(),
        has_groups: false,
        libraries: Vec::new(),
    };
    let mut texture_coordinates = 0;
    let mut group = 0;
    let mut object = 0u32;
    let mut material: Option<u32> = None;
    // Material name to its index among all libraries' materials; a later definition wins.
    let mut material_index: FxHashMap<String, u32> = FxHashMap::default();
    let mut unknown_usemtl: Option<(usize, String)> = None;
    let folder = name.parent().unwrap_or(Path::new(""));

    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let err = |message: String| ObjError::new(name, Some(line), message);
        let trimmed = raw.trim_ascii();
        let mut words = trimmed.split_ascii_whitespace();
        let keyword = words.next().unwrap_or("");

        match keyword {
            "v" => {
                let (xyz, n) = fixed_numbers::<7>(words, keyword).map_err(err)?;
                let position = match xyz[..n] {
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
                            words_after(trimmed)
                        )))
                    }
                };
                single_precision(&position, "position").map_err(err)?;
                scan.positions.push(DVec3::from_array(position));
            }
            "vn" => {
                let (n, count) = fixed_numbers::<3>(words, keyword).map_err(err)?;
                if count != 3 {
                    return Err(err(format!(
                        "`vn` takes 3 numbers, not {}",
                        words_after(trimmed)
                    )));
                }
                single_precision(&n, "normal").map_err(err)?;
                scan.normals.push(DVec3::from_array(n));
            }
            "vt" => {
                let (_, count) = fixed_numbers::<3>(words, keyword).map_err(err)?;
                if !(1..=3).contains(&count) {
                    return Err(err(format!(
                        "`vt` takes 1 to 3 numbers, not {}",
                        words_after(trimmed)
                    )));
                }
                texture_coordinates += 1;
            }
            "f" => {
                let counts = Counts {
                    v: scan.positions.len(),
                    vt: texture_coordinates,
                    vn: scan.normals.len(),
                };
                let first_corner = scan.corners.len();
                let too_few = |count: usize| {
                    err(format!(
                        "a face needs at least 3 vertices, this one has {count}"
                    ))
                };
                for reference in words {
                    let (v, vn) = face_reference(reference, &counts).map_err(|e| {
                        // A face of too few vertices is the first thing wrong with it.
                        match words_after(trimmed) {
                            count if count < 3 => too_few(count),
                            _ => err(e),
                        }
                    })?;
                    // The counts are those of a file of at most 2 GiB (and a few bytes per
                    // vertex), so they fit.
                    scan.corners
                        .push([v as u32, vn.map_or(NO_NORMAL, |n| n as u32)]);
                }
                let count = scan.corners.len() - first_corner;
                if count < 3 {
                    return Err(too_few(count));
                }
                scan.faces.push(Face {
                    line,
                    first_corner,
                    corners: count as u32,
                    group,
                    object,
                    material,
                });
            }
            "s" => {
                let args: Vec<&str> = words.collect();
                group = match args[..] {
                    ["off"] => 0,
                    [n] => n.parse().map_err(|_| {
                        err(format!("`s` takes a group number or `off`, not `{n}`"))
                    })?,
                    _ => return Err(err("`s` takes one group number or `off`".into())),
                };
                scan.has_groups = true;
            }
            "o" => object = object.saturating_add(1),
            "mtllib" => {
                let rest = trimmed[keyword.len()..].trim();
                if rest.is_empty() {
                    return Err(err("`mtllib` needs a file name".into()));
                }
                let args: Vec<&str> = words.collect();
                // One name with spaces, or (as the OBJ specification allows) several names.
                let whole = folder.join(rest);
                // A library named again adds nothing, and reading it again for every mention
                // would let a short OBJ multiply a long MTL.
                if scan.libraries.iter().any(|l| l.path == whole) {
                    continue;
                }
                let paths: Vec<PathBuf> = match mtl(&whole) {
                    Ok(mtl_text) => {
                        let library = scan_mtl(&mtl_text, &whole)?;
                        push_library(&mut scan.libraries, library, &mut material_index);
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
                    push_library(&mut scan.libraries, library, &mut material_index);
                }
            }
            "usemtl" => {
                let rest = trimmed[keyword.len()..].trim();
                if rest.is_empty() {
                    return Err(err("`usemtl` needs a material name".into()));
                }
                material = material_index.get(rest).copied();
                if material.is_none() && unknown_usemtl.is_none() {
                    unknown_usemtl = Some((line, rest.to_string()));
                }
            }
            // Comments, blank lines, polylines, points, groups, free-form geometry and the rest
            // of the format that lampa does not draw.
            _ => {}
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

/// Counts of each kind of vertex data defined so far: face references may only point back.
struct Counts {
    v: usize,
    vt: usize,
    vn: usize,
}

/// How many words follow a line's keyword, for messages about the count.
fn words_after(line: &str) -> usize {
    line.split_ascii_whitespace().count().saturating_sub(1)
}

fn push_library(
    libraries: &mut Vec<Library>,
    library: Library,
    index: &mut FxHashMap<String, u32>,
) {
    let first: usize = libraries.iter().map(|l| l.materials.len()).sum();
    for (k, m) in library.materials.iter().enumerate() {
        // An MTL file of at most 2 GiB holds fewer than 2^32 materials.
        index.insert(m.name.clone(), (first + k) as u32);
    }
    libraries.push(library);
}

/// Parses up to `N` finite numbers into an array without allocating; the count is how many were
/// written, or `N + 1` where there were more (the caller reports the count from the line).
fn fixed_numbers<'a, const N: usize>(
    words: impl Iterator<Item = &'a str>,
    keyword: &str,
) -> Result<([f64; N], usize), String> {
    let mut out = [0.0; N];
    let mut count = 0;
    for word in words {
        let x = number(word, keyword)?;
        if count < N {
            out[count] = x;
        }
        count += 1;
    }
    Ok((out, count.min(N + 1)))
}

fn number(word: &str, keyword: &str) -> Result<f64, String> {
    match word.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        Ok(_) => Err(format!("`{keyword}`: `{word}` is not a finite number")),
        Err(_) => Err(format!("`{keyword}`: `{word}` is not a number")),
    }
}

fn numbers(args: &[&str], keyword: &str) -> Result<Vec<f64>, String> {
    args.iter().map(|a| number(a, keyword)).collect()
}

/// The renderer works in single precision; a coordinate beyond it would become infinite.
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
    let mut parts = reference.splitn(4, '/');
    let vertex = parts.next().unwrap_or("");
    let texture = parts.next().unwrap_or("");
    let normal = parts.next().unwrap_or("");
    if parts.next().is_some() || vertex.is_empty() {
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
    let v = resolve(vertex, counts.v, "vertex")?.unwrap_or(0);
    resolve(texture, counts.vt, "texture")?;
    let vn = resolve(normal, counts.vn, "normal")?;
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

/// Each library's canonical text through `tobj`, the materials of all libraries in order.
fn parse_libraries(libraries: &[Library]) -> Result<Vec<tobj::Material>, ObjError> {
    let mut materials = Vec::new();
    for library in libraries {
        let (parsed, _) = tobj::load_mtl_buf(&mut library.text.as_bytes())
            .map_err(|e| ObjError::new(&library.path, None, e.to_string()))?;
        materials.extend(parsed);
    }
    Ok(materials)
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

/// Exact coordinates as a hash key; `+ 0.0` makes -0 and +0 the same point.
fn key(p: DVec3) -> [u64; 3] {
    (p + DVec3::ZERO).to_array().map(f64::to_bits)
}

/// Marks a corner that is not smoothed, or a slot that has no vertex yet.
const NONE: u32 = u32::MAX;

/// Smoothing: the faces of one smoothing group that share one position make a slot.
struct Slots {
    /// Per slot, the sum of its faces' area vectors.
    sums: Vec<DVec3>,
    /// Per face corner, its slot, or [`NONE`] for a corner with a `vn` or in a flat face.
    of_corner: Vec<u32>,
    /// With a crease angle: the faces of slot `s` are `faces[start[s]..start[s + 1]]`.
    start: Vec<u32>,
    faces: Vec<u32>,
}

fn build_mesh(scan: &Scan, options: &NormalOptions, name: &Path) -> Result<TriangleMesh, ObjError> {
    let corner = |face: &Face, k: u32| scan.corners[face.first_corner + k as usize];
    let position = |face: &Face, k: u32| scan.positions[corner(face, k)[0] as usize];

    // Each position's first index with the same coordinates: seams written twice are one point.
    let mut first_at: FxHashMap<[u64; 3], u32> = FxHashMap::default();
    first_at.reserve(scan.positions.len());
    let same_point: Vec<u32> = (0..scan.positions.len())
        .map(|i| *first_at.entry(key(scan.positions[i])).or_insert(i as u32))
        .collect();
    drop(first_at);

    // Twice each face's area, along its counter-clockwise normal: the sum over its fan.
    let area: Vec<DVec3> = scan
        .faces
        .iter()
        .map(|face| {
            let a = position(face, 0);
            (1..face.corners - 1)
                .map(|i| (position(face, i) - a).cross(position(face, i + 1) - a))
                .sum()
        })
        .collect();

    let group_of = |face: &Face| -> u64 {
        match options.mode {
            NormalMode::Flat => 0,
            NormalMode::Auto if scan.has_groups => face.group,
            NormalMode::Auto | NormalMode::Smooth => u64::from(face.object) + 1,
        }
    };
    let creased = options.crease_angle < 180.0;
    let slots = smoothing_slots(scan, &same_point, &area, &group_of, creased, name)?;
    // A face is compared with itself too, and rounding may put that a hair below 1.
    let cos_crease = (options.crease_angle.to_radians().cos() - 1e-12).min(1.0 - 1e-12);

    // Vertices are shared where they have the same position and normal. Most are found without
    // hashing: a smooth corner's vertex is its slot's, a `vn` corner's is keyed by its two
    // indices, and a flat face's corners are shared only between the triangles of its fan.
    let mut mesh = TriangleMesh::default();
    let triangle_estimate = scan.corners.len().saturating_sub(2 * scan.faces.len());
    mesh.triangles.reserve(triangle_estimate);
    mesh.materials.reserve(triangle_estimate);
    // Growing by doubling costs a copy and page faults each time: reserve what is likely, a
    // vertex per corner when faces are flat, about one per position when they are smooth.
    let vertex_estimate = match options.mode {
        NormalMode::Flat => scan.corners.len(),
        _ => scan.positions.len(),
    };
    mesh.positions.reserve(vertex_estimate);
    mesh.normals.reserve(vertex_estimate);
    let mut slot_vertex = vec![NONE; slots.sums.len()];
    let mut by_normal_index: FxHashMap<(u32, u32), u32> = FxHashMap::default();
    let mut by_normal_value: FxHashMap<(u32, [u64; 3]), u32> = FxHashMap::default();
    // With a crease angle, this face's corners' normals: `Some` where the crease leaves out some
    // of the slot's faces (then `None` inside: the triangle's own normal); `None` where it keeps
    // them all, so that the corner shares its slot's vertex without hashing its normal.
    let mut creased_normals: Vec<Option<Option<DVec3>>> = Vec::new();
    // The vertices this face made with its face normal.
    let mut flat_vertices: Vec<((u32, [u64; 3]), u32)> = Vec::new();
    // With a crease angle, each face's unit normal (zero for a face of no area), compared with
    // its neighbours' at every corner.
    let units: Vec<DVec3> = if creased {
        area.iter().map(|a| a.normalize_or_zero()).collect()
    } else {
        Vec::new()
    };
    let unit = &units;
    let mut triangle_count = 0usize;
    for (f, face) in scan.faces.iter().enumerate() {
        creased_normals.clear();
        flat_vertices.clear();
        if creased {
            let own = (unit[f] != DVec3::ZERO).then_some(unit[f]);
            for k in 0..face.corners {
                let slot = slots.of_corner[face.first_corner + k as usize];
                let normal = match (slot, own) {
                    (NONE, _) => None,
                    (_, None) => Some(None),
                    (slot, Some(own)) => {
                        let s = slot as usize;
                        let faces =
                            &slots.faces[slots.start[s] as usize..slots.start[s + 1] as usize];
                        let kept = || {
                            faces
                                .iter()
                                .filter(move |&&g| unit[g as usize].dot(own) >= cos_crease)
                        };
                        if kept().count() == faces.len() {
                            None
                        } else {
                            Some(
                                kept()
                                    .map(|&g| area[g as usize])
                                    .sum::<DVec3>()
                                    .try_normalize(),
                            )
                        }
                    }
                };
                creased_normals.push(normal);
            }
        }

        for i in 1..face.corners - 1 {
            triangle_count += 1;
            let fan = [0, i, i + 1];
            let [a, b, c] = fan.map(|k| position(face, k));
            let Some(face_normal) = (b - a).cross(c - a).try_normalize() else {
                continue;
            };
            let mut triangle = [0; 3];
            for (index, k) in triangle.iter_mut().zip(fan) {
                let [v, vn] = corner(face, k);
                let point = same_point[v as usize];
                let slot = slots.of_corner[face.first_corner + k as usize];
                let mut new_vertex = |normal: DVec3| {
                    mesh.positions.push(scan.positions[point as usize]);
                    mesh.normals.push(normal);
                    mesh.positions.len() as u32 - 1
                };
                *index = if vn != NO_NORMAL {
                    let normal = scan.normals[vn as usize]
                        .try_normalize()
                        .unwrap_or(face_normal);
                    *by_normal_index
                        .entry((point, vn))
                        .or_insert_with(|| new_vertex(normal))
                } else if let Some(Some(normal)) =
                    creased_normals.get(k as usize).copied().flatten()
                {
                    *by_normal_value
                        .entry((point, key(normal)))
                        .or_insert_with(|| new_vertex(normal))
                } else if slot != NONE
                    && creased_normals.get(k as usize).is_none_or(Option::is_none)
                {
                    match slot_vertex[slot as usize] {
                        NONE => {
                            let normal = slots.sums[slot as usize]
                                .try_normalize()
                                .unwrap_or(face_normal);
                            let vertex = new_vertex(normal);
                            // A sum of zero length falls back to each triangle's own normal.
                            if slots.sums[slot as usize].try_normalize().is_some() {
                                slot_vertex[slot as usize] = vertex;
                            }
                            vertex
                        }
                        vertex => vertex,
                    }
                } else {
                    let wanted = (k, key(face_normal));
                    match flat_vertices.iter().find(|(at, _)| *at == wanted) {
                        Some(&(_, vertex)) => vertex,
                        None => {
                            let vertex = new_vertex(face_normal);
                            flat_vertices.push((wanted, vertex));
                            vertex
                        }
                    }
                };
            }
            mesh.triangles.push(triangle);
            mesh.materials.push(face.material);
        }
    }

    if mesh.triangles.is_empty() {
        let line = scan.faces.first().map(|f| f.line);
        return Err(ObjError::new(
            name,
            line,
            format!("all {triangle_count} triangles of the mesh have zero area"),
        ));
    }
    Ok(mesh)
}

/// Gives each (position, smoothing group) pair a slot, each corner without `vn` in a smooth face
/// its slot, and each slot the sum of its faces' area vectors (each face once, however often its
/// polygon visits the point). With `creased`, also lists each slot's faces.
fn smoothing_slots(
    scan: &Scan,
    same_point: &[u32],
    area: &[DVec3],
    group_of: &dyn Fn(&Face) -> u64,
    creased: bool,
    name: &Path,
) -> Result<Slots, ObjError> {
    // With one smoothing group (a scanned mesh, or `s 1` over everything), a position is its
    // slot and no hashing is needed.
    let mut groups = scan.faces.iter().map(group_of).filter(|&g| g != 0);
    let first_group = groups.next();
    let uniform = groups.all(|g| Some(g) == first_group);
    let mut slot_of: FxHashMap<(u32, u64), u32> = FxHashMap::default();
    let mut slots = Slots {
        sums: Vec::new(),
        of_corner: vec![NONE; scan.corners.len()],
        start: Vec::new(),
        faces: Vec::new(),
    };
    if first_group.is_none() {
        return Ok(slots);
    }
    // The face that last added to each slot, so that a face adds once.
    let mut last_face: Vec<u32> = Vec::new();
    if uniform {
        slots.sums = vec![DVec3::ZERO; scan.positions.len()];
        last_face = vec![NONE; scan.positions.len()];
    }
    for (f, face) in scan.faces.iter().enumerate() {
        let group = group_of(face);
        if group == 0 {
            continue;
        }
        for k in 0..face.corners as usize {
            let c = face.first_corner + k;
            let [v, vn] = scan.corners[c];
            let point = same_point[v as usize];
            let slot = if uniform {
                point
            } else {
                *slot_of.entry((point, group)).or_insert_with(|| {
                    slots.sums.push(DVec3::ZERO);
                    last_face.push(NONE);
                    slots.sums.len() as u32 - 1
                })
            };
            if vn == NO_NORMAL {
                slots.of_corner[c] = slot;
            }
            if last_face[slot as usize] != f as u32 {
                last_face[slot as usize] = f as u32;
                slots.sums[slot as usize] += area[f];
            }
        }
    }
    if !creased {
        return Ok(slots);
    }

    // Lists of faces per slot, in compressed rows: count, prefix sums, fill.
    let slot_at = |point: u32, group: u64| -> Option<u32> {
        if uniform {
            Some(point)
        } else {
            slot_of.get(&(point, group)).copied()
        }
    };
    let visit = |last_face: &mut [u32], each: &mut dyn FnMut(usize, usize, &Face)| {
        for (f, face) in scan.faces.iter().enumerate() {
            let group = group_of(face);
            if group == 0 {
                continue;
            }
            for k in 0..face.corners as usize {
                let v = scan.corners[face.first_corner + k][0];
                if let Some(slot) = slot_at(same_point[v as usize], group) {
                    if last_face[slot as usize] != f as u32 {
                        last_face[slot as usize] = f as u32;
                        each(slot as usize, f, face);
                    }
                }
            }
        }
    };
    let mut count = vec![0u32; slots.sums.len() + 1];
    let mut first_line = vec![0usize; slots.sums.len()];
    last_face.fill(NONE);
    visit(&mut last_face, &mut |s, _, face| {
        if count[s + 1] == 0 {
            first_line[s] = face.line;
        }
        count[s + 1] += 1;
    });
    let work: u64 = count.iter().map(|&k| u64::from(k) * u64::from(k)).sum();
    if work > MAX_CREASE_WORK {
        let (busiest, most) = (0..first_line.len())
            .map(|s| (s, count[s + 1]))
            .max_by_key(|(_, k)| *k)
            .unwrap_or((0, 0));
        return Err(ObjError::new(
            name,
            first_line.get(busiest).copied(),
            format!(
                "a vertex of this face is shared by {most} faces: too many to compare for a \
                 crease angle (at most {MAX_CREASE_WORK} face pairs in a mesh); use \
                 crease_angle = 180, or smoothing groups (`s` lines) with normals = \"auto\""
            ),
        ));
    }
    for s in 1..count.len() {
        count[s] += count[s - 1];
    }
    let mut fill = count.clone();
    let mut faces = vec![0; count.last().copied().unwrap_or(0) as usize];
    last_face.fill(NONE);
    visit(&mut last_face, &mut |s, f, _| {
        faces[fill[s] as usize] = f as u32;
        fill[s] += 1;
    });
    slots.faces = faces;
    slots.start = count;
    Ok(slots)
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
    fn cube_without_normals_is_flat_with_s_off() {
        for smoothing in ["s off\n", "s 0\n"] {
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

    fn with(text: &str, mode: NormalMode, crease_angle: f64) -> ObjMesh {
        let options = NormalOptions { mode, crease_angle };
        load_from_str_with_options(text, Path::new("dir/test.obj"), &|_| None, &options).unwrap()
    }

    /// An icosahedron (the faceted icosphere of issue 11), counter-clockwise outward, with
    /// `header` before its faces. With `seams`, every face has its own copies of its three
    /// vertices, as an exporter writes a mesh cut along UV seams.
    fn icosphere(header: &str, seams: bool) -> String {
        let phi = (1.0 + 5f64.sqrt()) / 2.0;
        let mut v = Vec::new();
        for a in [-1.0, 1.0] {
            for b in [-phi, phi] {
                v.push(DVec3::new(0.0, a, b));
                v.push(DVec3::new(a, b, 0.0));
                v.push(DVec3::new(b, 0.0, a));
            }
        }
        // The faces are the triples of mutually adjacent vertices (edge length 2).
        let adjacent = |i: usize, j: usize| ((v[i] - v[j]).length() - 2.0).abs() < 1e-9;
        let mut faces = Vec::new();
        for i in 0..12 {
            for j in i + 1..12 {
                for k in j + 1..12 {
                    if adjacent(i, j) && adjacent(j, k) && adjacent(i, k) {
                        let outward = (v[j] - v[i]).cross(v[k] - v[i]).dot(v[i]) > 0.0;
                        faces.push(if outward { [i, j, k] } else { [i, k, j] });
                    }
                }
            }
        }
        assert_eq!(faces.len(), 20);
        let line = |p: DVec3| format!("v {} {} {}\n", p.x, p.y, p.z);
        let mut text = String::new();
        if seams {
            text += header;
            for f in &faces {
                for &i in f {
                    text += &line(v[i]);
                }
                text += "f -3 -2 -1\n";
            }
        } else {
            for p in &v {
                text += &line(*p);
            }
            text += header;
            for f in &faces {
                text += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
            }
        }
        text
    }

    /// Every vertex normal points away from the centre: the icosahedron smoothed.
    fn assert_radial(mesh: &TriangleMesh) {
        for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
            assert!((*n - p.normalize()).length() < 1e-12, "{p}: {n}");
        }
    }

    /// Every vertex normal is its triangle's face normal.
    fn assert_faceted(mesh: &TriangleMesh) {
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
            let face = (b - a).cross(c - a).normalize();
            for &i in t {
                assert!((mesh.normals[i as usize] - face).length() < 1e-12);
            }
        }
    }

    #[test]
    fn issue_11_a_file_without_s_lines_is_smooth_under_auto() {
        let m = obj(&icosphere("", false)).unwrap();
        assert_eq!(m.mesh.positions.len(), 12, "one vertex per point");
        assert_radial(&m.mesh);
        assert_ccw_outward(&m.mesh);
        // `s off` and `s 0` are flat, as written.
        for header in ["s off\n", "s 0\n"] {
            let m = obj(&icosphere(header, false)).unwrap();
            assert_eq!(m.mesh.positions.len(), 60);
            assert_faceted(&m.mesh);
        }
        // "smooth" ignores the s lines; "flat" ignores their absence.
        assert_radial(&with(&icosphere("s off\n", false), NormalMode::Smooth, 180.0).mesh);
        assert_faceted(&with(&icosphere("", false), NormalMode::Flat, 180.0).mesh);
    }

    #[test]
    fn issue_11_seams_that_duplicate_positions_still_smooth() {
        let text = icosphere("", true);
        assert_eq!(
            text.matches("\nv ").count() + 1,
            60,
            "three copies per face"
        );
        let m = obj(&text).unwrap();
        assert_eq!(
            m.mesh.positions.len(),
            12,
            "copies at one point are one vertex"
        );
        assert_radial(&m.mesh);
    }

    #[test]
    fn issue_11_crease_angle_keeps_a_cubes_edges() {
        for crease in [0.0, 30.0, 89.0] {
            let m = with(&cube("", false), NormalMode::Auto, crease);
            assert_eq!(m.mesh.positions.len(), 24, "crease {crease}");
            for (p, n) in m.mesh.positions.iter().zip(&m.mesh.normals) {
                assert_eq!(n.abs().max_element(), 1.0, "an exact axis");
                assert_eq!(p.dot(*n), 1.0, "the face's own normal");
            }
        }
        // 90 degrees between faces: a crease of 90 or more smooths them.
        for crease in [90.5, 180.0] {
            let m = with(&cube("", false), NormalMode::Auto, crease);
            assert_eq!(m.mesh.positions.len(), 8);
            assert_radial(&m.mesh);
        }
        // With several smoothing groups too: the top alone in `s 2` and the rest in `s 1`
        // with a crease of 30 are all flat.
        let mut text = format!("{CUBE_POSITIONS}s 1\n");
        for (i, f) in CUBE_FACES.iter().enumerate() {
            text += if i == 3 { "s 2\n" } else { "" };
            text += &format!("f {} {} {} {}\n", f[0], f[1], f[2], f[3]);
            text += if i == 3 { "s 1\n" } else { "" };
        }
        let m = with(&text, NormalMode::Auto, 30.0);
        for (p, n) in m.mesh.positions.iter().zip(&m.mesh.normals) {
            assert_eq!(p.dot(*n), 1.0);
        }
    }

    #[test]
    fn crease_angle_smooths_a_curve_and_keeps_its_edge() {
        // A half cylinder of 8 quads (22.5 degrees apart) closed by a flat base: at 30 degrees the
        // curve is smooth and the base's edges, at 78.75 degrees, are not.
        let mut text = String::new();
        for i in 0..=8 {
            let a = std::f64::consts::PI * i as f64 / 8.0;
            for z in [0.0, 1.0] {
                text += &format!("v {} {} {z}\n", a.cos(), a.sin());
            }
        }
        for i in 0..8 {
            let (a, b) = (2 * i + 1, 2 * i + 3);
            text += &format!("f {a} {b} {} {}\n", b + 1, a + 1);
        }
        text += "f 1 2 18 17\n";
        let m = with(&text, NormalMode::Auto, 30.0);
        for t in &m.mesh.triangles {
            let [a, b, c] = t.map(|i| m.mesh.positions[i as usize]);
            let base = [a, b, c].iter().all(|p| p.y.abs() < 1e-9);
            for &i in t {
                let (p, n) = (m.mesh.positions[i as usize], m.mesh.normals[i as usize]);
                if base {
                    assert!((n - DVec3::NEG_Y).length() < 1e-12, "the base is flat");
                } else if p.y.abs() > 1e-9 {
                    // Inside the curve: the cylinder's own normal.
                    assert!((n - DVec3::new(p.x, p.y, 0.0)).length() < 1e-12, "{p}: {n}");
                } else {
                    // At the base's edge the curve has only its one neighbour quad.
                    assert!(n.y > 0.0 && n.y < 0.3, "{p}: {n}");
                }
            }
        }
    }

    #[test]
    fn vn_wins_in_every_mode() {
        for mode in [NormalMode::Auto, NormalMode::Smooth, NormalMode::Flat] {
            for crease in [30.0, 180.0] {
                let m = with(&cube("s 1\n", true), mode, crease);
                assert_eq!(m.mesh.positions.len(), 24);
                for (p, n) in m.mesh.positions.iter().zip(&m.mesh.normals) {
                    assert_eq!(p.dot(*n), 1.0, "{mode:?} {crease}");
                }
            }
        }
    }

    #[test]
    fn each_object_smooths_alone_without_s_lines() {
        // Two quads meeting at a right angle along x = 1, in one object and in two.
        let quads = "v 0 0 0\nv 1 0 0\nv 1 0 -1\nv 0 0 -1\nv 1 -1 0\nv 1 -1 -1\n";
        let faces = ["f 1 2 3 4\n", "f 2 5 6 3\n"];
        let one = obj(&format!("{quads}{}{}", faces[0], faces[1])).unwrap();
        assert_eq!(
            one.mesh.positions.len(),
            6,
            "smoothed along the shared edge"
        );
        let two = obj(&format!("{quads}o a\n{}o b\n{}", faces[0], faces[1])).unwrap();
        assert_eq!(two.mesh.positions.len(), 8, "each object alone");
        assert_faceted(&two.mesh);
    }

    #[test]
    fn crease_angles_at_a_vertex_of_very_many_faces_are_refused_at_its_line() {
        // A fan of 20,000 triangles around vertex 1: 4e8 face pairs to compare.
        let n = 20_000;
        let mut text = String::from("# fan\nv 0 0 0\n");
        for i in 0..=n {
            let a = std::f64::consts::TAU * i as f64 / (n as f64 + 1.0);
            text += &format!("v {} {} {}\n", a.cos(), a.sin(), 0.1 * (i % 2) as f64);
        }
        for i in 0..n {
            text += &format!("f 1 {} {}\n", i + 2, i + 3);
        }
        let options = NormalOptions {
            mode: NormalMode::Auto,
            crease_angle: 45.0,
        };
        let e = load_from_str_with_options(&text, Path::new("dir/test.obj"), &|_| None, &options)
            .unwrap_err();
        assert_eq!(e.line, Some(n + 4), "the first face at that vertex: {e}");
        assert!(e.message.contains("shared by 20000 faces"), "{e}");
        assert!(e.message.contains("crease_angle = 180"), "{e}");
        assert_eq!(obj(&text).unwrap().mesh.triangles.len(), n);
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
