//! The greedy collapse of the `morton` preset's binary tree into eight-wide nodes: each node's
//! children are found by opening, of the binary descendants gathered so far, the one of largest
//! surface area until there are eight (the rule Wald et al. 2008 give for wide trees). obvhs's
//! conversion (Ylitie et al. 2017) instead fills a table of the best cost of seven ways to
//! distribute every binary node's subtree, 112 bytes per binary node; the greedy rule looks at
//! each node once.
//!
//! Subtrees of at most `max_prims` primitives become leaves; nodes are encoded as obvhs encodes
//! them (the same quantisation and child order), so the traversal reads both alike. Subtrees of
//! [`PARALLEL_MIN`] primitives or more are collapsed on rayon's threads and joined by
//! [`assemble`], as split.rs joins obvhs's conversions.

use super::morton::{Tree, LEAF};
use super::pages;
use glam::Vec3A;
use obvhs::aabb::Aabb;
use obvhs::cwbvh::node::CwBvhNode;
use obvhs::cwbvh::CwBvh;
use rayon::prelude::*;

/// Subtrees of fewer primitives are collapsed on the thread that reached them.
const PARALLEL_MIN: usize = 1 << 16;

/// The CWBVH of `tree`, with leaves of at most `max_prims` (1 to 3) primitives.
pub fn collapse(tree: &Tree, max_prims: u32) -> CwBvh {
    let n = tree.order.len();
    let c = Collapse {
        tree,
        max_prims: max_prims.clamp(1, 3),
    };
    let part = c.part((tree.root, 0, n));
    CwBvh {
        nodes: part.nodes,
        primitive_indices: part.primitive_indices,
        total_aabb: tree.aabb(tree.root, 0),
        exact_node_aabbs: None,
        uses_spatial_splits: false,
    }
}

/// A subtree of the binary tree: its reference and its range of sorted positions.
type Sub = (u32, usize, usize);

/// A converted subtree, numbered from 0 (its root) with its own primitive list.
pub struct Part {
    /// Root first.
    pub nodes: Vec<CwBvhNode>,
    /// The primitives, in the order the nodes' bases and offsets index.
    pub primitive_indices: Vec<u32>,
}

struct Collapse<'a> {
    tree: &'a Tree,
    max_prims: u32,
}

impl Collapse<'_> {
    /// The subtree `sub` converted, its inner children in parallel where it is large.
    fn part(&self, sub: Sub) -> Part {
        let mut part = Part {
            nodes: vec![CwBvhNode::default()],
            primitive_indices: Vec::new(),
        };
        if sub.2 - sub.1 < PARALLEL_MIN {
            part.primitive_indices.reserve(sub.2 - sub.1);
            self.node(&mut part, 0, sub);
            return part;
        }
        let (root, inner) = self.encode(sub, &mut part.primitive_indices);
        let parts: Vec<Part> = inner.as_slice().par_iter().map(|&c| self.part(c)).collect();
        assemble(root, part.primitive_indices, parts)
    }

    /// Writes the node for `sub` at `part.nodes[at]`, its inner children after every node
    /// written so far (side by side, as the layout wants), then their subtrees.
    fn node(&self, part: &mut Part, at: usize, sub: Sub) {
        let (mut node, inner) = self.encode(sub, &mut part.primitive_indices);
        let first = part.nodes.len();
        node.child_base_idx = first as u32;
        part.nodes.resize(first + inner.len(), CwBvhNode::default());
        part.nodes[at] = node;
        for (k, &child) in inner.as_slice().iter().enumerate() {
            self.node(part, first + k, child);
        }
    }

    /// The node for `sub`: its children chosen and quantised, its leaves' primitives appended
    /// to `primitive_indices` (its base), and its inner children in slot order. The child base
    /// is left for the caller.
    fn encode(&self, sub: Sub, primitive_indices: &mut Vec<u32>) -> (CwBvhNode, Inner) {
        let children = self.children(sub);
        let boxes = &children.boxes[..children.len];
        let node_box = self.tree.aabb(sub.0, sub.1);
        let slots = order_slots(&node_box, boxes);
        let mut out = quantise(&node_box, &slots, |i| boxes[i]);
        out.primitive_base_idx = primitive_indices.len() as u32;
        let mut inner = Inner::default();
        let mut offset = 0;
        for (s, c) in slots.iter().enumerate() {
            let Some(c) = *c else {
                continue;
            };
            let (r, lo, hi) = children.subs[c];
            let count = (hi - lo) as u32;
            if count <= self.max_prims {
                // The count in unary in the top three bits, the offset from the base in the
                // low five (at most 8 leaves of 3 primitives: 24).
                out.child_meta[s] = offset as u8 | (((1u32 << count) - 1) << 5) as u8;
                primitive_indices.extend_from_slice(&self.tree.order[lo..hi]);
                offset += count;
            } else {
                out.imask |= 1 << s;
                out.child_meta[s] = inner_meta(s);
                inner.push((r, lo, hi));
            }
        }
        (out, inner)
    }

    /// The up-to-eight binary descendants of `sub` that become its children: opened from its
    /// two children, each time the one of largest area among those that would otherwise need a
    /// node of their own, then among those that would be a leaf (more, tighter leaf boxes for
    /// free).
    fn children(&self, sub: Sub) -> Children {
        let (r, lo, hi) = sub;
        let mut out = Children {
            subs: [sub; 8],
            boxes: [Aabb::empty(); 8],
            len: 1,
        };
        if r & LEAF != 0 {
            // Only a tree of one primitive has a leaf at its root.
            out.boxes[0] = self.tree.aabb(r, lo);
            return out;
        }
        // Per child: may it be opened, and its key (would it need a node, its area).
        let mut keys = [(false, (false, 0.0f32)); 8];
        let set = |out: &mut Children, keys: &mut [(bool, (bool, f32)); 8], i: usize, c: Sub| {
            let aabb = self.tree.aabb(c.0, c.1);
            out.subs[i] = c;
            out.boxes[i] = aabb;
            let big = c.2 - c.1 > self.max_prims as usize;
            keys[i] = (c.0 & LEAF == 0, (big, aabb.half_area()));
        };
        let [a, b] = self.tree.children(r, lo, hi);
        set(&mut out, &mut keys, 0, a);
        set(&mut out, &mut keys, 1, b);
        out.len = 2;
        while out.len < 8 {
            let mut best: Option<(usize, (bool, f32))> = None;
            for (i, &(open, key)) in keys[..out.len].iter().enumerate() {
                if open && best.is_none_or(|(_, b)| key > b) {
                    best = Some((i, key));
                }
            }
            let Some((i, _)) = best else {
                break;
            };
            let (c, clo, chi) = out.subs[i];
            let [a, b] = self.tree.children(c, clo, chi);
            let len = out.len;
            set(&mut out, &mut keys, i, a);
            set(&mut out, &mut keys, len, b);
            out.len += 1;
        }
        out
    }
}

/// A node's children before they are placed in slots.
struct Children {
    subs: [Sub; 8],
    boxes: [Aabb; 8],
    len: usize,
}

/// A node's inner children, in slot order.
#[derive(Default)]
struct Inner {
    subs: [Sub; 8],
    len: usize,
}

impl Inner {
    fn push(&mut self, sub: Sub) {
        self.subs[self.len] = sub;
        self.len += 1;
    }
    fn as_slice(&self) -> &[Sub] {
        &self.subs[..self.len]
    }
    fn len(&self) -> usize {
        self.len
    }
}

/// A tree from a root node, the primitives of its leaf children (which its offsets index from
/// 0), and the converted subtrees of its inner children in slot order: the subtrees' roots
/// go to 1.., then each subtree's other nodes in turn; their primitives after the root's.
pub fn assemble(mut root: CwBvhNode, root_primitives: Vec<u32>, parts: Vec<Part>) -> Part {
    let k = parts.len();
    root.child_base_idx = 1;
    root.primitive_base_idx = 0;
    let mut nodes = pages::with_capacity(1 + parts.iter().map(|p| p.nodes.len()).sum::<usize>());
    nodes.push(root);
    let mut primitive_indices = root_primitives;
    primitive_indices.reserve(parts.iter().map(|p| p.primitive_indices.len()).sum());
    // Part j's root goes to 1 + j and its other nodes (from 1) after every part's root and the
    // nodes of the parts before it.
    let mut rest = 1 + k;
    let mut offsets = Vec::with_capacity(k);
    for part in &parts {
        offsets.push((rest, primitive_indices.len()));
        rest += part.nodes.len() - 1;
        primitive_indices.extend_from_slice(&part.primitive_indices);
    }
    let rebase = |node: &CwBvhNode, (node_offset, prim_offset): (usize, usize)| {
        let mut n = *node;
        // Children of a part's node i live at its own indices from 1, now from node_offset.
        n.child_base_idx = (n.child_base_idx as usize + node_offset - 1) as u32;
        n.primitive_base_idx = (n.primitive_base_idx as usize + prim_offset) as u32;
        n
    };
    for (part, &offset) in parts.iter().zip(&offsets) {
        nodes.push(rebase(&part.nodes[0], offset));
    }
    for (part, &offset) in parts.iter().zip(&offsets) {
        nodes.extend(part.nodes[1..].iter().map(|n| rebase(n, offset)));
    }
    Part {
        nodes,
        primitive_indices,
    }
}

/// The slot (0..8) of each child so that a ray's octant gives the near-to-far order the
/// traversal uses (bvh.glsl's `meta ^ oct_inv`): the cost of child c in slot s is the dot product
/// of the octant's sign vector with c's centre offset from the node's centre, and the cheapest
/// free pair is assigned first, as obvhs's conversion orders its nodes. The order only speeds the
/// walk up: any assignment finds the same hits. slots[s] is the child in slot s.
pub fn order_slots(node: &Aabb, children: &[Aabb]) -> [Option<usize>; 8] {
    // Every (child, slot) pair as one key, by cost and then by child and slot. Each unplaced
    // child keeps the least key of its free slots (its head); placing the least head each time
    // assigns the cheapest free pair (ties to the first child, then slot), as a search of all
    // free pairs per step does, and only the children that wanted the slot just taken look
    // again: about a hundred compares a node, where the search made eight passes of 64.
    let p = node.center();
    let k = children.len();
    let mut keys = [[0u64; 8]; 8];
    for (c, child) in children.iter().enumerate() {
        let v = child.center() - p;
        // Slot s's cost is d.v, d's signs from s's bits (-1 for a set bit: x in bit 2), which
        // glam sums as (dx vx + dy vy) + dz vz. With the signs exact, that is one of four sums
        // or its negation (rounding is symmetric), so four adds give the eight costs exactly.
        let (a, b) = (v.x + v.y, v.x - v.y);
        let costs = [a + v.z, a - v.z, b + v.z, b - v.z];
        for (s, cost) in costs.into_iter().enumerate() {
            keys[c][s] = u64::from(ordered(cost)) << 32 | (c * 8 + s) as u64;
            keys[c][7 - s] = u64::from(ordered(-cost)) << 32 | (c * 8 + 7 - s) as u64;
        }
    }
    let mut slots = [None; 8];
    let least_free = |keys: &[u64; 8], slots: &[Option<usize>; 8]| {
        keys.iter()
            .zip(slots)
            .filter(|(_, slot)| slot.is_none())
            .map(|(key, _)| *key)
            .min()
            .expect("fewer children than slots")
    };
    let mut heads = [u64::MAX; 8];
    for c in 0..k {
        heads[c] = least_free(&keys[c], &slots);
    }
    for _ in 0..k {
        // Placed children's heads are u64::MAX, above every key.
        let head = *heads[..k].iter().min().expect("a child");
        let (c, s) = ((head & 63) as usize >> 3, (head & 7) as usize);
        slots[s] = Some(c);
        heads[c] = u64::MAX;
        for other in 0..k {
            if heads[other] != u64::MAX && (heads[other] & 7) as usize == s {
                heads[other] = least_free(&keys[other], &slots);
            }
        }
    }
    slots
}

/// `x`'s bits mapped so that unsigned order is the order of `<`, -0 equal to 0 (as the search
/// compares them) for finite `x`.
fn ordered(x: f32) -> u32 {
    let bits = (x + 0.0).to_bits();
    if bits >> 31 != 0 {
        !bits
    } else {
        bits | 1 << 31
    }
}

/// The meta byte of an inner child in slot `s`: 001 in the top three bits, 24 + s in the low
/// five (the layout's marker, as obvhs writes it).
pub fn inner_meta(s: usize) -> u8 {
    (24 + s as u8) | 0b0010_0000
}

/// A compressed node over `node` with the planes of `child(i)` in each filled slot, as obvhs's
/// conversion quantises one: the box's minimum and a power-of-two scale per axis, each child's
/// planes rounded outward to 8 bits. Its meta bytes, masks and bases are left for the caller.
pub fn quantise(
    node: &Aabb,
    slots: &[Option<usize>; 8],
    child: impl Fn(usize) -> Aabb,
) -> CwBvhNode {
    let e = ((node.max - node.min).max(Vec3A::splat(1e-20)) * (1.0 / 255.0))
        .log2()
        .ceil()
        .exp2();
    let rcp_e = 1.0 / e;
    let exponent = |c: f32| (c.to_bits() >> 23) as u8;
    let mut n = CwBvhNode {
        p: node.min.into(),
        e: [exponent(e.x), exponent(e.y), exponent(e.z)],
        imask: 0,
        ..Default::default()
    };
    for (s, c) in slots.iter().enumerate() {
        let Some(c) = *c else {
            continue;
        };
        let b = child(c);
        let lo = ((b.min - node.min) * rcp_e)
            .floor()
            .clamp(Vec3A::ZERO, Vec3A::splat(255.0));
        let hi = ((b.max - node.min) * rcp_e)
            .ceil()
            .clamp(Vec3A::ZERO, Vec3A::splat(255.0));
        n.child_min_x[s] = lo.x as u8;
        n.child_min_y[s] = lo.y as u8;
        n.child_min_z[s] = lo.z as u8;
        n.child_max_x[s] = hi.x as u8;
        n.child_max_y[s] = hi.y as u8;
        n.child_max_z[s] = hi.z as u8;
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    /// obvhs's assignment as it writes it: eight searches of every free (child, slot) pair.
    fn order_by_search(node: &Aabb, children: &[Aabb]) -> [Option<usize>; 8] {
        let p = node.center();
        let cost = |c: usize, s: usize| {
            let d = Vec3A::new(
                if s & 0b100 != 0 { -1.0 } else { 1.0 },
                if s & 0b010 != 0 { -1.0 } else { 1.0 },
                if s & 0b001 != 0 { -1.0 } else { 1.0 },
            );
            d.dot(children[c].center() - p)
        };
        let mut slots = [None; 8];
        let mut assigned = [false; 8];
        loop {
            let mut best: Option<(usize, usize, f32)> = None;
            for c in (0..children.len()).filter(|&c| !assigned[c]) {
                for s in (0..8).filter(|&s| slots[s].is_none()) {
                    if best.is_none_or(|(_, _, b)| cost(c, s) < b) {
                        best = Some((c, s, cost(c, s)));
                    }
                }
            }
            let Some((c, s, _)) = best else {
                return slots;
            };
            slots[s] = Some(c);
            assigned[c] = true;
        }
    }

    #[test]
    fn sorted_pairs_assign_slots_as_the_search_does() {
        let boxes = super::super::morton::tests::boxes(8 * 3000, 11);
        for (trial, chunk) in boxes.chunks(8).enumerate() {
            // 1 to 8 children; every fourth trial on a grid, where costs tie.
            let k = trial % 8 + 1;
            let children: Vec<Aabb> = if trial % 4 == 0 {
                (0..k)
                    .map(|i| {
                        let c = Vec3A::new((i % 2) as f32, (i / 2 % 2) as f32, (i / 4) as f32);
                        Aabb::new(c, c + Vec3A::ONE)
                    })
                    .collect()
            } else {
                chunk[..k].to_vec()
            };
            let node = children.iter().fold(Aabb::empty(), |a, b| a.union(b));
            assert_eq!(
                order_slots(&node, &children),
                order_by_search(&node, &children),
                "trial {trial}"
            );
        }
    }
}
