//! The BVH2 to CWBVH conversion of a large tree on every core: obvhs's `bvh2_to_cwbvh` (the
//! cost-table collapse of Ylitie et al. 2017) runs on one thread and is most of a large build
//! (about 400 of the 600 ms of a 1M-triangle `fastest` build on the 2-core build machine), so the
//! tree's top is cut into the up to eight subtrees the root node will hold, each subtree is
//! converted by obvhs on its own thread, and the root is written over them here.
//!
//! The root is the one node not chosen by obvhs's cost model: its children are the BVH2's
//! descendants found by splitting the one of largest surface area until there are eight, where
//! the cost model picks the eight that minimise the SAH cost; for a tree of many primitives both
//! give the root eight inner children of about the same boxes (the `bvh` bench prints the SAH
//! cost beside the build time). Everything below the root is obvhs's conversion.

use super::collapse::{assemble, inner_meta, order_slots, quantise, Part};
use obvhs::aabb::Aabb;
use obvhs::bvh2::node::Bvh2Node;
use obvhs::bvh2::Bvh2;
use obvhs::cwbvh::bvh2_to_cwbvh::bvh2_to_cwbvh;
use obvhs::cwbvh::node::CwBvhNode;
use obvhs::cwbvh::CwBvh;
use rayon::prelude::*;

/// Fewer primitives than this are converted whole, on one thread: the conversion takes a few
/// tens of milliseconds there at most. A constant, not a function of the core count, so a scene's
/// tree is the same on every machine.
pub const SPLIT_MIN_PRIMITIVES: usize = 1 << 16;

/// The CWBVH of `bvh2` (one primitive per BVH2 leaf, as PLOC builds it), with at most
/// `max_prims_per_leaf` primitives per CWBVH leaf: converted in subtrees on rayon's threads where
/// it has [`SPLIT_MIN_PRIMITIVES`] or more, else by obvhs in one piece.
pub fn to_cwbvh(bvh2: &Bvh2, max_prims_per_leaf: u32) -> CwBvh {
    let whole = || bvh2_to_cwbvh(bvh2, max_prims_per_leaf, true, false);
    if bvh2.primitive_indices.len() < SPLIT_MIN_PRIMITIVES || bvh2.nodes.is_empty() {
        return whole();
    }
    let Some(tops) = top_subtrees(bvh2) else {
        return whole();
    };
    let root_box = *bvh2.nodes[0].aabb();
    let slots = order_slots(
        &root_box,
        &tops
            .iter()
            .map(|&t| *bvh2.nodes[t as usize].aabb())
            .collect::<Vec<_>>(),
    );
    // The subtrees in slot order: the root's inner children are stored in that order.
    let ordered: Vec<u32> = slots.iter().flatten().map(|&i| tops[i]).collect();
    let parts: Vec<CwBvh> = ordered
        .par_iter()
        .map(|&top| bvh2_to_cwbvh(&subtree(bvh2, top), max_prims_per_leaf, true, false))
        .collect();

    let root = encode_root(&root_box, &slots, |i| *bvh2.nodes[tops[i] as usize].aabb());
    let parts = parts
        .into_iter()
        .map(|p| Part {
            nodes: p.nodes,
            primitive_indices: p.primitive_indices,
        })
        .collect();
    let whole = assemble(root, Vec::new(), parts);
    CwBvh {
        nodes: whole.nodes,
        primitive_indices: whole.primitive_indices,
        total_aabb: root_box,
        exact_node_aabbs: None,
        uses_spatial_splits: bvh2.uses_spatial_splits,
    }
}

/// The root's children: up to eight inner BVH2 nodes, found by splitting the one of largest
/// surface area, starting from the root; None where a leaf would be among them (a primitive as
/// large as a good part of the scene), which the whole conversion handles.
fn top_subtrees(bvh2: &Bvh2) -> Option<Vec<u32>> {
    let mut tops = vec![0u32];
    while tops.len() < 8 {
        let (i, _) = tops
            .iter()
            .enumerate()
            .filter(|(_, &t)| !bvh2.nodes[t as usize].is_leaf())
            .max_by(|a, b| {
                let area = |t: u32| bvh2.nodes[t as usize].aabb().half_area();
                area(*a.1).total_cmp(&area(*b.1))
            })?;
        let first = bvh2.nodes[tops[i] as usize].first_index;
        tops[i] = first;
        tops.push(first + 1);
    }
    if tops.iter().any(|&t| bvh2.nodes[t as usize].is_leaf()) {
        return None;
    }
    Some(tops)
}

/// The subtree of `bvh2` under `top` as a tree of its own: nodes renumbered from 0 with each
/// inner node's children side by side, leaves indexing their own primitive list, which holds the
/// original primitive indices.
fn subtree(bvh2: &Bvh2, top: u32) -> Bvh2 {
    let mut nodes: Vec<Bvh2Node> = vec![bvh2.nodes[top as usize]];
    let mut primitive_indices = Vec::new();
    // Breadth first: nodes[i] is a copy of the old node at old[i], written over as it is visited.
    let mut old = vec![top];
    let mut i = 0;
    while i < nodes.len() {
        let node = bvh2.nodes[old[i] as usize];
        if node.is_leaf() {
            let first = primitive_indices.len() as u32;
            for p in 0..node.prim_count {
                primitive_indices.push(bvh2.primitive_indices[(node.first_index + p) as usize]);
            }
            nodes[i] = Bvh2Node::new(*node.aabb(), node.prim_count, first);
        } else {
            let children = nodes.len() as u32;
            for c in [node.first_index, node.first_index + 1] {
                nodes.push(bvh2.nodes[c as usize]);
                old.push(c);
            }
            nodes[i] = Bvh2Node::new(*node.aabb(), 0, children);
        }
        i += 1;
    }
    Bvh2 {
        nodes,
        primitive_indices,
        uses_spatial_splits: bvh2.uses_spatial_splits,
        ..Default::default()
    }
}

/// The compressed root node over `node` with an inner child `child(i)` in each filled slot, as
/// obvhs's conversion quantises a node: the box's minimum and a power-of-two scale per axis, each
/// child's planes rounded outward to 8 bits.
fn encode_root(
    node: &Aabb,
    slots: &[Option<usize>; 8],
    child: impl Fn(usize) -> Aabb,
) -> CwBvhNode {
    let mut n = quantise(node, slots, child);
    for (s, c) in slots.iter().enumerate() {
        if c.is_some() {
            n.imask |= 1 << s;
            n.child_meta[s] = inner_meta(s);
        }
    }
    n
}
