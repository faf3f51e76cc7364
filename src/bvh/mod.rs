//! The BVH over the traced world, built on the CPU and flattened to what
//! `shaders/include/bvh.glsl` reads. Knows nothing of Vulkan: it is tested without a device.
//!
//! The tree is obvhs's: PLOC with reinsertion, collapsed into the compressed eight-wide layout of
//! Ylitie, Karras and Laine (2017), whose 80-byte nodes halve the node visits of a binary tree;
//! a large tree's collapse runs on every core, a subtree a thread (split.rs). A scene of
//! [`MORTON_MIN`] primitives or more gets lampa's own faster build instead, into the same layout:
//! a Morton-order tree (morton.rs) collapsed greedily (collapse.rs), its big arrays on huge
//! pages (pages.rs). lampa adds what the GPU needs around either:
//! - Coordinates are relative to the camera eye (as the raster pass), rounded once to `f32`, so
//!   a scene far from the origin keeps its precision near the camera.
//! - Boxes are conservative in `f32`: widened past their rounding, so a ray that meets a
//!   primitive always meets every box above it.
//! - Primitives are stored in leaf order (a leaf's primitives are consecutive), 64 bytes each,
//!   holding exactly what the intersection test reads: a triangle's three corners, a sphere's
//!   world-to-unit matrix, a rectangle's plane and dual axes (in a tree with triangles, a
//!   rectangle is its two triangles instead: `Traced` below). Shading normals sit in a second
//!   array, read only for the closest hit.

mod collapse;
mod morton;
mod pages;
pub mod primitive;
mod split;
pub mod traverse;

pub use primitive::{primitives, primitives_with, Primitive};

use bytemuck::{Pod, Zeroable};
use glam::{DMat3, DVec3, Vec3A};
use obvhs::aabb::Aabb;
use obvhs::cwbvh::node::CwBvhNode;
use obvhs::BvhBuildParams;
use rayon::prelude::*;
use std::time::Instant;

/// Primitive kinds, in the top two bits of a primitive's header word (bvh.glsl's `PRIM_*`).
pub const PRIM_TRIANGLE: u32 = 0;
/// Header kind of a sphere: rows 0-2 hold its world-to-unit-sphere matrix.
pub const PRIM_SPHERE: u32 = 1;
/// Header kind of a rectangle: centre, normal and dual axes.
pub const PRIM_RECTANGLE: u32 = 2;
/// The header's low 30 bits hold the GPU material index.
pub const MATERIAL_MASK: u32 = (1 << 30) - 1;

/// The deepest tree the GPU traversal's stack holds (bvh.glsl's `BVH_STACK_SIZE`). An eight-wide
/// tree of 2^25 triangles (the scene cap) is about 9 levels deep when balanced; 32 leaves room
/// for very unbalanced trees, and a deeper one is refused before upload rather than traversed
/// wrong.
pub const STACK_SIZE: u32 = 32;

/// The most groups a walk's stack holds in a tree `depth` levels deep (at least one): a walk
/// pushes a node's other hit children only as it goes down to one of its inner children, so the
/// stack holds at most one group for each level above the deepest (the root is level 1).
/// bvh.glsl's stack (`BVH_STACK_SIZE`, the plan's `bvh_stack_size`) is at least this big, and the
/// CPU twin ([`traverse`]) checks every push against it.
pub fn stack_entries(depth: u32) -> u32 {
    depth.saturating_sub(1).max(1)
}

/// The most nodes a tree may have for bvh.glsl's one-word stack entries (`BVH_SMALL`): every node
/// index then fits the entry's 16 bits. About half a million triangles' worth of tree.
pub const SMALL_NODES: usize = 1 << 16;

/// One primitive as bvh.glsl reads it: four vec4 rows; `rows[3][3]`'s bits are the header
/// (`kind << 30 | material`).
/// - triangle: rows 0-2 the corners (xyz), camera-relative, and the header again in `rows[0][3]`:
///   a closest hit in a tree of triangles alone reads it there, with the corner it fetches
///   anyway (bvh.glsl's `scene_closest`);
/// - sphere: rows 0-2 the world-to-unit-sphere matrix `[W | w]` on camera-relative points;
/// - rectangle: row 0 the centre, row 1 the unit normal, rows 2-3 the dual axes `du`, `dv`
///   (a point `p` is inside when `|du.(p-c)| <= 1` and `|dv.(p-c)| <= 1`).
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct GpuPrimitive {
    /// The four rows, laid out as bvh.glsl reads them (see the type's description).
    pub rows: [[f32; 4]; 4],
}

/// The root's bounds as bvh.glsl's `BvhRoot` block reads them: the union of the root node's
/// children in the node's own quantised frame, one step wider on each side. A ray that misses it
/// misses every child of the root (the same slab arithmetic on planes no nearer, so no child's
/// entry is earlier nor its exit later), so the walk may skip the tree without changing a hit;
/// the step absorbs a compiler's different contraction of the two tests into FMAs. Where no lane
/// of a batch meets it, a driver that branches over code no lane needs (Mesa 25's lavapipe, GPUs)
/// skips the whole walk, as for the bunny scene's rays that pass beside the bunny (bvh.glsl's
/// `bvh_root_met` has the numbers).
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct GpuRootBox {
    /// xyz: the root node's origin `p`.
    pub origin: [f32; 4],
    /// xyz: the root node's scale per axis, `2^(e - 127)`.
    pub scale: [f32; 4],
    /// xyz: the smallest quantised plane of any child, less one.
    pub lo: [f32; 4],
    /// xyz: the largest quantised plane of any child, plus one.
    pub hi: [f32; 4],
    /// The root node itself, its five texels as `bvh_nodes` holds them: the walk tests the root
    /// from the first two (its bases, exponents, inner mask and meta bytes) and [`Self::planes`],
    /// which the kernel loads once, before its loops (bvh.glsl's `bvh_walk`).
    pub node: [[u32; 4]; 5],
    /// The root's quantised child planes as floats (exactly: bytes), four children a vec4:
    /// `planes[4 * axis + 2 * side + half]` holds children `4 * half .. 4 * half + 3`'s minimum
    /// (`side` 0) or maximum (1) on `axis`. The root's test reads them rather than take its
    /// node's bytes apart (bvh.glsl's `bvh_root_hits`).
    pub planes: [[f32; 4]; 12],
}

impl GpuRootBox {
    /// The box of `node` (the root); one no ray meets where the node has no child.
    pub fn of(node: &CwBvhNode) -> GpuRootBox {
        let texels: [[u32; 4]; 5] = bytemuck::cast(*node);
        let mut planes = [[0.0f32; 4]; 12];
        let sides = [
            [node.child_min_x, node.child_max_x],
            [node.child_min_y, node.child_max_y],
            [node.child_min_z, node.child_max_z],
        ];
        for (axis, sides) in sides.iter().enumerate() {
            for (side, bytes) in sides.iter().enumerate() {
                for half in 0..2 {
                    planes[4 * axis + 2 * side + half] =
                        std::array::from_fn(|c| f32::from(bytes[4 * half + c]));
                }
            }
        }
        let children = (0..8).filter(|&i| node.child_meta[i] != 0);
        let (mut lo, mut hi) = ([255u8; 3], [0u8; 3]);
        for i in children {
            let mins = [
                node.child_min_x[i],
                node.child_min_y[i],
                node.child_min_z[i],
            ];
            let maxs = [
                node.child_max_x[i],
                node.child_max_y[i],
                node.child_max_z[i],
            ];
            for a in 0..3 {
                lo[a] = lo[a].min(mins[a]);
                hi[a] = hi[a].max(maxs[a]);
            }
        }
        if (0..3).any(|a| lo[a] > hi[a]) {
            // Planes at infinity, the near one beyond the far one whatever the ray's direction
            // (its reciprocal is finite and non-zero): met by none, with no NaN.
            return GpuRootBox {
                origin: [0.0; 4],
                scale: [1.0, 1.0, 1.0, 0.0],
                lo: [f32::INFINITY, f32::INFINITY, f32::INFINITY, 0.0],
                hi: [f32::NEG_INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY, 0.0],
                node: texels,
                planes,
            };
        }
        let scale = |e: u8| f32::from_bits(u32::from(e) << 23);
        let widen = |q: [u8; 3], by: f32| q.map(|q| f32::from(q) + by);
        let [lx, ly, lz] = widen(lo, -1.0);
        let [hx, hy, hz] = widen(hi, 1.0);
        GpuRootBox {
            origin: [node.p.x, node.p.y, node.p.z, 0.0],
            scale: [scale(node.e[0]), scale(node.e[1]), scale(node.e[2]), 0.0],
            lo: [lx, ly, lz, 0.0],
            hi: [hx, hy, hz, 0.0],
            node: texels,
            planes,
        }
    }
}

impl GpuPrimitive {
    /// The header word (`kind << 30 | material`), stored as the bits of `rows[3][3]`.
    pub fn header(&self) -> u32 {
        self.rows[3][3].to_bits()
    }
    /// The primitive's kind: one of the `PRIM_*` constants.
    pub fn kind(&self) -> u32 {
        self.header() >> 30
    }
    /// The GPU material index (the header's low 30 bits).
    pub fn material(&self) -> u32 {
        self.header() & MATERIAL_MASK
    }
    fn row(&self, i: usize) -> DVec3 {
        DVec3::new(
            self.rows[i][0] as f64,
            self.rows[i][1] as f64,
            self.rows[i][2] as f64,
        )
    }
}

/// A triangle's three unit shading normals (xyz of each row); zero for other primitives.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct GpuNormals {
    /// Row `i`'s xyz is the unit shading normal of corner `i`; w is padding.
    pub rows: [[f32; 4]; 3],
}

/// obvhs's presets, from the fastest build to the best tree.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// A Morton-order binary tree collapsed greedily (morton.rs, collapse.rs): lampa's build for
    /// large meshes, several times faster than obvhs's fastest, with a costlier tree.
    Morton,
    /// obvhs's fastest build: the quickest tree to build, the most expensive to traverse.
    Fastest,
    /// obvhs's very fast build.
    VeryFast,
    /// obvhs's fast build: lampa's default for mid-sized scenes ([`DEFAULT_PRESET`]).
    Fast,
    /// obvhs's medium build.
    Medium,
    /// obvhs's slow build.
    Slow,
    /// obvhs's slowest build: the best tree by SAH cost; lampa's for small scenes
    /// ([`BEST_TREE_MAX`]).
    VerySlow,
}

impl Preset {
    /// Every preset, fastest build first: what the `bvh` bench sweeps.
    pub const ALL: [Preset; 7] = [
        Preset::Morton,
        Preset::Fastest,
        Preset::VeryFast,
        Preset::Fast,
        Preset::Medium,
        Preset::Slow,
        Preset::VerySlow,
    ];

    /// The preset's snake_case name, as reports and the bench print it.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Morton => "morton",
            Preset::Fastest => "fastest",
            Preset::VeryFast => "very_fast",
            Preset::Fast => "fast",
            Preset::Medium => "medium",
            Preset::Slow => "slow",
            Preset::VerySlow => "very_slow",
        }
    }

    /// obvhs's build parameters; None for lampa's own build.
    fn params(self) -> Option<BvhBuildParams> {
        Some(match self {
            Preset::Morton => return None,
            Preset::Fastest => BvhBuildParams::fastest_build(),
            Preset::VeryFast => BvhBuildParams::very_fast_build(),
            Preset::Fast => BvhBuildParams::fast_build(),
            Preset::Medium => BvhBuildParams::medium_build(),
            Preset::Slow => BvhBuildParams::slow_build(),
            Preset::VerySlow => BvhBuildParams::very_slow_build(),
        })
    }
}

/// The preset lampa builds with from [`BEST_TREE_MAX`] to [`MORTON_MIN`] primitives: see the
/// `bvh` bench for the build rate, SAH cost and work per ray of each.
pub const DEFAULT_PRESET: Preset = Preset::Fast;

/// Below this many traced primitives the plan builds obvhs's best tree ([`Preset::VerySlow`]),
/// whose build then costs a few milliseconds more than [`DEFAULT_PRESET`]'s, fewer than its walk
/// saves in one frame (a camera move rebuilds the tree, so a frame may pay for a build). `lampa
/// bench --no-encode`, trace pass min of six or five alternating runs against `fast`, and
/// `bvh_build_ms`: the 3,676-primitive bunny scene 72.0 -> 67.6 ms for 4.6 -> 6.2 ms of build;
/// with the bunny Loop-subdivided once (14,698) 81.0 -> 77.3 ms for 16 -> 24 ms of build, where
/// `fast` stays. `slow` and `medium` walked no faster than `fast` on either.
pub const BEST_TREE_MAX: usize = 1 << 13;

/// From this many traced primitives the plan builds with [`Preset::Morton`] ([`preset_for`]).
/// Its build is 2.5-4x faster. On the 3,676-primitive bunny scene its tree costs a little more
/// to walk (the `bvh` bench: 6% more nodes and 6% fewer primitives per ray than in the `fast`
/// tree; SAH cost 2.87 against 2.79 with the floor a rectangle, 3.31 against 3.24 with it two
/// triangles, as a tree holds it beside triangles), but on the same scene with the bunny
/// Loop-subdivided to 58,786 primitives the GPU walked it faster: `lampa bench --frames 10
/// --no-encode`, six alternating runs, trace pass 124-131 ms against `fast`'s 136-145 ms, build
/// 12-15 ms against 28-64 ms. Hence 2^15, between the two (the room in hybrid mode, 18k, stays
/// with `fast`).
pub const MORTON_MIN: usize = 1 << 15;

/// The preset the plan builds a scene of `primitives` traced primitives with.
pub fn preset_for(primitives: usize) -> Preset {
    if primitives >= MORTON_MIN {
        Preset::Morton
    } else if primitives >= BEST_TREE_MAX {
        DEFAULT_PRESET
    } else {
        Preset::VerySlow
    }
}

/// Why a scene's BVH cannot be handed to the GPU traversal.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BvhError {
    /// The tree is deeper than [`STACK_SIZE`].
    #[error(
        "the scene's BVH is {depth} levels deep, deeper than the GPU traversal's stack of \
         {STACK_SIZE}: the geometry is degenerate (many coincident or nested primitives)"
    )]
    TooDeep {
        /// Levels of the built tree.
        depth: u32,
    },
    #[error("the scene has {0} traced primitives, more than the GPU's 32-bit indices can address")]
    /// More primitives (the count) than a `u32` index addresses.
    TooMany(usize),
    /// The traced geometry's box, relative to the eye, has a surface area past what the `f32`
    /// build can sum ([`MAX_HALF_AREA`]).
    #[error(
        "the traced scene spans {extent:.3e} units from corner to corner around the camera eye, \
         more than the f32 BVH build can measure (its box's surface area must stay well within \
         f32, about {limit:.1e} units a side): scale the scene down, or render it in raster mode"
    )]
    TooLarge {
        /// The length of the box's diagonal.
        extent: f64,
        /// The side of a cube whose half area is [`MAX_HALF_AREA`].
        limit: f64,
    },
}

/// The largest half surface area (`dx dy + dy dz + dz dx`) of the traced geometry's box that
/// [`build`] takes: f32::MAX / 2^8. obvhs measures boxes by their area in `f32` and adds areas
/// along the tree; past f32::MAX the sums are infinite, the costs NaN, and its CWBVH conversion
/// indexed out of bounds (a panic, measured for the precision study's scene scaled by 1e19:
/// the root's area about 1e40). 2^8 leaves room for sums of many areas at or below the root's.
pub const MAX_HALF_AREA: f64 = f32::MAX as f64 / 256.0;

/// The flattened BVH: what the trace pass uploads.
#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    /// CWBVH8 nodes, root first; at least one (an empty scene has a node with no children).
    pub nodes: Vec<CwBvhNode>,
    /// In leaf order; at least one entry (a zeroed one for an empty scene, never referenced).
    pub primitives: Vec<GpuPrimitive>,
    /// Per entry of `primitives`.
    pub normals: Vec<GpuNormals>,
    /// Per entry of `primitives`, its index in the list the tree was built from.
    pub source: Vec<u32>,
    /// Node levels from the root to the deepest leaf's node (1 for a single node).
    pub depth: u32,
    /// `Some` for a scene of at most [`LIST_LIMIT`] primitives ([`build_list`]): no tree (`nodes`
    /// is one empty root), the primitives in kind order, and how many of each kind, indexed by
    /// `PRIM_*`; every ray tests them all in turn.
    pub list: Option<[u32; 3]>,
    /// `Some` for a tree with a list beside it ([`build_with_list_beside`]): the first records,
    /// how many of each kind, indexed by `PRIM_*`, are tested by every ray before it walks the
    /// tree, which holds the rest.
    pub beside: Option<[u32; 3]>,
    /// Surface-area cost of the tree, see [`sah_cost`].
    pub sah_cost: f64,
    /// The preset that built the tree; None for a list ([`build_list`]).
    pub preset: Option<Preset>,
    /// Wall time of the whole build, from primitives to GPU layout.
    pub build_ms: f64,
}

impl Bvh {
    /// Whether the scene has no traced primitive (the tree is then a single empty root).
    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }
    /// The root's bounds for bvh.glsl's `BvhRoot` block ([`GpuRootBox`]).
    pub fn root_box(&self) -> GpuRootBox {
        GpuRootBox::of(&self.nodes[0])
    }
    /// Whether every node index fits bvh.glsl's one-word stack entry (`BVH_SMALL`).
    pub fn small(&self) -> bool {
        self.nodes.len() <= SMALL_NODES
    }
    /// Whether some primitive is of `kind` (one of the `PRIM_*` constants).
    pub fn has_kind(&self, kind: u32) -> bool {
        !self.is_empty() && self.primitives.iter().any(|p| p.kind() == kind)
    }
    /// The records tested in turn by every ray, how many of each kind: the whole list of a list
    /// scene, the list beside a tree, or none.
    pub fn listed(&self) -> [u32; 3] {
        self.list.or(self.beside).unwrap_or_default()
    }
    /// Whether some primitive is of `kind`, leaving out the list beside a tree: what the tree
    /// holds, or a list scene's whole list.
    pub fn tree_has_kind(&self, kind: u32) -> bool {
        let beside: u32 = self.beside.unwrap_or_default().iter().sum();
        !self.is_empty()
            && self.primitives[beside as usize..]
                .iter()
                .any(|p| p.kind() == kind)
    }
    /// Bytes of the three GPU arrays together.
    pub fn gpu_bytes(&self) -> u64 {
        (std::mem::size_of_val(self.nodes.as_slice())
            + std::mem::size_of_val(self.primitives.as_slice())
            + std::mem::size_of_val(self.normals.as_slice())) as u64
    }
}

/// Rounds a box outwards to `f32` with a margin of 2^-20 of its largest coordinate: far more than
/// the half-ulp of rounding (2^-24) and the few ulps a slab test in `f32` can be off by, so the box
/// encloses the primitive as the shader intersects it.
fn conservative(lo: DVec3, hi: DVec3) -> Aabb {
    let magnitude = lo.abs().max(hi.abs()).max_element();
    let pad = magnitude * (1.0 / 1048576.0) + f64::from(f32::MIN_POSITIVE);
    Aabb::new(
        Vec3A::from((lo - pad).as_vec3()),
        Vec3A::from((hi + pad).as_vec3()),
    )
}

fn row(v: DVec3, w: f32) -> [f32; 4] {
    let v = v.as_vec3();
    [v.x, v.y, v.z, w]
}

/// A primitive's conservative box, camera-relative: for a triangle, the box of its corners as
/// [`record`] rounds them, the corners the shader intersects.
fn gpu_box(p: &Primitive, eye: DVec3) -> Aabb {
    match p {
        Primitive::Triangle { positions, .. } => {
            let corners = positions.map(|q| (q - eye).as_vec3().as_dvec3());
            conservative(
                corners[0].min(corners[1]).min(corners[2]),
                corners[0].max(corners[1]).max(corners[2]),
            )
        }
        _ => {
            let (lo, hi) = p.bounds();
            conservative(lo - eye, hi - eye)
        }
    }
}

/// A primitive's GPU record and normals, camera-relative.
fn record(p: &Primitive, eye: DVec3, gpu_material: &[u32]) -> (GpuPrimitive, GpuNormals) {
    let material = gpu_material
        .get(p.material() as usize)
        .copied()
        .unwrap_or(0)
        & MATERIAL_MASK;
    let header = |kind: u32| f32::from_bits(kind << 30 | material);
    match p {
        Primitive::Triangle {
            positions, normals, ..
        } => {
            let corners = positions.map(|q| (q - eye).as_vec3().as_dvec3());
            let record = GpuPrimitive {
                rows: [
                    row(corners[0], header(PRIM_TRIANGLE)),
                    row(corners[1], 0.0),
                    row(corners[2], 0.0),
                    [0.0, 0.0, 0.0, header(PRIM_TRIANGLE)],
                ],
            };
            let n = GpuNormals {
                rows: normals.map(|n| row(n, 0.0)),
            };
            (record, n)
        }
        Primitive::Sphere { unit_to_world, .. } => {
            // Moved to the eye before it is inverted: W eye + t (the world inverse's offset on
            // camera-relative points) cancels two numbers the size of the sphere's distance from
            // the origin, which left spheres 1e12 units off the origin 1e-4 of their radius
            // astray (the precision study); centre - eye first cancels nothing the scene needs.
            let relative = glam::DMat4::from_translation(-eye) * *unit_to_world;
            let to_unit = relative.inverse();
            let w = DMat3::from_mat4(to_unit);
            let offset = to_unit.w_axis.truncate();
            let rows_of_w = w.transpose();
            let record = GpuPrimitive {
                rows: [
                    row(rows_of_w.x_axis, offset.x as f32),
                    row(rows_of_w.y_axis, offset.y as f32),
                    row(rows_of_w.z_axis, offset.z as f32),
                    [0.0, 0.0, 0.0, header(PRIM_SPHERE)],
                ],
            };
            (record, GpuNormals::default())
        }
        Primitive::Rectangle {
            center,
            half_u,
            half_v,
            normal,
            ..
        } => {
            let n = half_u.cross(*half_v);
            let n2 = n.length_squared();
            let du = half_v.cross(n) / n2;
            let dv = n.cross(*half_u) / n2;
            let record = GpuPrimitive {
                rows: [
                    row(*center - eye, 0.0),
                    row(*normal, 0.0),
                    row(du, 0.0),
                    row(dv, header(PRIM_RECTANGLE)),
                ],
            };
            (record, GpuNormals::default())
        }
    }
}

/// The nine words of a list record that do not move with the camera, in the order the trace
/// kernels take them (shaders/include/bvh_list_rows.glsl): a sphere's linear map (the xyz of its
/// three rows), a rectangle's normal and edge duals (the xyz of rows 1 to 3); none for a
/// triangle, whose corners are all camera-relative. The rest of a record, and the header, are
/// read from the list's buffer.
pub fn list_eye_free_words(p: &GpuPrimitive) -> Vec<f32> {
    let rows: &[[f32; 4]] = match p.kind() {
        PRIM_SPHERE => &p.rows[0..3],
        PRIM_RECTANGLE => &p.rows[1..4],
        _ => &[],
    };
    rows.iter().flat_map(|r| [r[0], r[1], r[2]]).collect()
}

/// Builds the tree over `primitives` with coordinates relative to `eye`; `gpu_material` maps a
/// scene material index to the GPU's (the renderer uploads only the materials in use).
pub fn build(
    primitives: &[Primitive],
    eye: DVec3,
    gpu_material: &[u32],
    preset: Preset,
) -> Result<Bvh, BvhError> {
    build_tree(primitives, eye, gpu_material, preset, 0)
}

/// As [`build`], with the rectangles in a list beside the tree of triangles where there are at
/// most `limit` of them ([`Bvh::beside`]; a `limit` past [`BESIDE_LIMIT`] counts as that),
/// rather than in it as triangle pairs.
pub fn build_with_list_beside(
    primitives: &[Primitive],
    eye: DVec3,
    gpu_material: &[u32],
    preset: Preset,
    limit: usize,
) -> Result<Bvh, BvhError> {
    build_tree(
        primitives,
        eye,
        gpu_material,
        preset,
        limit.min(BESIDE_LIMIT),
    )
}

fn build_tree(
    primitives: &[Primitive],
    eye: DVec3,
    gpu_material: &[u32],
    preset: Preset,
    beside_limit: usize,
) -> Result<Bvh, BvhError> {
    let start = Instant::now();
    let traced = Traced::new(primitives, beside_limit);
    if u32::try_from(traced.len()).is_err() {
        return Err(BvhError::TooMany(traced.len()));
    }
    if primitives.is_empty() {
        return Ok(Bvh {
            nodes: vec![CwBvhNode::zeroed()],
            primitives: vec![GpuPrimitive::zeroed()],
            normals: vec![GpuNormals::zeroed()],
            source: Vec::new(),
            depth: 1,
            list: None,
            beside: None,
            sah_cost: 0.0,
            preset: Some(preset),
            build_ms: start.elapsed().as_secs_f64() * 1e3,
        });
    }
    // The boxes first and the records later, straight into leaf order: flattening everything up
    // front and reordering it after wrote (and first touched) 144 more bytes per primitive.
    let mut boxes: Vec<Aabb> = pages::with_capacity(traced.len());
    (0..traced.len())
        .into_par_iter()
        .map(|j| gpu_box(&traced.get(j), eye))
        .collect_into_vec(&mut boxes);
    // The list beside the tree is refused as a tree's records are.
    let listed: Vec<Aabb> = traced
        .beside
        .iter()
        .map(|&i| gpu_box(&primitives[i as usize], eye))
        .collect();
    check_extent_with(&boxes, &listed)?;
    let tree = match preset.params() {
        // obvhs's build_cwbvh, with the conversion to the eight-wide layout on every core
        // (split.rs).
        Some(params) => {
            let bvh2 = binary_tree(&boxes, &params);
            drop(boxes);
            let max_prims = params.max_prims_per_leaf.clamp(1, 3);
            split::to_cwbvh(&bvh2, max_prims)
        }
        // lampa's: a Morton-order tree (morton.rs) collapsed greedily (collapse.rs).
        None => {
            let tree = morton::binary_tree(&boxes);
            drop(boxes);
            collapse::collapse(&tree, 3)
        }
    };
    let source = tree.primitive_indices;
    let beside = traced.beside.len();
    let mut records: Vec<GpuPrimitive> = pages::with_capacity(beside + source.len());
    let mut normals: Vec<GpuNormals> = pages::with_capacity(beside + source.len());
    // The tree's depth and cost (one thread) beside the records (the others), the list's first.
    let ((depth, sah_cost), ()) = rayon::join(
        || (depth(&tree.nodes, 0), sah_cost(&tree.nodes)),
        || {
            traced
                .beside
                .par_iter()
                .map(|&i| record(&primitives[i as usize], eye, gpu_material))
                .chain(source.par_iter().enumerate().map(|(k, &i)| {
                    // Leaf order jumps around the scene's list: the primitive a few records ahead is
                    // asked for now, so its cache misses overlap this one's work.
                    if let Some(&ahead) = source.get(k + PREFETCH_AHEAD) {
                        prefetch(&primitives[traced.origin(ahead as usize) as usize]);
                    }
                    record(&traced.get(i as usize), eye, gpu_material)
                }))
                .unzip_into_vecs(&mut records, &mut normals)
        },
    );
    if depth > STACK_SIZE {
        return Err(BvhError::TooDeep { depth });
    }
    let mut nodes = tree.nodes;
    let source = if traced.beside.is_empty() {
        if traced.seconds.is_empty() {
            source
        } else {
            source.iter().map(|&j| traced.origin(j as usize)).collect()
        }
    } else {
        // The tree's leaves come after the list's records.
        for node in &mut nodes {
            node.primitive_base_idx += beside as u32;
        }
        traced
            .beside
            .iter()
            .copied()
            .chain(source.iter().map(|&j| traced.origin(j as usize)))
            .collect()
    };
    Ok(Bvh {
        nodes,
        primitives: records,
        normals,
        source,
        depth,
        list: None,
        beside: (beside > 0).then_some([0, 0, beside as u32]),
        sah_cost,
        preset: Some(preset),
        build_ms: start.elapsed().as_secs_f64() * 1e3,
    })
}

/// The primitives a tree is built over. Where there are triangles, each rectangle is traced as
/// the two triangles it is made of (the same points, so the same hits) and the tree holds one
/// kind fewer: llvmpipe runs every kind's intersection routine, masked, wherever a subgroup's
/// lanes test primitives of different kinds, and with one kind left bvh.glsl reads no header to
/// tell them apart (the bunny over its mirror floor: trace pass 100-102 -> 86-88 ms). A
/// rectangle's first triangle takes its place and its second comes after the scene's
/// primitives, so a mesh is neither copied nor moved. A list ([`build_list`]) keeps its
/// rectangles: each of its records is a step of its own, of a kind known when the pipeline is
/// built. So does a list beside the tree ([`build_with_list_beside`]): the tree then holds the
/// rest, in the scene's order.
struct Traced<'a> {
    scene: &'a [Primitive],
    /// The scene's indices of the rectangles, in order, when they are split; else empty.
    seconds: Vec<u32>,
    /// The scene's indices of the rectangles, in order, when they go in a list beside the tree
    /// (at most the build's limit, [`build_with_list_beside`]); else empty.
    beside: Vec<u32>,
    /// The scene's indices of the rest, in order, when `beside` is not empty: the tree's
    /// primitives.
    kept: Vec<u32>,
}

impl<'a> Traced<'a> {
    /// The rectangles go beside the tree where there are at most `beside_limit` (0: never).
    fn new(scene: &'a [Primitive], beside_limit: usize) -> Self {
        let triangles = scene
            .iter()
            .any(|p| matches!(p, Primitive::Triangle { .. }));
        let rectangles: Vec<u32> = if triangles {
            scene
                .iter()
                .enumerate()
                .filter(|(_, p)| matches!(p, Primitive::Rectangle { .. }))
                .map(|(i, _)| i as u32)
                .collect()
        } else {
            Vec::new()
        };
        if rectangles.is_empty() || rectangles.len() > beside_limit {
            return Traced {
                scene,
                seconds: rectangles,
                beside: Vec::new(),
                kept: Vec::new(),
            };
        }
        let kept = (0..scene.len() as u32)
            .filter(|&i| !matches!(scene[i as usize], Primitive::Rectangle { .. }))
            .collect();
        Traced {
            scene,
            seconds: Vec::new(),
            beside: rectangles,
            kept,
        }
    }

    fn len(&self) -> usize {
        if self.beside.is_empty() {
            self.scene.len() + self.seconds.len()
        } else {
            self.kept.len()
        }
    }

    /// The scene's index of primitive `j`.
    fn origin(&self, j: usize) -> u32 {
        if !self.beside.is_empty() {
            return self.kept[j];
        }
        match j.checked_sub(self.scene.len()) {
            Some(k) => self.seconds[k],
            None => j as u32,
        }
    }

    fn get(&self, j: usize) -> std::borrow::Cow<'a, Primitive> {
        if !self.beside.is_empty() {
            return std::borrow::Cow::Borrowed(&self.scene[self.kept[j] as usize]);
        }
        if self.seconds.is_empty() {
            return std::borrow::Cow::Borrowed(&self.scene[j]);
        }
        let (p, half) = match j.checked_sub(self.scene.len()) {
            Some(k) => (&self.scene[self.seconds[k] as usize], 1),
            None => (&self.scene[j], 0),
        };
        match p.rectangle_as_triangles() {
            Some(pair) => std::borrow::Cow::Owned(pair[half].clone()),
            None => std::borrow::Cow::Borrowed(p),
        }
    }
}

/// obvhs's binary tree over `boxes` (PLOC, then reinsertion), one primitive a leaf, as its
/// build_cwbvh makes it before the collapse.
fn binary_tree(boxes: &[Aabb], params: &BvhBuildParams) -> obvhs::bvh2::Bvh2 {
    let mut bvh2 = obvhs::ploc::PlocBuilder::with_capacity(boxes.len()).build(
        params.ploc_search_distance,
        boxes,
        (0..boxes.len() as u32).collect(),
        params.sort_precision,
        params.search_depth_threshold,
    );
    obvhs::bvh2::reinsertion::ReinsertionOptimizer::default().run(
        &mut bvh2,
        params.reinsertion_batch_ratio,
        None,
    );
    bvh2
}

/// How many records ahead [`build`] prefetches a primitive.
const PREFETCH_AHEAD: usize = 8;

/// Asks the CPU to bring `p`'s cache lines in; never faults, and changes nothing but timing.
fn prefetch(p: &Primitive) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let at = (p as *const Primitive).cast::<i8>();
        for line in (0..std::mem::size_of::<Primitive>()).step_by(64) {
            // SAFETY: SSE is in every x86_64 CPU, and a prefetch of any address is harmless;
            // these lie inside `p`.
            unsafe { _mm_prefetch(at.add(line), _MM_HINT_T0) };
        }
    }
}

/// Refuses geometry whose box is past what the f32 build can measure ([`MAX_HALF_AREA`]).
fn check_extent(boxes: &[Aabb]) -> Result<(), BvhError> {
    check_extent_with(boxes, &[])
}

/// [`check_extent`] of `boxes` and `more` together.
fn check_extent_with(boxes: &[Aabb], more: &[Aabb]) -> Result<(), BvhError> {
    let (lo, hi) = boxes
        .par_iter()
        .chain(more)
        .map(|b| (b.min.as_dvec3(), b.max.as_dvec3()))
        .reduce(
            || (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
            |a, b| (a.0.min(b.0), a.1.max(b.1)),
        );
    let d = hi - lo;
    let half_area = d.x * d.y + d.y * d.z + d.z * d.x;
    // NaN (a box with an infinite corner) is refused as well.
    if half_area.is_nan() || half_area > MAX_HALF_AREA {
        return Err(BvhError::TooLarge {
            extent: d.length(),
            limit: (MAX_HALF_AREA / 3.0).sqrt(),
        });
    }
    Ok(())
}

/// The most primitives for which the plan builds a list ([`build_list`]) rather than a tree: at
/// or below it, testing every primitive in turn costs a ray less than walking a tree on lavapipe
/// (no node fetches, no stack, and lanes that never diverge over which node comes next).
pub const LIST_LIMIT: usize = 16;

/// The most rectangles that go in a list beside a tree of triangles rather than into the tree as
/// triangle pairs ([`build_with_list_beside`]; raytrace mode's limit, hybrid mode's plan takes
/// fewer): each ray tests them in turn, from registers and constants (bvh.glsl's list walk),
/// before it walks the tree. A floor or a wall is met by most rays, and in the tree it cost them a
/// leaf's node visit and two triangles' fetches and tests.
pub const BESIDE_LIMIT: usize = 8;

/// The primitives as a flat list in kind order (triangles, spheres, rectangles), for a scene of
/// a few ([`LIST_LIMIT`]): the trace shader, specialised to the counts, tests each record in a step
/// of its own (its kind and index constants, its rows read from a uniform block), with no tree.
/// The records are [`build`]'s, and so are the refusals; no primitives give [`build`]'s empty
/// tree.
pub fn build_list(
    primitives: &[Primitive],
    eye: DVec3,
    gpu_material: &[u32],
) -> Result<Bvh, BvhError> {
    let start = Instant::now();
    if primitives.is_empty() {
        return build(primitives, eye, gpu_material, DEFAULT_PRESET);
    }
    if u32::try_from(primitives.len()).is_err() {
        return Err(BvhError::TooMany(primitives.len()));
    }
    let flat: Vec<(GpuPrimitive, GpuNormals)> = primitives
        .iter()
        .map(|p| record(p, eye, gpu_material))
        .collect();
    let boxes: Vec<Aabb> = primitives.iter().map(|p| gpu_box(p, eye)).collect();
    check_extent(&boxes)?;
    let mut source: Vec<u32> = (0..primitives.len() as u32).collect();
    // Stable: a kind's primitives keep the scene's order.
    source.sort_by_key(|&i| flat[i as usize].0.kind());
    let mut counts = [0u32; 3];
    for f in &flat {
        counts[f.0.kind() as usize] += 1;
    }
    Ok(Bvh {
        nodes: vec![CwBvhNode::zeroed()],
        primitives: source.iter().map(|&i| flat[i as usize].0).collect(),
        normals: source.iter().map(|&i| flat[i as usize].1).collect(),
        source,
        depth: 1,
        list: Some(counts),
        beside: None,
        // Every ray tests every primitive.
        sah_cost: primitives.len() as f64,
        preset: None,
        build_ms: start.elapsed().as_secs_f64() * 1e3,
    })
}

/// Whether child slot `i` of `node` is an inner node (its meta byte is in 24..32).
fn is_inner(node: &CwBvhNode, i: usize) -> bool {
    node.imask & (1 << i) != 0
}

fn depth(nodes: &[CwBvhNode], index: u32) -> u32 {
    let node = &nodes[index as usize];
    let mut deepest = 0;
    for i in 0..8 {
        if is_inner(node, i) {
            // Inner children are stored in slot order from child_base_idx.
            let child = node.child_base_idx + (u32::from(node.imask) & ((1 << i) - 1)).count_ones();
            deepest = deepest.max(depth(nodes, child));
        }
    }
    1 + deepest
}

/// The surface-area heuristic cost of a CWBVH8: the expected work of a ray that meets the root,
/// counting 1 per node visit (one test of up to eight child boxes) and 1 per primitive test, each
/// weighted by the probability that a random ray through the root's box meets the box that
/// leads to it (the ratio of surface areas).
pub fn sah_cost(nodes: &[CwBvhNode]) -> f64 {
    let root_area = f64::from(nodes[0].aabb().half_area());
    if root_area <= 0.0 {
        return 1.0;
    }
    let mut cost = 1.0;
    for node in nodes {
        for i in 0..8 {
            let meta = node.child_meta[i];
            if meta == 0 {
                continue;
            }
            let area = f64::from(node.child_aabb(i).half_area()) / root_area;
            cost += if is_inner(node, i) {
                area
            } else {
                area * f64::from((meta >> 5).count_ones())
            };
        }
    }
    cost
}

/// How far past its edges a rectangle's record is hit, as a fraction of its half sides (bvh.glsl's
/// `BVH_RECTANGLE_MARGIN`): walls that meet at an edge are two records, not triangles sharing
/// corners, and in `f32` a ray at the seam could miss both by a rounding and show the background
/// through it. 2^-18 is about 32 ulps of the edge coordinate: more than the few ulps the test's
/// products and sums are off by up to hits about 10 half sides away, and far below a pixel.
pub const RECTANGLE_MARGIN: f64 = 1.0 / 262144.0;

/// Nearest intersection of the ray `origin + t dir` (t in (0, t_max)) with one GPU primitive, in
/// double precision on the record's `f32` values: the oracle that the GPU traversal and
/// [`traverse`] are held to. Returns `t` and, for triangles, the barycentrics of corners 1 and 2.
pub fn intersect_f64(
    p: &GpuPrimitive,
    origin: DVec3,
    dir: DVec3,
    t_max: f64,
) -> Option<(f64, f64, f64)> {
    match p.kind() {
        PRIM_TRIANGLE => {
            let (a, b, c) = (p.row(0), p.row(1), p.row(2));
            let (e1, e2) = (b - a, c - a);
            let pv = dir.cross(e2);
            let det = e1.dot(pv);
            if det == 0.0 {
                return None;
            }
            let s = origin - a;
            let u = s.dot(pv) / det;
            let q = s.cross(e1);
            let v = dir.dot(q) / det;
            let t = e2.dot(q) / det;
            (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0 && t < t_max).then_some((t, u, v))
        }
        PRIM_SPHERE => {
            let w = DMat3::from_cols(p.row(0), p.row(1), p.row(2)).transpose();
            let offset = DVec3::new(
                p.rows[0][3] as f64,
                p.rows[1][3] as f64,
                p.rows[2][3] as f64,
            );
            let o = w * origin + offset;
            let d = w * dir;
            let (t0, t1) = solve_unit_sphere(o, d)?;
            [t0, t1]
                .into_iter()
                .find(|&t| t > 0.0 && t < t_max)
                .map(|t| (t, 0.0, 0.0))
        }
        PRIM_RECTANGLE => {
            let (c, n, du, dv) = (p.row(0), p.row(1), p.row(2), p.row(3));
            let denom = dir.dot(n);
            if denom == 0.0 {
                return None;
            }
            let t = (c - origin).dot(n) / denom;
            let q = origin + t * dir - c;
            let edge = 1.0 + RECTANGLE_MARGIN;
            (t > 0.0 && t < t_max && q.dot(du).abs() <= edge && q.dot(dv).abs() <= edge)
                .then_some((t, 0.0, 0.0))
        }
        _ => None,
    }
}

/// The two roots (ascending) of |o + t d| = 1, by Ray Tracing Gems chapter 7: the discriminant
/// from the distance of the centre to the line (no cancellation for far or grazing rays), the
/// near root as c/q and the far one as q/a.
pub fn solve_unit_sphere(o: DVec3, d: DVec3) -> Option<(f64, f64)> {
    let a = d.dot(d);
    let b = -o.dot(d);
    let closest = o + (b / a) * d;
    let disc = a * (1.0 - closest.dot(closest));
    // A NaN discriminant (a zero direction) is a miss too.
    if disc.is_nan() || disc < 0.0 || a == 0.0 {
        return None;
    }
    let c = o.dot(o) - 1.0;
    let q = b + b.signum() * disc.sqrt();
    let (t0, t1) = if q == 0.0 { (0.0, 0.0) } else { (c / q, q / a) };
    Some((t0.min(t1), t0.max(t1)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A triangle soup on a jittered grid of small triangles, in world space.
    pub(crate) fn soup(n: usize, seed: u64) -> Vec<Primitive> {
        let mut rng = crate::bvh::traverse::tests::Rng(seed);
        (0..n)
            .map(|_| {
                let c = DVec3::new(
                    rng.range(-5.0, 5.0),
                    rng.range(-5.0, 5.0),
                    rng.range(-5.0, 5.0),
                );
                let positions = [0, 1, 2].map(|_| {
                    c + DVec3::new(
                        rng.range(-0.3, 0.3),
                        rng.range(-0.3, 0.3),
                        rng.range(-0.3, 0.3),
                    )
                });
                Primitive::Triangle {
                    positions,
                    normals: [DVec3::Y; 3],
                    material: 0,
                }
            })
            .collect()
    }

    #[test]
    fn the_root_block_holds_the_root_node_as_the_node_buffer_does() {
        // bvh.glsl's walk tests the root from the BvhRoot block and every other node from
        // bvh_nodes: the block's texels must be the buffer's first 80 bytes.
        let bvh = build(
            &soup(500, 3),
            DVec3::new(0.5, 1.0, 20.0),
            &[0],
            DEFAULT_PRESET,
        )
        .unwrap();
        let root_box = bvh.root_box();
        let root: &[u8] = bytemuck::cast_slice(&root_box.node);
        let nodes: &[u8] = bytemuck::cast_slice(&bvh.nodes);
        assert_eq!(root, &nodes[..std::mem::size_of::<CwBvhNode>()]);
        assert_eq!(root.len(), std::mem::size_of::<CwBvhNode>());
        // And its planes as floats are the bytes the node test reads from texels 2..4 (x, y, z):
        // words 0-1 the minima of children 0-3 and 4-7, words 2-3 their maxima, a byte a child.
        for axis in 0..3 {
            for side in 0..2 {
                for half in 0..2 {
                    let word = root_box.node[2 + axis][2 * side + half];
                    let bytes = word.to_le_bytes().map(f32::from);
                    assert_eq!(root_box.planes[4 * axis + 2 * side + half], bytes);
                }
            }
        }
        assert!(root_box.planes.iter().flatten().any(|&q| q > 0.0));
    }

    #[test]
    fn a_triangles_header_is_in_its_first_row_too() {
        // bvh.glsl's scene_closest reads a tree triangle's header from the row it fetches for
        // the hit's first corner.
        let prims: Vec<Primitive> = soup(200, 5)
            .into_iter()
            .map(|p| match p {
                Primitive::Triangle {
                    positions, normals, ..
                } => Primitive::Triangle {
                    positions,
                    normals,
                    material: 1,
                },
                other => other,
            })
            .collect();
        let bvh = build(&prims, DVec3::new(0.5, 1.0, 20.0), &[0, 5], DEFAULT_PRESET).unwrap();
        for p in &bvh.primitives {
            assert_eq!((p.kind(), p.material()), (PRIM_TRIANGLE, 5));
            assert_eq!(p.rows[0][3].to_bits(), p.header());
        }
    }

    #[test]
    fn every_primitive_is_in_exactly_one_leaf_and_boxes_enclose_it() {
        let prims = soup(3000, 7);
        let eye = DVec3::new(1.0, 2.0, 30.0);
        for preset in Preset::ALL {
            let bvh = build(&prims, eye, &[0], preset).unwrap();
            check_leaves(&prims, &bvh);
            assert_eq!(bvh.preset, Some(preset));
        }
    }

    /// lampa's own build, large enough to be collapsed in parallel parts two levels deep
    /// (collapse.rs), holds every primitive once in boxes that enclose it and finds what brute
    /// force finds; so does a tree of one primitive and one of coincident triangles.
    #[test]
    fn a_morton_tree_is_whole_and_finds_what_brute_force_finds() {
        use crate::bvh::traverse::{brute_force, closest, tests::Rng, Work};
        let eye = DVec3::new(1.0, 2.0, 30.0);
        let coincident = vec![soup(1, 5)[0].clone(); 300];
        for prims in [soup(4 * 65536 + 77, 4), soup(1, 9), coincident] {
            let bvh = build(&prims, eye, &[0], Preset::Morton).unwrap();
            check_leaves(&prims, &bvh);
            let mut rng = Rng(7);
            let mut work = Work::default();
            for i in 0..300 {
                let origin = (rng.unit() * 4.0 - eye).as_vec3();
                let dir = rng.unit().as_vec3();
                assert_eq!(
                    closest(&bvh, origin, dir, f64::INFINITY, &mut work),
                    brute_force(&bvh, origin, dir, f64::INFINITY),
                    "{} primitives, ray {i}",
                    prims.len()
                );
            }
        }
    }

    #[test]
    fn small_scenes_get_the_best_tree_and_large_ones_the_morton_build() {
        assert_eq!(preset_for(1), Preset::VerySlow);
        assert_eq!(preset_for(BEST_TREE_MAX - 1), Preset::VerySlow);
        assert_eq!(preset_for(BEST_TREE_MAX), DEFAULT_PRESET);
        assert_eq!(preset_for(MORTON_MIN - 1), DEFAULT_PRESET);
        assert_eq!(preset_for(MORTON_MIN), Preset::Morton);
    }

    /// A tree large enough to be converted in subtrees (split.rs) holds every primitive once, in
    /// boxes that enclose it, finds what brute force finds, and costs about what obvhs's whole
    /// conversion of the same BVH2 costs.
    #[test]
    fn a_tree_converted_in_subtrees_is_whole_and_finds_what_brute_force_finds() {
        use crate::bvh::traverse::{brute_force, closest, tests::Rng, Work};
        let prims = soup(split::SPLIT_MIN_PRIMITIVES + 5000, 3);
        let eye = DVec3::new(1.0, 2.0, 30.0);
        let bvh = build(&prims, eye, &[0], Preset::Fast).unwrap();
        check_leaves(&prims, &bvh);
        let mut rng = Rng(99);
        let mut work = Work::default();
        let mut hits = 0;
        for i in 0..300 {
            let origin = (rng.unit() * 4.0 - eye).as_vec3();
            let dir = rng.unit().as_vec3();
            let expected = brute_force(&bvh, origin, dir, f64::INFINITY);
            assert_eq!(
                closest(&bvh, origin, dir, f64::INFINITY, &mut work),
                expected,
                "ray {i}"
            );
            hits += usize::from(expected.is_some());
        }
        assert!(hits > 100, "the rays meet the soup: {hits}");

        let boxes: Vec<Aabb> = prims.iter().map(|p| gpu_box(p, eye)).collect();
        let bvh2 = binary_tree(&boxes, &Preset::Fast.params().unwrap());
        let whole = obvhs::cwbvh::bvh2_to_cwbvh::bvh2_to_cwbvh(&bvh2, 3, true, false);
        let parts = split::to_cwbvh(&bvh2, 3);
        let (whole, parts) = (sah_cost(&whole.nodes), sah_cost(&parts.nodes));
        // Only the root may differ (measured: equal, 68.50, for this soup; 68.62 against 68.67
        // before the reinsertion pass); a root of badly chosen children would cost several
        // percent more.
        assert!(
            (parts - whole).abs() <= 0.01 * whole,
            "split {parts} against whole {whole}"
        );
    }

    fn check_leaves(prims: &[Primitive], bvh: &Bvh) {
        let mut seen = vec![false; prims.len()];
        for &s in &bvh.source {
            assert!(!seen[s as usize], "primitive {s} twice");
            seen[s as usize] = true;
        }
        assert!(seen.iter().all(|&s| s));
        // Each leaf slot's box, as quantised in its node, encloses its primitives' corners.
        let mut leaf_prims = 0;
        for node in &bvh.nodes {
            for i in 0..8 {
                let meta = node.child_meta[i];
                if meta == 0 || is_inner(node, i) {
                    continue;
                }
                let b = node.child_aabb(i);
                for k in 0..(meta >> 5).count_ones() {
                    let p = &bvh.primitives
                        [(node.primitive_base_idx + (meta & 0x1f) as u32 + k) as usize];
                    for r in 0..3 {
                        let v = Vec3A::new(p.rows[r][0], p.rows[r][1], p.rows[r][2]);
                        assert!(b.contains_point(v), "{v} outside {b:?}");
                    }
                    leaf_prims += 1;
                }
            }
        }
        let listed: u32 = bvh.listed().iter().sum();
        assert_eq!(leaf_prims + listed as usize, prims.len());
        assert!((1..=STACK_SIZE).contains(&bvh.depth), "{}", bvh.depth);
        assert!(bvh.sah_cost > 1.0);
    }

    #[test]
    fn empty_and_single_primitive_scenes_build() {
        let empty = build(&[], DVec3::ZERO, &[], Preset::Fast).unwrap();
        assert!(empty.is_empty());
        assert_eq!((empty.nodes.len(), empty.primitives.len()), (1, 1));
        let one = build(&soup(1, 3), DVec3::ZERO, &[0], Preset::Fast).unwrap();
        assert_eq!(one.source, vec![0]);
        assert!(!one.nodes.is_empty());
    }

    /// The plan bakes the words of a list's records that do not move with the camera into the
    /// trace kernel (`list_eye_free_words`): a sphere's linear map and a rectangle's normal and
    /// edge duals must come out bit for bit the same from any eye, or every camera move would
    /// build the pipeline again. Spheres scaled, squashed and rotated, far from the origin and
    /// near it, seen from eyes near and far.
    #[test]
    fn the_eye_free_words_of_a_record_do_not_depend_on_the_eye() {
        let mut rng = crate::bvh::traverse::tests::Rng(53);
        for trial in 0..200 {
            let far = [1.0, 1e3, 1e5][trial % 3];
            let mut v = || {
                DVec3::new(
                    rng.range(-0.5, 0.5),
                    rng.range(-0.5, 0.5),
                    rng.range(-0.5, 0.5),
                )
            };
            let centre = v() * far;
            let unit_to_world = glam::DMat4::from_translation(centre)
                * glam::DMat4::from_quat(glam::DQuat::from_scaled_axis(v() * 6.0))
                * glam::DMat4::from_scale(v().abs() * 4.0 + DVec3::splat(0.01));
            let prims = [
                Primitive::Sphere {
                    unit_to_world,
                    material: 0,
                },
                Primitive::Rectangle {
                    center: centre,
                    half_u: v(),
                    half_v: v().cross(DVec3::Z),
                    normal: DVec3::Z,
                    material: 0,
                },
            ];
            let eyes = [DVec3::ZERO, centre + v() * 10.0, v() * far * 3.0];
            for p in &prims {
                let words: Vec<Vec<u32>> = eyes
                    .iter()
                    .map(|&eye| {
                        let r = record(p, eye, &[0]).0;
                        list_eye_free_words(&r)
                            .iter()
                            .map(|w| w.to_bits())
                            .collect()
                    })
                    .collect();
                assert_eq!(words[0].len(), 9);
                assert!(words.iter().all(|w| *w == words[0]), "trial {trial}: {p:?}");
            }
        }
    }

    #[test]
    fn records_carry_kind_material_and_camera_relative_coordinates() {
        let eye = DVec3::new(1e5, 0.0, 0.0);
        let prims = vec![
            Primitive::Sphere {
                unit_to_world: glam::DMat4::from_translation(DVec3::new(1e5, 0.0, -10.0))
                    * glam::DMat4::from_scale(DVec3::splat(2.0)),
                material: 2,
            },
            Primitive::Rectangle {
                center: DVec3::new(1e5, -1.0, 0.0),
                half_u: DVec3::new(3.0, 0.0, 0.0),
                half_v: DVec3::new(0.0, 0.0, -3.0),
                normal: DVec3::Y,
                material: 1,
            },
        ];
        let bvh = build(&prims, eye, &[5, 6, 7], Preset::Fast).unwrap();
        let sphere = &bvh.primitives[bvh.source.iter().position(|&s| s == 0).unwrap()];
        assert_eq!((sphere.kind(), sphere.material()), (PRIM_SPHERE, 7));
        // From the eye straight at the sphere's centre: it is 10 away with radius 2.
        let (t, _, _) = intersect_f64(sphere, DVec3::ZERO, DVec3::NEG_Z, f64::INFINITY).unwrap();
        assert!((t - 8.0).abs() < 1e-6, "{t}");
        let rect = &bvh.primitives[bvh.source.iter().position(|&s| s == 1).unwrap()];
        assert_eq!((rect.kind(), rect.material()), (PRIM_RECTANGLE, 6));
        let down = DVec3::new(0.0, -1.0, -1.0).normalize();
        let (t, _, _) = intersect_f64(rect, DVec3::ZERO, down, f64::INFINITY).unwrap();
        assert!((t - 2f64.sqrt()).abs() < 1e-6, "{t}");
        let past = DVec3::new(0.0, -1.0, -4.0).normalize();
        assert!(intersect_f64(rect, DVec3::ZERO, past, f64::INFINITY).is_none());
    }

    /// A sphere far from the origin keeps its place relative to the eye: its record is built
    /// from centre - eye, not from the world inverse's W eye + t, which cancelled 1e12-sized
    /// numbers and moved the sphere by 1e-4 of its radius (the precision study, offset 1e12).
    #[test]
    fn spheres_far_from_the_origin_keep_their_camera_relative_place() {
        for k in 1..=8 {
            // Whole numbers near 1e12, so that centre - eye is exactly (0, 0, -10) in f64 and
            // only the record's own arithmetic can move the sphere.
            let eye = DVec3::new(7e11 + f64::from(k), -5e11 - 3.0 * f64::from(k), 9e11 + 17.0);
            let prims = vec![Primitive::Sphere {
                unit_to_world: glam::DMat4::from_translation(eye + DVec3::new(0.0, 0.0, -10.0))
                    * glam::DMat4::from_scale(DVec3::splat(3.0)),
                material: 0,
            }];
            let bvh = build(&prims, eye, &[0], Preset::Fast).unwrap();
            let (t, _, _) =
                intersect_f64(&bvh.primitives[0], DVec3::ZERO, DVec3::NEG_Z, f64::INFINITY)
                    .unwrap();
            // 10 - 3, up to the f32 rounding of the record (1e-7 of 3.3); the world inverse's
            // W eye + t was off by up to 1e-4.
            assert!((t - 7.0).abs() < 1e-5, "eye {eye}: t = {t}");
        }
    }

    /// A traced scene too large for obvhs's f32 areas is refused with an error, not a panic
    /// inside obvhs (the precision study's scene scaled by 1e19 panicked there).
    #[test]
    fn geometry_too_large_for_f32_areas_is_refused() {
        let sphere = |c: f64, r: f64| Primitive::Sphere {
            unit_to_world: glam::DMat4::from_translation(DVec3::new(c, 0.0, -c))
                * glam::DMat4::from_scale(DVec3::splat(r)),
            material: 0,
        };
        let rect = |s: f64| Primitive::Rectangle {
            center: DVec3::new(0.0, -s, 0.0),
            half_u: DVec3::new(5.0 * s, 0.0, 0.0),
            half_v: DVec3::new(0.0, 0.0, -5.0 * s),
            normal: DVec3::Y,
            material: 0,
        };
        let s = 1e19;
        let prims = vec![sphere(s, 0.7 * s), sphere(-s, 0.7 * s), rect(s)];
        match build(&prims, DVec3::ZERO, &[0], Preset::Fast) {
            Err(BvhError::TooLarge { extent, limit }) => {
                assert!(
                    extent > 1e19 && limit > 1e17 && limit < 1e19,
                    "{extent} {limit}"
                );
            }
            other => panic!("expected TooLarge, got {other:?}"),
        }
        // A scene 1e17 across builds.
        let s = 1e16;
        let prims = vec![sphere(s, 0.7 * s), sphere(-s, 0.7 * s), rect(s)];
        assert!(build(&prims, DVec3::ZERO, &[0], Preset::Fast).is_ok());
        // The list refuses what the tree refuses.
        let s = 1e19;
        let prims = vec![sphere(s, 0.7 * s), sphere(-s, 0.7 * s), rect(s)];
        assert!(matches!(
            build_list(&prims, DVec3::ZERO, &[0]),
            Err(BvhError::TooLarge { .. })
        ));
        // So does a list beside a tree, where the rectangle alone is too large.
        let mut prims = soup(20, 3);
        prims.push(rect(1e19));
        assert!(matches!(
            build_with_list_beside(&prims, DVec3::ZERO, &[0], Preset::Fast, BESIDE_LIMIT),
            Err(BvhError::TooLarge { .. })
        ));
    }

    #[test]
    fn a_list_is_in_kind_order_and_hits_what_the_tree_hits() {
        let mut prims = soup(5, 13);
        prims.insert(
            2,
            Primitive::Sphere {
                unit_to_world: glam::DMat4::from_translation(DVec3::new(0.5, 0.0, -1.0))
                    * glam::DMat4::from_scale(DVec3::splat(1.5)),
                material: 1,
            },
        );
        prims.insert(
            0,
            Primitive::Rectangle {
                center: DVec3::new(0.0, -2.0, 0.0),
                half_u: DVec3::new(6.0, 0.0, 0.0),
                half_v: DVec3::new(0.0, 0.0, -6.0),
                normal: DVec3::Y,
                material: 0,
            },
        );
        let eye = DVec3::new(0.3, 1.0, 12.0);
        let list = build_list(&prims, eye, &[0, 1]).unwrap();
        let tree = build(&prims, eye, &[0, 1], Preset::Fast).unwrap();
        assert_eq!(list.list, Some([5, 1, 1]));
        assert_eq!(tree.list, None);
        let kinds: Vec<u32> = list.primitives.iter().map(|p| p.kind()).collect();
        assert_eq!(kinds, [0, 0, 0, 0, 0, 1, 2]);
        // Triangles in the scene's order, then the sphere, then the rectangle.
        assert_eq!(list.source, [1, 2, 4, 5, 6, 3, 0]);
        assert_eq!(list.primitives.len(), list.normals.len());
        let mut rng = crate::bvh::traverse::tests::Rng(29);
        let mut hits = 0;
        for _ in 0..2000 {
            let dir = (DVec3::new(rng.range(-5.0, 5.0), rng.range(-5.0, 5.0), 0.0) - eye)
                .normalize()
                .as_vec3();
            let mut work = traverse::Work::default();
            let from_list = traverse::closest(&list, glam::Vec3::ZERO, dir, 1e30, &mut work);
            assert_eq!(work.primitives, 7, "a list tests every primitive");
            let from_tree = traverse::closest(&tree, glam::Vec3::ZERO, dir, 1e30, &mut work);
            match (from_list, from_tree) {
                (Some(a), Some(b)) => {
                    hits += 1;
                    assert_eq!(a.t, b.t);
                    assert_eq!(
                        list.source[a.primitive as usize],
                        tree.source[b.primitive as usize]
                    );
                }
                (a, b) => assert_eq!(a.is_none(), b.is_none(), "{a:?} {b:?}"),
            }
            let mut work = traverse::Work::default();
            assert_eq!(
                traverse::any(&list, glam::Vec3::ZERO, dir, 1e30, &mut work),
                from_list.is_some()
            );
        }
        assert!(hits > 500, "{hits} of 2000 rays hit");
    }

    /// With a list beside the tree, a few rectangles among triangles come first, in the scene's
    /// order, each once and whole, and the tree holds the triangles after them: the CPU twin's
    /// walk (the list, then the tree) finds what brute force finds, for the closest and the
    /// any-hit query. More rectangles than the list takes go in the tree as triangle pairs.
    #[test]
    fn a_few_rectangles_go_in_a_list_beside_the_tree_of_triangles() {
        use crate::bvh::traverse::{any, brute_force, closest, tests::Rng, Work};
        let eye = DVec3::new(0.3, 4.0, 12.0);
        let rectangle = |k: usize| Primitive::Rectangle {
            center: DVec3::new(k as f64 - 3.0, -5.5 + 0.1 * k as f64, 0.0),
            half_u: DVec3::new(6.0, 0.0, 0.0),
            half_v: DVec3::new(0.0, 0.0, -6.0),
            normal: DVec3::Y,
            material: 1,
        };
        let mut prims = soup(300, 5);
        for (k, at) in [7, 120, 260].into_iter().enumerate() {
            prims.insert(at, rectangle(k));
        }
        let bvh = build_with_list_beside(&prims, eye, &[0, 1], Preset::Fast, BESIDE_LIMIT).unwrap();
        assert_eq!((bvh.list, bvh.beside), (None, Some([0, 0, 3])));
        assert_eq!(&bvh.source[..3], &[7, 120, 260]);
        assert_eq!(bvh.source.len(), prims.len());
        assert!(bvh.primitives[..3]
            .iter()
            .all(|p| (p.kind(), p.material()) == (PRIM_RECTANGLE, 1)));
        assert!(bvh.has_kind(PRIM_RECTANGLE) && !bvh.tree_has_kind(PRIM_RECTANGLE));
        check_leaves(&prims, &bvh);
        let mut rng = Rng(3);
        let mut work = Work::default();
        let (mut listed, mut in_tree) = (0, 0);
        for i in 0..3000 {
            let origin = (rng.unit() * 6.0 - eye).as_vec3();
            let dir = rng.unit().as_vec3();
            let want = brute_force(&bvh, origin, dir, f64::INFINITY);
            assert_eq!(
                closest(&bvh, origin, dir, f64::INFINITY, &mut work),
                want,
                "ray {i}"
            );
            assert_eq!(
                any(&bvh, origin, dir, f64::INFINITY, &mut work),
                want.is_some(),
                "ray {i}"
            );
            match want {
                Some(h) if h.primitive < 3 => listed += 1,
                Some(_) => in_tree += 1,
                None => {}
            }
        }
        assert!(listed > 300 && in_tree > 50, "{listed} {in_tree}");
        // Without the list, or past its limit, the rectangles are triangle pairs in the tree: a
        // limit of the build's own (hybrid mode's plan) as well as BESIDE_LIMIT.
        assert_eq!(
            build(&prims, eye, &[0, 1], Preset::Fast).unwrap().beside,
            None
        );
        for limit in [0, 2] {
            let below = build_with_list_beside(&prims, eye, &[0, 1], Preset::Fast, limit).unwrap();
            assert_eq!(below.beside, None, "limit {limit}");
            assert!(!below.has_kind(PRIM_RECTANGLE));
        }
        let many: Vec<Primitive> = (0..=BESIDE_LIMIT)
            .map(rectangle)
            .chain(soup(50, 6))
            .collect();
        let paired =
            build_with_list_beside(&many, eye, &[0, 1], Preset::Fast, BESIDE_LIMIT).unwrap();
        assert_eq!(paired.beside, None);
        assert!(!paired.has_kind(PRIM_RECTANGLE));
        // Rectangles without triangles stay a tree of rectangles.
        let alone: Vec<Primitive> = (0..20).map(rectangle).collect();
        let tree =
            build_with_list_beside(&alone, eye, &[0, 1], Preset::Fast, BESIDE_LIMIT).unwrap();
        assert_eq!(tree.beside, None);
        assert!(tree.tree_has_kind(PRIM_RECTANGLE));
    }

    /// Beside triangles a rectangle is traced as its two triangles (one kind fewer for the
    /// shader), wound about its normal under a mirroring transform too, hit where the rectangle
    /// is hit; without triangles it stays a rectangle.
    #[test]
    fn beside_triangles_a_rectangle_becomes_two_triangles_with_the_same_hits() {
        let eye = DVec3::new(0.3, 4.0, 12.0);
        for mirrored in [false, true] {
            let half_v = DVec3::new(0.0, 0.0, if mirrored { 6.0 } else { -6.0 });
            let rectangle = Primitive::Rectangle {
                center: DVec3::new(0.5, -6.0, 0.0),
                half_u: DVec3::new(7.0, 0.0, 0.0),
                half_v,
                normal: DVec3::Y,
                material: 1,
            };
            let mut prims = soup(40, 3);
            prims.insert(17, rectangle.clone());
            let tree = build(&prims, eye, &[0, 1], Preset::Fast).unwrap();
            assert!(!tree.has_kind(PRIM_RECTANGLE));
            assert_eq!(tree.source.len(), 42);
            let halves: Vec<&GpuPrimitive> = (0..tree.source.len())
                .filter(|&k| tree.source[k] == 17)
                .map(|k| &tree.primitives[k])
                .collect();
            assert_eq!(halves.len(), 2);
            for h in &halves {
                assert_eq!((h.kind(), h.material()), (PRIM_TRIANGLE, 1));
                let g = (h.row(1) - h.row(0)).cross(h.row(2) - h.row(0));
                assert!(
                    g.normalize().dot(DVec3::Y) > 0.999_999,
                    "{g} mirrored {mirrored}"
                );
            }
            // The rectangle alone keeps its kind: the oracle for the halves' hits.
            let alone = build(&[rectangle], eye, &[0, 1], Preset::Fast).unwrap();
            assert!(alone.has_kind(PRIM_RECTANGLE));
            let mut rng = crate::bvh::traverse::tests::Rng(41);
            let mut hits = 0;
            for _ in 0..4000 {
                let aim = DVec3::new(rng.range(-9.0, 9.0), -6.0, rng.range(-9.0, 9.0));
                let dir = (aim - eye).normalize();
                let want = intersect_f64(&alone.primitives[0], DVec3::ZERO, dir, f64::INFINITY);
                let got = halves
                    .iter()
                    .filter_map(|h| intersect_f64(h, DVec3::ZERO, dir, f64::INFINITY))
                    .map(|(t, _, _)| t)
                    .reduce(f64::min);
                match (want, got) {
                    (Some((a, _, _)), Some(b)) => {
                        hits += 1;
                        assert!((a - b).abs() <= 1e-12 * a, "{a} {b}");
                    }
                    (None, None) => {}
                    // One alone only on an edge, within the rounding of the records to f32.
                    (a, b) => assert!(
                        (aim.x - 0.5).abs() > 7.0 - 1e-4 || (aim.z.abs() - 6.0).abs() < 1e-4,
                        "{a:?} {b:?} at {aim}"
                    ),
                }
            }
            assert!(hits > 1500, "{hits}");
        }
        let sphere = Primitive::Sphere {
            unit_to_world: glam::DMat4::IDENTITY,
            material: 0,
        };
        let rectangle = Primitive::Rectangle {
            center: DVec3::NEG_Y,
            half_u: DVec3::X,
            half_v: DVec3::Z,
            normal: DVec3::NEG_Y,
            material: 0,
        };
        let no_triangles = build(&[sphere, rectangle], eye, &[0], Preset::Fast).unwrap();
        assert!(no_triangles.has_kind(PRIM_RECTANGLE));
        assert_eq!(no_triangles.source.len(), 2);
    }

    #[test]
    fn careful_quadratic_keeps_far_and_grazing_roots() {
        // A unit sphere 1e7 away: the naive b^2 - 4ac loses every digit of the discriminant.
        let (t0, t1) = solve_unit_sphere(DVec3::new(0.0, 0.0, 1e7), DVec3::NEG_Z).unwrap();
        assert_eq!((t0, t1), (1e7 - 1.0, 1e7 + 1.0));
        assert!(solve_unit_sphere(DVec3::new(1.000001, 0.0, 5.0), DVec3::NEG_Z).is_none());
        let (t0, t1) = solve_unit_sphere(DVec3::new(0.999999, 0.0, 5.0), DVec3::NEG_Z).unwrap();
        assert!(t0 < 5.0 && t1 > 5.0 && (t1 - t0) < 0.01);
    }
}
