//! The CPU twin of `shaders/include/bvh.glsl`'s traversal: the same node test in `f32`, the same
//! visiting order and stack, with the primitives tested in double precision
//! ([`intersect_f64`]). It holds the flattened layout to the brute-force answer without a device,
//! and counts node visits per ray, the figure that dominates a tracer on lavapipe.

use super::{intersect_f64, stack_entries, Bvh, STACK_SIZE};
use glam::{DVec3, Vec3};
use obvhs::cwbvh::node::CwBvhNode;

/// A ray direction component below this magnitude is replaced by it (keeping its sign) before
/// the reciprocal: the slab test then sees a huge but finite 1/d, never 0 * inf = NaN. 1e-20
/// times the largest node scale lampa meets (2^40) stays far below f32's range. bvh.glsl uses the
/// same value.
pub const MIN_DIRECTION: f32 = 1e-20;

/// The nearest intersection of a ray with the BVH's triangles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit: the point is `origin + t * direction`.
    pub t: f64,
    /// Index into `Bvh::primitives` (leaf order).
    pub primitive: u32,
    /// First barycentric coordinate of the hit (weight of the triangle's second vertex).
    pub u: f64,
    /// Second barycentric coordinate of the hit (weight of the triangle's third vertex).
    pub v: f64,
}

/// Per-ray work, for tests and for the traversal report.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Work {
    /// Nodes whose bounds the ray was tested against.
    pub nodes: u32,
    /// Triangles the ray was tested against.
    pub primitives: u32,
}

/// The ray's octant, inverted, as the child-ordering key: bit 2 for +x, 1 for +y, 0 for +z.
pub fn octant_inv(dir: Vec3) -> u32 {
    (if dir.x < 0.0 { 0 } else { 4 })
        | (if dir.y < 0.0 { 0 } else { 2 })
        | (if dir.z < 0.0 { 0 } else { 1 })
}

fn safe_inverse(dir: Vec3) -> Vec3 {
    let guard = |d: f32| {
        if d.abs() < MIN_DIRECTION {
            // -0.0 counts as positive, as the shader's `d < 0.0` and the octant do.
            if d < 0.0 {
                -MIN_DIRECTION
            } else {
                MIN_DIRECTION
            }
        } else {
            d
        }
    };
    Vec3::new(1.0 / guard(dir.x), 1.0 / guard(dir.y), 1.0 / guard(dir.z))
}

/// The larger of two floats by their bits read as signed integers, as bvh.glsl's node test takes
/// it: the larger float wherever one of them is at least +0.0, which is all the slab test needs
/// (bvh_node_hits says why).
fn bits_max(a: f32, b: f32) -> f32 {
    f32::from_bits((a.to_bits() as i32).max(b.to_bits() as i32) as u32)
}

/// The smaller of two floats by their bits read as signed integers (see bits_max): the smaller
/// float wherever both are at least +0.0, and a negative one wherever either is negative.
fn bits_min(a: f32, b: f32) -> f32 {
    f32::from_bits((a.to_bits() as i32).min(b.to_bits() as i32) as u32)
}

/// The hit mask of one node: bits 24..32 the inner children met (at 24 + (slot ^ octant), so the
/// highest bit is the nearest child), bits 0..24 the leaf primitives met (offsets from the node's
/// primitive base). As bvh.glsl's `bvh_node_hits`.
fn node_hits(node: &CwBvhNode, origin: Vec3, inv_dir: Vec3, oct_inv: u32, t_max: f32) -> u32 {
    let scale = Vec3::new(
        f32::from_bits(u32::from(node.e[0]) << 23),
        f32::from_bits(u32::from(node.e[1]) << 23),
        f32::from_bits(u32::from(node.e[2]) << 23),
    );
    let adjusted_inv = scale * inv_dir;
    let adjusted_origin = (node.p - origin) * inv_dir;
    let mut hits = 0;
    for i in 0..8 {
        let meta = u32::from(node.child_meta[i]);
        if meta == 0 {
            continue;
        }
        let pick = |lo: u8, hi: u8, negative: bool| {
            if negative {
                (f32::from(hi), f32::from(lo))
            } else {
                (f32::from(lo), f32::from(hi))
            }
        };
        let (x0, x1) = pick(node.child_min_x[i], node.child_max_x[i], inv_dir.x < 0.0);
        let (y0, y1) = pick(node.child_min_y[i], node.child_max_y[i], inv_dir.y < 0.0);
        let (z0, z1) = pick(node.child_min_z[i], node.child_max_z[i], inv_dir.z < 0.0);
        let near = Vec3::new(x0, y0, z0) * adjusted_inv + adjusted_origin;
        let far = Vec3::new(x1, y1, z1) * adjusted_inv + adjusted_origin;
        let t0 = bits_max(bits_max(near.x, near.y), bits_max(near.z, 0.0));
        let t1 = bits_min(bits_min(far.x, far.y), bits_min(far.z, t_max));
        if t0 <= t1 {
            let inner = (meta & (meta << 1)) & 0x10 != 0;
            let bit = (meta ^ if inner { oct_inv } else { 0 }) & 0x1f;
            let bits = (meta >> 5) & 7;
            hits |= bits << bit;
        }
    }
    hits
}

/// Whether the ray meets the root's box (bvh.glsl's `bvh_root_met`): the slab test of
/// [`node_hits`] on the union of the root's children ([`super::GpuRootBox`]).
fn root_met(root: &super::GpuRootBox, origin: Vec3, inv_dir: Vec3, t_max: f32) -> bool {
    let v = |a: [f32; 4]| Vec3::new(a[0], a[1], a[2]);
    let adjusted_inv = v(root.scale) * inv_dir;
    let adjusted_origin = (v(root.origin) - origin) * inv_dir;
    let (lo, hi) = (v(root.lo), v(root.hi));
    let pick = |a: usize| {
        if inv_dir[a] < 0.0 {
            (hi[a], lo[a])
        } else {
            (lo[a], hi[a])
        }
    };
    let ((x0, x1), (y0, y1), (z0, z1)) = (pick(0), pick(1), pick(2));
    let near = Vec3::new(x0, y0, z0) * adjusted_inv + adjusted_origin;
    let far = Vec3::new(x1, y1, z1) * adjusted_inv + adjusted_origin;
    let t0 = bits_max(bits_max(near.x, near.y), bits_max(near.z, 0.0));
    let t1 = bits_min(bits_min(far.x, far.y), bits_min(far.z, t_max));
    t0 <= t1
}

/// The nearest hit below `t_max` (bvh.glsl's bvh_walk): with `any`, the tree walk stops at the
/// first hit it meets; a list is tested whole either way.
fn walk(
    bvh: &Bvh,
    origin: Vec3,
    dir: Vec3,
    mut t_max: f64,
    any: bool,
    work: &mut Work,
) -> Option<Hit> {
    if bvh.is_empty() {
        return None;
    }
    let (o64, d64) = (origin.as_dvec3(), dir.as_dvec3());
    let mut best: Option<Hit> = None;
    if bvh.list.is_some() || bvh.beside.is_some() {
        // Every listed primitive in turn, in record order, the nearest kept, as bvh.glsl's list
        // walk (which does not stop at an any-hit query's first hit either): the whole scene, or
        // the list beside the tree before the tree.
        let listed: u32 = bvh.listed().iter().sum();
        for (index, p) in bvh.primitives.iter().enumerate().take(listed as usize) {
            work.primitives += 1;
            if let Some((t, u, v)) = intersect_f64(p, o64, d64, t_max) {
                t_max = t;
                best = Some(Hit {
                    t,
                    primitive: index as u32,
                    u,
                    v,
                });
            }
        }
        if bvh.list.is_some() || (any && best.is_some()) {
            return best;
        }
    }
    let inv_dir = safe_inverse(dir);
    if !root_met(&bvh.root_box(), origin, inv_dir, t_max as f32) {
        return best;
    }
    let oct_inv = octant_inv(dir);
    let mut stack = [(0u32, 0u32); STACK_SIZE as usize];
    // bvh.glsl's stack holds no more (the plan sizes it from the tree's depth).
    let entries = stack_entries(bvh.depth) as usize;
    let mut sp = 0usize;
    let mut current = (0u32, 0x8000_0000u32);
    let mut prims = (0u32, 0u32);
    loop {
        while prims.1 != 0 {
            let k = 31 - prims.1.leading_zeros();
            prims.1 &= !(1 << k);
            let index = prims.0 + k;
            work.primitives += 1;
            if let Some((t, u, v)) = intersect_f64(&bvh.primitives[index as usize], o64, d64, t_max)
            {
                t_max = t;
                best = Some(Hit {
                    t,
                    primitive: index,
                    u,
                    v,
                });
                if any {
                    return best;
                }
            }
        }
        if current.1 & 0xff00_0000 != 0 {
            let hits_imask = current.1;
            let offset = 31 - hits_imask.leading_zeros();
            current.1 &= !(1 << offset);
            if current.1 & 0xff00_0000 != 0 {
                assert!(
                    sp < entries,
                    "a walk of a tree {} levels deep pushed past stack_entries",
                    bvh.depth
                );
                stack[sp] = current;
                sp += 1;
            }
            let slot = (offset - 24) ^ oct_inv;
            let relative = (hits_imask & !(u32::MAX << slot)).count_ones();
            let node = &bvh.nodes[(current.0 + relative) as usize];
            work.nodes += 1;
            let hits = node_hits(node, origin, inv_dir, oct_inv, t_max as f32);
            current = (
                node.child_base_idx,
                (hits & 0xff00_0000) | u32::from(node.imask),
            );
            prims = (node.primitive_base_idx, hits & 0x00ff_ffff);
        } else {
            current = (0, 0);
        }
        if prims.1 == 0 && current.1 & 0xff00_0000 == 0 {
            if sp == 0 {
                break;
            }
            sp -= 1;
            current = stack[sp];
        }
    }
    best
}

/// The nearest hit with 0 < t < t_max.
pub fn closest(bvh: &Bvh, origin: Vec3, dir: Vec3, t_max: f64, work: &mut Work) -> Option<Hit> {
    walk(bvh, origin, dir, t_max, false, work)
}

/// Whether anything is hit with 0 < t < t_max.
pub fn any(bvh: &Bvh, origin: Vec3, dir: Vec3, t_max: f64, work: &mut Work) -> bool {
    walk(bvh, origin, dir, t_max, true, work).is_some()
}

/// The nearest hit by testing every primitive: the reference for [`closest`].
pub fn brute_force(bvh: &Bvh, origin: Vec3, dir: Vec3, t_max: f64) -> Option<Hit> {
    let (o, d) = (origin.as_dvec3(), dir.as_dvec3());
    let mut best: Option<Hit> = None;
    let mut t_max = t_max;
    for (i, p) in bvh.primitives.iter().enumerate().take(bvh.source.len()) {
        if let Some((t, u, v)) = intersect_f64(p, o, d, t_max) {
            t_max = t;
            best = Some(Hit {
                t,
                primitive: i as u32,
                u,
                v,
            });
        }
    }
    best
}

/// The hit point of `hit` on its primitive, for rays aimed at known points.
pub fn point(origin: DVec3, dir: DVec3, hit: &Hit) -> DVec3 {
    origin + hit.t * dir
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::bvh::{build, Preset, Primitive};

    /// bits.glsl's `bit_count8`, which bvh.glsl's walk takes where this file's takes
    /// `count_ones` (a node's nearest child's index among its inner children), written out the
    /// same way: its arithmetic holds for every byte.
    #[test]
    fn the_shaders_byte_bit_count_is_count_ones_for_every_byte() {
        let bit_count8 = |x: u32| {
            ((x.wrapping_mul(0x0804_0201) >> 3) & 0x1111_1111).wrapping_mul(0x1111_1111) >> 28
        };
        for x in 0..256u32 {
            assert_eq!(bit_count8(x), x.count_ones(), "{x:#010b}");
        }
    }

    /// xorshift64*: deterministic, so a failing ray can be reproduced by its index.
    pub(crate) struct Rng(pub u64);

    impl Rng {
        pub fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
        }
        pub fn range(&mut self, a: f64, b: f64) -> f64 {
            a + (b - a) * self.next()
        }
        pub fn unit(&mut self) -> DVec3 {
            loop {
                let v = DVec3::new(
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                );
                if v.length() > 0.1 && v.length() <= 1.0 {
                    return v.normalize();
                }
            }
        }
    }

    /// The slab decision from bits_max and bits_min (bvh.glsl's) against the one from f32's max
    /// and min: the same wherever no far-plane distance is -0.0, and never a child missed that
    /// the float test meets. Distances of both signs, zeros of both signs, and the magnitudes a
    /// node's planes give.
    #[test]
    fn the_slab_test_on_float_bits_meets_what_the_float_test_meets() {
        let mut rng = Rng(7);
        let pick = |rng: &mut Rng| -> f32 {
            match (rng.next() * 8.0) as u32 {
                0 => 0.0,
                1 => -0.0,
                2 => rng.range(-1.0, 1.0) as f32,
                3 => rng.range(-1e-30, 1e-30) as f32,
                _ => (rng.range(-1.0, 1.0) * 10f64.powf(rng.range(-20.0, 20.0))) as f32,
            }
        };
        let (mut differ, mut met) = (0, 0);
        for _ in 0..200_000 {
            let near = [pick(&mut rng), pick(&mut rng), pick(&mut rng)];
            let far = [pick(&mut rng), pick(&mut rng), pick(&mut rng)];
            let t_max = pick(&mut rng).abs().max(f32::MIN_POSITIVE);
            let floats = near[0].max(near[1]).max(near[2]).max(0.0)
                <= far[0].min(far[1]).min(far[2]).min(t_max);
            let bits = bits_max(bits_max(near[0], near[1]), bits_max(near[2], 0.0))
                <= bits_min(bits_min(far[0], far[1]), bits_min(far[2], t_max));
            assert!(
                bits || !floats,
                "missed: near {near:?} far {far:?} t_max {t_max}"
            );
            if !far.iter().any(|f| f.to_bits() == (-0.0f32).to_bits()) {
                assert_eq!(bits, floats, "near {near:?} far {far:?} t_max {t_max}");
            }
            differ += usize::from(bits != floats);
            met += usize::from(floats);
        }
        // Both outcomes and the -0.0 case were drawn.
        assert!(met > 10_000 && differ > 0, "met {met}, differ {differ}");
    }

    fn mixed_scene() -> Vec<Primitive> {
        let mut prims = crate::bvh::tests::soup(2000, 5);
        let mut rng = Rng(99);
        for i in 0..40 {
            let c = DVec3::new(
                rng.range(-6.0, 6.0),
                rng.range(-6.0, 6.0),
                rng.range(-6.0, 6.0),
            );
            prims.push(Primitive::Sphere {
                unit_to_world: glam::DMat4::from_translation(c)
                    * glam::DMat4::from_rotation_y(i as f64)
                    * glam::DMat4::from_scale(DVec3::new(0.5, 0.2 + 0.02 * i as f64, 0.8)),
                material: 0,
            });
        }
        for _ in 0..10 {
            let c = DVec3::new(
                rng.range(-6.0, 6.0),
                rng.range(-6.0, 6.0),
                rng.range(-6.0, 6.0),
            );
            let half_u = rng.unit() * 2.0;
            let half_v = rng.unit().cross(half_u).normalize() * 1.5;
            prims.push(Primitive::Rectangle {
                center: c,
                half_u,
                half_v,
                normal: half_u.cross(half_v).normalize(),
                material: 0,
            });
        }
        prims
    }

    #[test]
    fn traversal_finds_what_brute_force_finds() {
        let prims = mixed_scene();
        let eye = DVec3::new(0.5, 1.0, 20.0);
        for preset in [Preset::Fastest, Preset::Fast, Preset::VerySlow] {
            let bvh = build(&prims, eye, &[0], preset).unwrap();
            let mut rng = Rng(1234);
            let mut work = Work::default();
            let mut hits = 0;
            for i in 0..4000 {
                // Half the rays from the eye into the scene, half from inside it.
                let origin = if i % 2 == 0 {
                    Vec3::ZERO
                } else {
                    (DVec3::new(
                        rng.range(-6.0, 6.0),
                        rng.range(-6.0, 6.0),
                        rng.range(-6.0, 6.0),
                    ) - eye)
                        .as_vec3()
                };
                let target = DVec3::new(
                    rng.range(-6.0, 6.0),
                    rng.range(-6.0, 6.0),
                    rng.range(-6.0, 6.0),
                ) - eye;
                let dir = (target - origin.as_dvec3()).normalize().as_vec3();
                let expected = brute_force(&bvh, origin, dir, f64::INFINITY);
                let got = closest(&bvh, origin, dir, f64::INFINITY, &mut work);
                assert_eq!(got, expected, "{preset:?} ray {i}");
                assert_eq!(
                    any(&bvh, origin, dir, f64::INFINITY, &mut work),
                    expected.is_some()
                );
                if let Some(h) = expected {
                    hits += 1;
                    // A shadow ray stopping just short of the hit sees nothing nearer.
                    let short = closest(&bvh, origin, dir, h.t * 0.999, &mut work);
                    assert!(
                        short.is_none(),
                        "{preset:?} ray {i}: {short:?} before {h:?}"
                    );
                }
            }
            assert!(hits > 1000, "the rays meet the scene: {hits}");
        }
    }

    #[test]
    fn the_root_box_is_met_wherever_a_child_of_the_root_is() {
        // root_met lets the walk skip the tree, so it may never miss a ray that node_hits gives
        // a child of the root: rays from outside and inside the scene in every direction, with
        // axis-aligned and tiny direction components, short and endless t_max. It must also cull
        // (rays that pass beside the scene), or the walk gains nothing.
        let prims = mixed_scene();
        let eye = DVec3::new(0.5, 1.0, 20.0);
        let (mut met, mut culled) = (0, 0);
        for preset in [Preset::Morton, Preset::Fast, Preset::VerySlow] {
            let bvh = build(&prims, eye, &[0], preset).unwrap();
            let root = bvh.root_box();
            let mut rng = Rng(77);
            for i in 0..20_000 {
                let origin = (DVec3::new(
                    rng.range(-12.0, 12.0),
                    rng.range(-12.0, 12.0),
                    rng.range(-12.0, 12.0),
                ) - eye)
                    .as_vec3();
                let mut dir = rng.unit().as_vec3();
                match i % 5 {
                    0 => dir = Vec3::new(dir.x, 0.0, 0.0).normalize_or(Vec3::X),
                    1 => dir.y = 1e-30,
                    _ => {}
                }
                let t_max = if i % 3 == 0 {
                    f32::MAX
                } else {
                    rng.range(0.0, 30.0) as f32
                };
                let inv_dir = safe_inverse(dir);
                let hits = node_hits(&bvh.nodes[0], origin, inv_dir, octant_inv(dir), t_max);
                let box_met = root_met(&root, origin, inv_dir, t_max);
                assert!(
                    box_met || hits == 0,
                    "{preset:?} ray {i}: the root's children {hits:#x}, its box missed"
                );
                met += usize::from(box_met);
                culled += usize::from(!box_met);
            }
        }
        assert!(
            met > 10_000 && culled > 10_000,
            "met {met}, culled {culled}"
        );
    }

    #[test]
    fn an_empty_tree_has_a_root_box_no_ray_meets() {
        let bvh = build(&[], DVec3::ZERO, &[0], Preset::Fast).unwrap();
        let root = bvh.root_box();
        let mut rng = Rng(5);
        for _ in 0..1000 {
            let origin = rng.unit().as_vec3() * rng.range(0.0, 1e6) as f32;
            let dir = rng.unit().as_vec3();
            assert!(!root_met(&root, origin, safe_inverse(dir), f32::MAX));
        }
    }

    #[test]
    fn axis_aligned_rays_and_degenerate_directions_are_handled() {
        let prims = mixed_scene();
        let bvh = build(&prims, DVec3::ZERO, &[0], Preset::Fast).unwrap();
        let mut work = Work::default();
        for dir in [
            Vec3::X,
            Vec3::NEG_X,
            Vec3::Y,
            Vec3::NEG_Y,
            Vec3::Z,
            Vec3::NEG_Z,
        ] {
            for k in 0..50 {
                let origin = Vec3::new(k as f32 * 0.2 - 5.0, 0.1 * k as f32 - 2.5, 0.3);
                let expected = brute_force(&bvh, origin, dir, f64::INFINITY);
                assert_eq!(
                    closest(&bvh, origin, dir, f64::INFINITY, &mut work),
                    expected
                );
            }
        }
    }
}
