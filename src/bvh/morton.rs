//! The binary tree of the `morton` preset: primitives sorted along a Morton curve of their box
//! centres and split top down where the curve's codes first differ (the linear BVH of Lauterbach
//! et al. 2009, numbered as Karras 2012 numbers it, built here from the root down on rayon's
//! threads). It is the build for large meshes: one sort and one pass, where PLOC merges the same
//! sorted list pair by pair over many passes. Its trees cost a little more to traverse (the
//! `bvh` bench prints the SAH cost of each preset): a split follows the curve's grid, not the
//! primitives.
//!
//! A subtree holds a range of the sorted primitives. Only inner nodes are stored, 32 bytes each
//! (a leaf is its primitive's position in the sorted list), and the inner node over `lo..hi`
//! that splits at `s` is node `s - 1`: every split position is used once, so the `n - 1` inner
//! nodes fill `0..n-1` with no allocation per node, and the two halves of a range write disjoint
//! parts of the array, in parallel. The build's memory traffic is most of its time on the
//! 2-core build machine (fresh pages cost more than the arithmetic), hence the small nodes.

use super::pages;
use bytemuck::{Pod, Zeroable};
use glam::Vec3A;
use obvhs::aabb::Aabb;
use obvhs::ploc::morton::morton_encode_u64;
use rayon::prelude::*;

/// A primitive whose box is longer than this fraction of the centres' extent is large: the
/// large ones are sorted before all the small ones, so the root splits them apart and the
/// collapse meets them first. Placed by its centre among small ones, a floor under a mesh sat
/// deep in the tree and stretched every box above it to its own size: the bunny scene's rays
/// tested 25% more nodes than in obvhs's `fast` tree, 6% more with the floor at the top (the
/// `bvh` bench).
const LARGE: f32 = 1.0 / 8.0;

/// Below this many primitives a subtree is built on the thread that reached it: a rayon task
/// costs about a microsecond, a subtree of 4,096 primitives a few hundred.
const PARALLEL_MIN: usize = 4096;

/// A child reference with this bit set is a leaf: the low bits are its sorted position.
pub const LEAF: u32 = 1 << 31;

/// An inner node: its box, and its two children (a leaf's sorted position with [`LEAF`] set, or
/// an inner node's index).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct Node {
    /// The box's minimum corner.
    pub min: [f32; 3],
    /// The left child: the first part of the range.
    pub left: u32,
    /// The box's maximum corner.
    pub max: [f32; 3],
    /// The right child.
    pub right: u32,
}

impl Node {
    /// The node's box.
    pub fn aabb(&self) -> Aabb {
        Aabb::new(Vec3A::from(self.min), Vec3A::from(self.max))
    }
}

/// The tree: inner nodes, the primitives' sorted order, and the root.
pub struct Tree {
    /// Indexed as the module's description says: the inner node splitting at `s` is `s - 1`.
    pub nodes: Vec<Node>,
    /// `order[i]` is the index (into the build's boxes) of the primitive at sorted position i.
    pub order: Vec<u32>,
    /// The root's reference: [`LEAF`] | 0 for one primitive.
    pub root: u32,
    /// The primitives' boxes, in sorted order.
    pub boxes: Vec<Aabb>,
}

impl Tree {
    /// The box of the subtree `r`, whose range starts at `lo`.
    pub fn aabb(&self, r: u32, lo: usize) -> Aabb {
        if r & LEAF != 0 {
            self.boxes[lo]
        } else {
            self.nodes[r as usize].aabb()
        }
    }

    /// The two children of inner node `r` over `lo..hi`, each with its range.
    pub fn children(&self, r: u32, lo: usize, hi: usize) -> [(u32, usize, usize); 2] {
        let node = &self.nodes[r as usize];
        let split = r as usize + 1;
        [(node.left, lo, split), (node.right, split, hi)]
    }
}

/// The binary tree over `boxes` (at least one).
pub fn binary_tree(boxes: &[Aabb]) -> Tree {
    let n = boxes.len();
    assert!(n > 0, "the build hands over at least one primitive");
    let (lo, hi) = boxes.par_iter().map(|b| (b.center(), b.center())).reduce(
        || (Vec3A::splat(f32::INFINITY), Vec3A::splat(f32::NEG_INFINITY)),
        |a, b| (a.0.min(b.0), a.1.max(b.1)),
    );
    // One scale for all three axes: the grid's cells are cubes, so a flat scene is not split
    // across its thin axis as often as along its wide ones.
    let extent = (hi - lo).max_element();
    // A key is, in one u64 from the top: a bit set for a small primitive, the code, and the
    // index. The code has three axes of at most 21 bits (14 each for a million primitives, 13 at
    // the scene's cap of 2^25).
    let index_bits = (usize::BITS - (n - 1).leading_zeros()).max(1);
    let axis_bits = ((63 - index_bits) / 3).min(21);
    let cells = (1u32 << axis_bits) as f32;
    let scale = if extent > 0.0 {
        (cells - 1.0) / extent
    } else {
        0.0
    };
    let mut keys: Vec<u64> = pages::with_capacity(n);
    boxes
        .par_iter()
        .enumerate()
        .map(|(i, b)| {
            // Saturating casts: a centre rounded past the grid's last cell stays in it.
            let q = ((b.center() - lo) * scale).min(Vec3A::splat(cells - 1.0));
            let code = morton_encode_u64(q.x as u32, q.y as u32, q.z as u32);
            let small = (b.max - b.min).max_element() <= extent * LARGE;
            u64::from(small) << 63 | code << index_bits | i as u64
        })
        .collect_into_vec(&mut keys);
    // By code, then by index: equal codes keep one order on every run and machine, whatever the
    // sort's algorithm. (rdst's parallel radix sort, which obvhs uses, took twice as long here.)
    keys.par_sort_unstable();

    let index_mask = (1u64 << index_bits) - 1;
    let order: Vec<u32> = keys.par_iter().map(|k| (k & index_mask) as u32).collect();
    // The boxes in sorted order: the build and the collapse read them in that order, where a
    // look-up through `order` missed the cache for nearly every leaf.
    let mut sorted: Vec<Aabb> = pages::with_capacity(n);
    order
        .par_iter()
        .map(|&i| boxes[i as usize])
        .collect_into_vec(&mut sorted);
    // Fresh zeroed pages, written once each by the build.
    let mut nodes: Vec<Node> = pages::zeroed(n - 1);
    let build = Build {
        keys: &keys,
        index_bits,
        boxes: &sorted,
    };
    let root = build.subtree(0, n, &mut nodes);
    Tree {
        nodes,
        order,
        root,
        boxes: sorted,
    }
}

struct Build<'a> {
    /// Each primitive's code above its index, sorted.
    keys: &'a [u64],
    /// The index's bits, below the code's.
    index_bits: u32,
    /// The boxes in the same order.
    boxes: &'a [Aabb],
}

impl Build<'_> {
    /// Builds the subtree over sorted positions `lo..hi` into `nodes` (its inner nodes: indices
    /// `lo..hi-1`) and returns its reference.
    fn subtree(&self, lo: usize, hi: usize, nodes: &mut [Node]) -> u32 {
        if hi - lo == 1 {
            return LEAF | lo as u32;
        }
        self.inner(lo, hi, nodes).0
    }

    /// The inner node over `lo..hi` (two or more), written into `nodes` (indices `lo..hi-1`),
    /// with its box.
    fn inner(&self, lo: usize, hi: usize, nodes: &mut [Node]) -> (u32, Aabb) {
        let split = self.split(lo, hi);
        let (left_nodes, rest) = nodes.split_at_mut(split - 1 - lo);
        let (own, right_nodes) = rest.split_first_mut().expect("the split's own node");
        let mut left = || self.child(lo, split, left_nodes);
        let mut right = || self.child(split, hi, right_nodes);
        let ((l, lbox), (r, rbox)) = if hi - lo >= PARALLEL_MIN {
            rayon::join(left, right)
        } else {
            let l = left();
            (l, right())
        };
        let aabb = lbox.union(&rbox);
        *own = Node {
            min: aabb.min.into(),
            left: l,
            max: aabb.max.into(),
            right: r,
        };
        ((split - 1) as u32, aabb)
    }

    fn child(&self, lo: usize, hi: usize, nodes: &mut [Node]) -> (u32, Aabb) {
        if hi - lo == 1 {
            (LEAF | lo as u32, self.boxes[lo])
        } else {
            self.inner(lo, hi, nodes)
        }
    }

    /// Where `lo..hi` splits: at the first key with the highest bit in which the range's keys
    /// differ above their indices set (the large primitives from the small, then by code), or
    /// in the middle of a run of equal codes.
    fn split(&self, lo: usize, hi: usize) -> usize {
        let (a, b) = (self.keys[lo], self.keys[hi - 1]);
        if (a ^ b) >> self.index_bits == 0 {
            return (lo + hi) / 2;
        }
        let bit = 63 - (a ^ b).leading_zeros();
        // Every code in the range shares the bits above `bit`, so the ones with it clear come
        // first; the first and last codes differ in it, so the split leaves both sides filled.
        lo + self.keys[lo..hi].partition_point(|k| (k >> bit) & 1 == 0)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn boxes(n: usize, seed: u64) -> Vec<Aabb> {
        let mut state = seed;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        (0..n)
            .map(|_| {
                let c = Vec3A::new(next(), next(), next()) * 10.0;
                let h = Vec3A::new(next(), next(), next()) * 0.1;
                Aabb::new(c - h, c + h)
            })
            .collect()
    }

    /// Every node's box encloses its children's, ranges split where the node's index says, and
    /// each primitive is in one leaf. Returns the depth.
    fn check(tree: &Tree, n: usize) -> u32 {
        let mut seen = vec![false; n];
        let mut deepest = 0;
        let mut stack = vec![(tree.root, 0usize, n, 1u32)];
        while let Some((r, lo, hi, depth)) = stack.pop() {
            deepest = deepest.max(depth);
            if r & LEAF != 0 {
                assert_eq!((r & !LEAF) as usize, lo);
                assert_eq!(hi - lo, 1);
                let p = tree.order[lo] as usize;
                assert!(!seen[p], "primitive {p} in two leaves");
                seen[p] = true;
                continue;
            }
            assert!(
                lo < r as usize + 1 && (r as usize + 1) < hi,
                "split inside the range"
            );
            let own = tree.aabb(r, lo);
            for (c, clo, chi) in tree.children(r, lo, hi) {
                let child = tree.aabb(c, clo);
                assert!(own.min.cmple(child.min).all() && own.max.cmpge(child.max).all());
                stack.push((c, clo, chi, depth + 1));
            }
        }
        assert!(seen.iter().all(|&s| s), "a primitive in no leaf");
        deepest
    }

    #[test]
    fn every_primitive_is_in_one_leaf_and_boxes_nest() {
        for n in [1, 2, 3, 17, 5000, 20_000] {
            let b = boxes(n, n as u64);
            let tree = binary_tree(&b);
            assert_eq!(tree.nodes.len(), n - 1);
            check(&tree, n);
        }
    }

    #[test]
    fn coincident_primitives_split_in_the_middle_and_stay_shallow() {
        // All centres in one cell: every code equal, so only the middle split bounds the depth.
        let b = vec![Aabb::new(Vec3A::ZERO, Vec3A::ONE); 10_000];
        let tree = binary_tree(&b);
        assert_eq!(check(&tree, b.len()), 15, "ceil(log2(10,000)) + 1 levels");
    }

    #[test]
    fn large_primitives_are_split_from_the_small_at_the_root() {
        // A floor under small boxes: the root's left child is the floor alone.
        let mut b = boxes(5000, 3);
        let floor = Aabb::new(Vec3A::new(-50.0, -1.0, -50.0), Vec3A::new(60.0, -0.9, 60.0));
        b.insert(1234, floor);
        let tree = binary_tree(&b);
        check(&tree, b.len());
        let [(left, lo, hi), _] = tree.children(tree.root, 0, b.len());
        assert_eq!((left, lo, hi), (LEAF, 0, 1));
        assert_eq!(tree.order[0], 1234);
    }

    #[test]
    fn the_same_boxes_give_the_same_tree() {
        let b = boxes(30_000, 7);
        let (x, y) = (binary_tree(&b), binary_tree(&b));
        assert_eq!((x.root, &x.order, &x.nodes), (y.root, &y.order, &y.nodes));
    }
}
