// Ray queries against the scene's BVH: the provider of SurfaceHit, scene_closest and scene_any
// that shaders/include/trace.glsl calls (see the interface in the tracer's notes). Its CPU twin is
// src/bvh/traverse.rs (same node test, same order, same stack), and src/bvh/mod.rs writes the
// layout read here: change them together.
//
// The tree is a compressed eight-wide BVH (Ylitie, Karras and Laine 2017) built by obvhs; every
// coordinate is relative to the camera eye. Traversal is iterative: a node's hit children are one
// bit group (nearest first, by the ray's octant), a group with children left is pushed, and a short
// stack (BVH_STACK_SIZE, from the tree's depth: the plan's bvh_stack_size) holds them.
#ifndef LAMPA_BVH_GLSL
#define LAMPA_BVH_GLSL

#extension GL_EXT_control_flow_attributes : require

#include "bits.glsl"
#include "normalize.glsl"

// The BVH's three buffers are bindings 2..4 of set 0, right after bindings.glsl's lights (0) and
// materials (1), and a list's records are 9 (BvhList below); build.rs makes them
// `shaders::binding::BVH_*`.

#define PRIM_TRIANGLE 0u
#define PRIM_SPHERE 1u
#define PRIM_RECTANGLE 2u
#define PRIM_MATERIAL_MASK 0x3fffffffu

// The stack's entries: at most src/bvh's STACK_SIZE (it refuses deeper trees), and the plan sets
// it to what a walk of the tree pushes at most (bvh::stack_entries, rounded up), so that lavapipe
// keeps a smaller stack per lane and the ladder (BVH_PUSH) has no step never used.
layout(constant_id = 40) const uint BVH_STACK_SIZE = 32u;

// Whether every node index fits 16 bits (at most bvh::SMALL_NODES nodes, src/bvh/mod.rs): a stack
// entry is then one word, its child base in bits 8..23 between the hit bits (24..31) and the
// inner mask (0..7). llvmpipe (Mesa 22.3) writes and reads a private array at a per-lane index
// lane by lane with a branch each, per component, so a one-word entry halves the push's and the
// pop's cost: the bunny's trace pass min 72.4 -> 70.9 ms, the 58,784-triangle bunny's 91.9 ->
// 89.5 (alternating runs, every run faster).
layout(constant_id = 48) const bool BVH_SMALL = false;

// The kinds of primitive the scene has (the plan reads them off the BVH's records): llvmpipe runs
// both sides of a branch its lanes may split on, masked, so every primitive test would otherwise
// pay for all three intersection routines, and every hit for all three normals.
// A kernel compiled with LAMPA_WITHOUT_TRIANGLES or LAMPA_WITHOUT_SPHERES (a variant, build.rs)
// has no code for that kind at all, not only code a constant makes dead: lavapipe inlines and
// optimises dead code at every call site before it drops it.
#ifdef LAMPA_WITHOUT_TRIANGLES
const bool HAS_TRIANGLES = false;
#else
layout(constant_id = 42) const bool HAS_TRIANGLES = true;
#endif
#ifdef LAMPA_WITHOUT_SPHERES
const bool HAS_SPHERES = false;
#else
layout(constant_id = 43) const bool HAS_SPHERES = true;
#endif
layout(constant_id = 44) const bool HAS_RECTANGLES = true;
// With one kind, no header is read to tell them apart.
const bool ONE_KIND = uint(HAS_TRIANGLES) + uint(HAS_SPHERES) + uint(HAS_RECTANGLES) == 1u;

// A scene of a few primitives has no tree (src/bvh/mod.rs's build_list): its records are a list in
// kind order, so many of each, and every ray tests them all, each record in a step of its own
// whose index and kind are known when the pipeline is built (bvh_list_walk). All zero: walk the
// tree.
layout(constant_id = 45) const uint LIST_TRIANGLES = 0u;
layout(constant_id = 46) const uint LIST_SPHERES = 0u;
layout(constant_id = 47) const uint LIST_RECTANGLES = 0u;
// Whether those records are a list beside a tree rather than the whole scene (bvh::BESIDE_LIMIT):
// the records first, tested by every ray before it walks the tree, which holds the rest. HAS_*
// above then say what the tree holds.
layout(constant_id = 49) const bool LIST_BESIDE_TREE = false;
// A list and no tree. (Sums and products rather than || and &&: glslang wrote the logical
// operators on specialisation constants here as SPIR-V that used an undefined id: the glslang
// crate 0.9, caught by the validation layer.)
const uint LIST_BESIDE = uint(LIST_BESIDE_TREE);
const bool LIST = (1u - LIST_BESIDE) * (LIST_TRIANGLES + LIST_SPHERES + LIST_RECTANGLES) > 0u;
// The kinds a closest hit may be of: the tree's and the list's beside it.
const bool HIT_TRIANGLES = uint(HAS_TRIANGLES) + LIST_BESIDE * LIST_TRIANGLES > 0u;
const bool HIT_SPHERES = uint(HAS_SPHERES) + LIST_BESIDE * LIST_SPHERES > 0u;
const bool HIT_RECTANGLES = uint(HAS_RECTANGLES) + LIST_BESIDE * LIST_RECTANGLES > 0u;
const bool HIT_ONE_KIND = uint(HIT_TRIANGLES) + uint(HIT_SPHERES) + uint(HIT_RECTANGLES) == 1u;

// Both read as storage texel buffers of RGBA32UI texels, not SSBOs: lavapipe (Mesa 22.3) turns an
// SSBO read at a per-lane index into a loop over the lanes with a bounds-checked branch per lane
// and component (20 for a node), where a texel load is one 16-byte load per lane, unbranched.
// Storage (imageLoad), not uniform (texelFetch) texel buffers: lp_bld_sample_soa.c builds a
// texelFetch of any format but RGBA8 UNORM as a function call, around which every live vector
// register is saved and restored, and an imageLoad inline. The same loads, so the same images:
// the bunny's kernel 7.8% fewer instructions, Whitted's 2.3% (jit-instructions.sh).
// 5 texels per node: obvhs's CwBvhNode, 80 bytes, little-endian bytes.
layout(set = 0, binding = 2, rgba32ui) uniform readonly uimageBuffer bvh_nodes;
// 4 texels per primitive (float bits): see GpuPrimitive in src/bvh/mod.rs; the last word is
// kind << 30 | material.
layout(set = 0, binding = 3, rgba32ui) uniform readonly uimageBuffer bvh_primitives;
// The list's records again (for a tree, the first primitives, never read) as a uniform block:
// bvh_load_list reads each at a constant offset before any branch, which llvmpipe loads once for
// all lanes, where a texel load is a gather per lane. Bound to at most LIST_LIMIT records
// (src/passes/trace.rs).
const uint LIST_COUNT = LIST_TRIANGLES + LIST_SPHERES + LIST_RECTANGLES;
const uint LIST_ROWS = 4u * (LIST_COUNT > 0u ? LIST_COUNT : 1u);
layout(std140, set = 0, binding = 9) uniform BvhList { uvec4 bvh_list_rows[LIST_ROWS]; };
#ifndef LAMPA_BVH_LIST_ONLY
// The root's box (src/bvh's GpuRootBox): the union of the root's children in its quantised frame,
// one step wider, which a ray misses only where it misses every child. Read by bvh_load_root.
layout(std140, set = 0, binding = 12) uniform BvhRoot {
    vec4 bvh_root_origin;
    vec4 bvh_root_scale;
    vec4 bvh_root_lo;
    vec4 bvh_root_hi;
    uvec4 bvh_root_node[5];
    // The root's child planes as floats, four children a vec4 (GpuRootBox::planes): index
    // 4 * axis + 2 * side + half, side 0 the minima, 1 the maxima.
    vec4 bvh_root_planes[12];
};
#endif
// 3 texels per primitive (float bits): a triangle's corner shading normals. Read at a closest
// triangle hit, inside the walk's branches, so a texel buffer for the same reason.
layout(set = 0, binding = 4, rgba32ui) uniform readonly uimageBuffer bvh_normals;

struct SurfaceHit {
    float t;               // distance along the unit ray direction
    vec3 position;         // camera-relative hit point
    vec3 geometric_normal; // unit; triangles: normalize((p1-p0) x (p2-p0)); spheres: outward;
                           // rectangles: their normal. Not flipped towards the ray.
    vec3 shading_normal;   // unit; triangles: barycentric corner normals renormalised (zero ->
                           // geometric); spheres, rectangles: the geometric normal
    uint material;         // GPU material index (front)
    uint primitive;        // index in the BVH's primitive (leaf) order
};

#ifdef BVH_COUNT_WORK
// Node visits and primitive tests of the current invocation, for tests and bench counters.
uint bvh_work_nodes = 0u;
uint bvh_work_prims = 0u;
#endif

#ifdef TRACE_COUNT_RAYS
#extension GL_KHR_shader_subgroup_basic : require
// See trace.glsl, which declares it here where a kernel walks a BVH, so that the walks count too.
#define LAMPA_COUNT_RAYS_DECLARED
layout(constant_id = 26) const bool COUNT_RAYS = false;
// The tree walks' work in this invocation, where the plan counts rays (bench's `walk`): [0] for
// closest-hit queries, [1] for shadow rays; x node tests, y node-loop slots, z primitive tests, w
// primitive-loop slots. A subgroup's lanes run a loop in lockstep until its last lane leaves it,
// so every turn of the node or primitive loop costs the whole subgroup, whichever lanes test
// anything: a slot is one lane of one such turn (the subgroup's first active lane adds the
// subgroup's size), and tests over slots is the share of the loop's lanes that did work.
uvec4 bvh_walk_work[2] = uvec4[2](uvec4(0u), uvec4(0u));

// One turn of a walk loop (`primitives`: the primitive loop, else the node loop) in which this
// lane tests something where `works`.
void bvh_count_turn(bool any, bool primitives, bool works) {
    if (COUNT_RAYS) {
        uvec2 add = uvec2(works ? 1u : 0u, subgroupElect() ? gl_SubgroupSize : 0u);
        uint q = any ? 1u : 0u;
        if (primitives) {
            bvh_walk_work[q].zw += add;
        } else {
            bvh_walk_work[q].xy += add;
        }
    }
}
#endif

// Same guard as MIN_DIRECTION in src/bvh/traverse.rs: 1/d stays finite, so the slab test never
// computes 0 * inf.
const float BVH_MIN_DIRECTION = 1e-20;

struct BvhRay {
    vec3 origin;
    vec3 dir;
    vec3 inv_dir;
    uint oct_inv;   // bit 2: +x, 1: +y, 0: +z
    // Watertight triangle test (Woop, Benthin, Wald 2013): the axis of largest |dir| (kz) is z,
    // the other two follow it in cyclic order (bvh_rotate), and the shear maps dir to +z. The
    // paper swaps x and y where dir[kz] < 0, to keep the winding; the test takes either sign of
    // u, v, w, and the swap only negates them and det exactly (and tz), so t and the barycentrics
    // are the same to the bit. Without it, x and y are kz's rotation alone, and each corner's
    // permutation needs two masks (kz == 0, kz == 1) where three indices needed six.
    uint kz;
    vec3 shear;
};

// v's coordinates rotated to (kx, ky, kz) = (kz + 1, kz + 2, kz) mod 3.
vec3 bvh_rotate(BvhRay r, vec3 v) {
    return r.kz == 0u ? v.yzx : (r.kz == 1u ? v.zxy : v);
}

BvhRay bvh_ray(vec3 origin, vec3 dir) {
    BvhRay r;
    r.origin = origin;
    r.dir = dir;
    vec3 guarded = dir;
    for (int i = 0; i < 3; ++i) {
        if (abs(dir[i]) < BVH_MIN_DIRECTION) {
            guarded[i] = dir[i] < 0.0 ? -BVH_MIN_DIRECTION : BVH_MIN_DIRECTION;
        }
    }
    r.inv_dir = 1.0 / guarded;
    r.oct_inv = (dir.x < 0.0 ? 0u : 4u) | (dir.y < 0.0 ? 0u : 2u) | (dir.z < 0.0 ? 0u : 1u);
    vec3 a = abs(dir);
    r.kz = a.x > a.y ? (a.x > a.z ? 0u : 2u) : (a.y > a.z ? 1u : 2u);
    vec3 d = bvh_rotate(r, dir);
    r.shear = vec3(d.x / d.z, d.y / d.z, 1.0 / d.z);
    return r;
}

vec4 bvh_prim_row(uint prim, uint row) {
    return uintBitsToFloat(imageLoad(bvh_primitives, int(4u * prim + row)));
}

vec3 bvh_normal(uint prim, uint corner) {
    return uintBitsToFloat(imageLoad(bvh_normals, int(3u * prim + corner)).xyz);
}

uint bvh_prim_header(uint prim) {
    return imageLoad(bvh_primitives, int(4u * prim + 3u)).w;
}

// Watertight ray/triangle through corners p0, p1, p2 (rows 0..2): t in (0, t_max), and the
// barycentrics of the three corners as `uvwd.xyz / uvwd.w` (bvh_bary). Undivided, so that the
// walk divides once, for the nearest hit, not at every triangle it meets: three of the four
// divisions of the test (the same quotients, so the same hits and images).
bool bvh_triangle(BvhRay r, vec4 p0, vec4 p1, vec4 p2, float t_max, out float t, out vec4 uvwd) {
    vec3 a = bvh_rotate(r, p0.xyz - r.origin);
    vec3 b = bvh_rotate(r, p1.xyz - r.origin);
    vec3 c = bvh_rotate(r, p2.xyz - r.origin);
    // The three corners side by side (a, b, c as x, y, z): the same arithmetic per corner as one
    // at a time, in fewer instructions for lavapipe's NIR passes (bvh_node_hits says why).
    vec3 z = vec3(a.z, b.z, c.z);
    vec3 x = vec3(a.x, b.x, c.x) - r.shear.x * z;
    vec3 y = vec3(a.y, b.y, c.y) - r.shear.y * z;
    // u = cx by - cy bx, v = ax cy - ay cx, w = bx ay - by ax.
    vec3 uvw = x.zxy * y.yzx - y.zxy * x.yzx;
    if (any(lessThan(uvw, vec3(0.0))) && any(greaterThan(uvw, vec3(0.0)))) {
        return false;
    }
    float det = uvw.x + uvw.y + uvw.z;
    if (det == 0.0) {
        return false;
    }
    vec3 sz = r.shear.z * z;
    float tz = uvw.x * sz.x + uvw.y * sz.y + uvw.z * sz.z;
    t = tz / det;
    uvwd = vec4(uvw, det);
    return t > 0.0 && t < t_max;
}

// The unit sphere in the primitive's frame (an ellipsoid in the world): the careful quadratic of
// Ray Tracing Gems chapter 7, as solve_unit_sphere in src/bvh/mod.rs. Rows 0..2: the world to
// unit-sphere transform.
bool bvh_sphere(BvhRay r, vec4 r0, vec4 r1, vec4 r2, float t_max, out float t) {
    vec3 o = vec3(dot(r0.xyz, r.origin), dot(r1.xyz, r.origin), dot(r2.xyz, r.origin))
           + vec3(r0.w, r1.w, r2.w);
    vec3 d = vec3(dot(r0.xyz, r.dir), dot(r1.xyz, r.dir), dot(r2.xyz, r.dir));
    float qa = dot(d, d);
    float qa_inverse = 1.0 / qa;
    float qb = -dot(o, d);
    vec3 closest = o + (qb * qa_inverse) * d;
    float disc = qa * (1.0 - dot(closest, closest));
    if (!(disc >= 0.0) || qa == 0.0) {
        return false;
    }
    float qc = dot(o, o) - 1.0;
    float q = qb + (qb >= 0.0 ? 1.0 : -1.0) * sqrt(disc);
    float t0 = q == 0.0 ? 0.0 : qc / q;
    float t1 = q == 0.0 ? 0.0 : q * qa_inverse;
    float near_t = min(t0, t1);
    float far_t = max(t0, t1);
    if (near_t > 0.0 && near_t < t_max) {
        t = near_t;
        return true;
    }
    t = far_t;
    return far_t > 0.0 && far_t < t_max;
}

// src/bvh's RECTANGLE_MARGIN: walls meeting at an edge are watertight at the seam.
const float BVH_RECTANGLE_MARGIN = 1.0 / 262144.0;

// Rows: centre, normal, and the two edge duals.
bool bvh_rectangle(BvhRay r, vec4 c, vec4 n, vec4 du, vec4 dv, float t_max, out float t) {
    float denom = dot(r.dir, n.xyz);
    if (denom == 0.0) {
        return false;
    }
    t = dot(c.xyz - r.origin, n.xyz) / denom;
    vec3 q = r.origin + t * r.dir - c.xyz;
    float edge = 1.0 + BVH_RECTANGLE_MARGIN;
    return t > 0.0 && t < t_max && abs(dot(q, du.xyz)) <= edge && abs(dot(q, dv.xyz)) <= edge;
}

// The barycentrics of bvh_triangle's `uvwd`.
vec3 bvh_bary(vec4 uvwd) {
    return uvwd.xyz / uvwd.w;
}

// The hit of one primitive; `uvwd` as bvh_triangle's (other kinds: (1, 0, 0, 1)).
bool bvh_primitive(BvhRay r, uint prim, float t_max, out float t, out vec4 uvwd) {
#ifdef BVH_COUNT_WORK
    bvh_work_prims += 1u;
#endif
    uint kind = ONE_KIND ? 0u : bvh_prim_header(prim) >> 30;
    uvwd = vec4(1.0, 0.0, 0.0, 1.0);
    vec4 r0 = bvh_prim_row(prim, 0u);
    vec4 r1 = bvh_prim_row(prim, 1u);
    vec4 r2 = bvh_prim_row(prim, 2u);
#ifndef LAMPA_WITHOUT_TRIANGLES
    if (HAS_TRIANGLES && (ONE_KIND || kind == PRIM_TRIANGLE)) {
        return bvh_triangle(r, r0, r1, r2, t_max, t, uvwd);
    }
#endif
#ifndef LAMPA_WITHOUT_SPHERES
    if (HAS_SPHERES && (ONE_KIND || kind == PRIM_SPHERE)) {
        return bvh_sphere(r, r0, r1, r2, t_max, t);
    }
#endif
    if (HAS_RECTANGLES) {
        return bvh_rectangle(r, r0, r1, r2, bvh_prim_row(prim, 3u), t_max, t);
    }
    return false;
}

// A word's four bytes, lowest first.
uvec4 bvh_bytes(uint word) {
    return (uvec4(word) >> uvec4(0u, 8u, 16u, 24u)) & 0xffu;
}

// The hit bits of four children of a node (bvh_node_test's), from their near and far planes
// per axis (the quantised planes as floats, four children a vec4) and their packed meta bytes.
uint bvh_half_hits(BvhRay r, vec3 adjusted_inv, vec3 adjusted_origin, vec4 near_x, vec4 far_x,
                   vec4 near_y, vec4 far_y, vec4 near_z, vec4 far_z, uint meta4, float t_max) {
    vec4 t_near_x = near_x * adjusted_inv.x + adjusted_origin.x;
    vec4 t_near_y = near_y * adjusted_inv.y + adjusted_origin.y;
    vec4 t_near_z = near_z * adjusted_inv.z + adjusted_origin.z;
    vec4 t_far_x = far_x * adjusted_inv.x + adjusted_origin.x;
    vec4 t_far_y = far_y * adjusted_inv.y + adjusted_origin.y;
    vec4 t_far_z = far_z * adjusted_inv.z + adjusted_origin.z;
    ivec4 t0_bits = max(max(floatBitsToInt(t_near_x), floatBitsToInt(t_near_y)),
                        max(floatBitsToInt(t_near_z), ivec4(0)));
    ivec4 t1_bits = min(min(floatBitsToInt(t_far_x), floatBitsToInt(t_far_y)),
                        min(floatBitsToInt(t_far_z), ivec4(floatBitsToInt(t_max))));
    vec4 t0 = intBitsToFloat(t0_bits);
    vec4 t1 = intBitsToFloat(t1_bits);
    uint inner4 = ((meta4 & (meta4 << 1u)) >> 4u) & 0x01010101u;
    uvec4 bit = bvh_bytes((meta4 ^ inner4 * r.oct_inv) & 0x1f1f1f1fu);
    uvec4 count = bvh_bytes((meta4 >> 5u) & 0x07070707u);
    uvec4 add = mix(uvec4(0u), count << bit, lessThanEqual(t0, t1));
    return (add.x | add.y) | (add.z | add.w);
}

// The hit mask of one node, as node_hits in src/bvh/traverse.rs: bits 24..32 the inner children
// met (at 24 + (slot ^ octant): the highest bit is the nearest), bits 0..24 the leaf primitives met
// (offsets from the node's primitive base).
// `n0`..`n4`: the node's five texels.
uint bvh_node_test(BvhRay r, uvec4 n0, uvec4 n1, uvec4 n2, uvec4 n3, uvec4 n4, float t_max,
                   out uvec2 bases, out uint imask) {
#ifdef BVH_COUNT_WORK
    bvh_work_nodes += 1u;
#endif
    bases = n1.xy;
    imask = n0.w >> 24;
    vec3 p = uintBitsToFloat(n0.xyz);
    uvec3 e = (uvec3(n0.w) >> uvec3(0u, 8u, 16u)) & 0xffu;
    vec3 adjusted_inv = uintBitsToFloat(e << 23) * r.inv_dir;
    vec3 adjusted_origin = (p - r.origin) * r.inv_dir;
    // Per axis, the words of the near and far planes: min for a positive direction, else max.
    uvec2 lo_x = r.inv_dir.x < 0.0 ? n2.zw : n2.xy;
    uvec2 hi_x = r.inv_dir.x < 0.0 ? n2.xy : n2.zw;
    uvec2 lo_y = r.inv_dir.y < 0.0 ? n3.zw : n3.xy;
    uvec2 hi_y = r.inv_dir.y < 0.0 ? n3.xy : n3.zw;
    uvec2 lo_z = r.inv_dir.z < 0.0 ? n4.zw : n4.xy;
    uvec2 hi_z = r.inv_dir.z < 0.0 ? n4.xy : n4.zw;
    // Four children at a time, one byte of each word a component: the same arithmetic per child
    // as one at a time, in a quarter of the instructions for lavapipe's NIR passes to run over
    // (its SoA code is the same). An empty slot's meta byte is 0, which adds no bit.
    //
    // The entry and exit distances are the largest and smallest of the slabs' by their bits as
    // signed integers: llvmpipe's float min and max return the other operand for a NaN, three
    // instructions each (min, an unordered compare, a blend), where an integer one is one. The
    // integer order is the float order for floats of either sign against one that is at least
    // +0.0, so the entry distance (which takes 0.0 in) is the float maximum, and the exit
    // distance the float minimum or, where some slab's exit is negative, a negative value, a
    // miss either way; a -0.0 among negative exits alone can make it -0.0 and a met child of a
    // box behind the origin, so never a child missed (a unit test in src/bvh/traverse.rs, which
    // takes them the same way, holds it to the float test). No NaN arises: inv_dir is finite
    // (BVH_MIN_DIRECTION) and a node's scale at most 2^40. The child bits of four children at
    // once from their packed meta bytes: an inner child's byte (0b001_11xxx) gets the ray's
    // octant in its low bits, a leaf's its primitive offset.
    //
    // `sh tests/benches/jit-instructions.sh assets/scenes/bunny.toml` (callgrind's count of the
    // JIT code's instructions, which repeats to the instruction where this machine's timings
    // wander 2x): the kernel's 3,211 M instructions became 2,903 M with the integer distances
    // and 2,818 M with the packed meta bytes too (the texel-fetch functions' 947 M the same, so
    // the same nodes and primitives).
    uint hits = 0u;
    [[unroll]] for (uint h = 0u; h < 2u; ++h) {
        hits |= bvh_half_hits(r, adjusted_inv, adjusted_origin, vec4(bvh_bytes(lo_x[h])),
                              vec4(bvh_bytes(hi_x[h])), vec4(bvh_bytes(lo_y[h])),
                              vec4(bvh_bytes(hi_y[h])), vec4(bvh_bytes(lo_z[h])),
                              vec4(bvh_bytes(hi_z[h])), h == 0u ? n1.z : n1.w, t_max);
    }
    return hits;
}

// bvh_node_test of node `node` of bvh_nodes.
uint bvh_node_hits(BvhRay r, uint node, float t_max, out uvec2 bases, out uint imask) {
    return bvh_node_test(r, imageLoad(bvh_nodes, int(5u * node)),
                         imageLoad(bvh_nodes, int(5u * node + 1u)),
                         imageLoad(bvh_nodes, int(5u * node + 2u)),
                         imageLoad(bvh_nodes, int(5u * node + 3u)),
                         imageLoad(bvh_nodes, int(5u * node + 4u)), t_max, bases, imask);
}

// The list's rows, loaded from the uniform block once per invocation by bvh_load_list, which
// every kernel including this file calls first, before any branch. lavapipe (Mesa 22.3) reads a
// uniform block inside a loop or branch as a gather per component and lane, whatever the offset
// (a Whitted kernel's profile: read where the walks use them, the records' rows were most of its
// gathers and the walks' loops a fifth of its samples); loaded before, each is one load for all
// lanes, and the walks read them from registers.
//
// The words of the records that do not move with the camera (a sphere's linear map, a rectangle's
// normal and edge duals: src/bvh's list_eye_free_words) and the headers are specialisation
// constants instead (the plan's list_specialisation, bvh_list_rows.glsl): lavapipe folds them
// into the tests (a sphere's map is mostly zeros) and they take no register across the Trace
// loop, where the rows loaded from the block were 80 live vectors for Whitted's five records (its
// profile had a third of its samples on moves to and from the spill area). The camera-relative
// words (a sphere's offset, a rectangle's centre, a triangle's corners) stay in the block, so a
// camera move keeps the pipeline (tests/it/replan.rs); as constants too they made every camera
// move build it again, a third of a second on lavapipe.
vec4 bvh_list_cache[LIST_ROWS];
#include "bvh_list_rows.glsl"
// The root's box, loaded with the list's rows before any branch, for the reason they are: read
// where the walk tests it, Mesa 22.3 gathered it lane by lane at every walk (the bunny's kernel
// 5.1% more instructions there, against 1.1% loaded here; on Mesa 25, 3.5% and 6.2% fewer).
vec3 bvh_root_cache[4];
// The root node's first two texels (its bases, exponents, inner mask and meta bytes) and its
// planes as floats, loaded there too, for the reason below (bvh_walk).
uvec4 bvh_root_node_cache[2];
vec4 bvh_root_planes_cache[12];
void bvh_load_root() {
#ifndef LAMPA_BVH_LIST_ONLY
    bvh_root_cache[0] = bvh_root_origin.xyz;
    bvh_root_cache[1] = bvh_root_scale.xyz;
    bvh_root_cache[2] = bvh_root_lo.xyz;
    bvh_root_cache[3] = bvh_root_hi.xyz;
    [[unroll]] for (uint i = 0u; i < 2u; ++i) {
        bvh_root_node_cache[i] = bvh_root_node[i];
    }
    [[unroll]] for (uint i = 0u; i < 12u; ++i) {
        bvh_root_planes_cache[i] = bvh_root_planes[i];
    }
#endif
}
void bvh_load_list() {
    [[unroll]] for (uint k = 0u; k < 4u * LIST_COUNT; ++k) {
        bvh_list_cache[k] = uintBitsToFloat(bvh_list_rows[k]);
    }
    bvh_list_load_constants();
    bvh_load_root();
}

// Record i of the list's rows: the same values as the buffer's, the eye-free words from the
// constants (i's kind is known once the loops are unrolled).
vec4 bvh_list_row(uint i, uint row) {
    vec4 cached = bvh_list_cache[4u * i + row];
    bool sphere = i >= LIST_TRIANGLES && i < LIST_TRIANGLES + LIST_SPHERES;
    bool rectangle = i >= LIST_TRIANGLES + LIST_SPHERES;
    if (sphere && row < 3u) {
        return vec4(bvh_list_fixed[3u * i + row], cached.w);
    }
    if (rectangle && row > 0u) {
        return vec4(bvh_list_fixed[3u * i + row - 1u], cached.w);
    }
    return cached;
}

// bvh_walk without a tree: every record in turn, in record order (as walk in
// src/bvh/traverse.rs), each hit nearer than the nearest so far kept. The loops are unrolled when
// the pipeline is built (their lengths are specialisation constants), so each record's rows are
// registers at a constant index. They hold no early exit for an any-hit query: with one (a return
// in the loop), lavapipe 22.3 kept both walks' loops as loops, which read the rows at a per-lane
// index. An any-hit query of a few records gains nothing from stopping early anyway: its lanes
// run in lockstep until the last one stops. Written out by hand instead, LIST_LIMIT steps at every
// call site, the dead ones took lavapipe half a second to compile away.
bool bvh_list_walk(BvhRay r, inout float best_t, inout uint best_prim, inout vec3 best_bary) {
    float t;
    vec4 uvwd;
#ifndef LAMPA_WITHOUT_TRIANGLES
    [[unroll]] for (uint i = 0u; i < LIST_TRIANGLES; ++i) {
#ifdef BVH_COUNT_WORK
        bvh_work_prims += 1u;
#endif
        if (bvh_triangle(r, bvh_list_row(i, 0u), bvh_list_row(i, 1u), bvh_list_row(i, 2u),
                         best_t, t, uvwd)) {
            best_t = t;
            best_prim = i;
            best_bary = bvh_bary(uvwd);
        }
    }
#endif
#ifndef LAMPA_WITHOUT_SPHERES
    [[unroll]] for (uint i = LIST_TRIANGLES; i < LIST_TRIANGLES + LIST_SPHERES; ++i) {
#ifdef BVH_COUNT_WORK
        bvh_work_prims += 1u;
#endif
        if (bvh_sphere(r, bvh_list_row(i, 0u), bvh_list_row(i, 1u), bvh_list_row(i, 2u), best_t,
                       t)) {
            best_t = t;
            best_prim = i;
            best_bary = vec3(1.0, 0.0, 0.0);
        }
    }
#endif
    [[unroll]] for (uint i = LIST_TRIANGLES + LIST_SPHERES; i < LIST_COUNT; ++i) {
#ifdef BVH_COUNT_WORK
        bvh_work_prims += 1u;
#endif
        if (bvh_rectangle(r, bvh_list_row(i, 0u), bvh_list_row(i, 1u), bvh_list_row(i, 2u),
                          bvh_list_row(i, 3u), best_t, t)) {
            best_t = t;
            best_prim = i;
            best_bary = vec3(1.0, 0.0, 0.0);
        }
    }
    return best_prim != 0xffffffffu;
}

#ifndef LAMPA_BVH_LIST_ONLY
// Whether the ray meets the root's box below t_max: bvh_node_hits's slab test of one child (as
// root_met in src/bvh/traverse.rs). A walk that misses it would visit the root and meet no child;
// skipping it changes no hit. Where no lane of a batch meets the box, Mesa 25's lavapipe (and a
// GPU) jumps over the walk: the bunny's kernel 6.2% fewer instructions, the room's in raytrace
// mode 12.1% (jit-instructions.sh). Mesa 22.3's llvmpipe runs every branch, masked, so there it
// costs the test (1.1% more) and saves nothing.
// `adjusted_inv` and `adjusted_origin`: the root's frame as bvh_node_test takes a node's, from the
// root's scale and origin (bvh_walk).
bool bvh_root_met(BvhRay r, vec3 adjusted_inv, vec3 adjusted_origin, float t_max) {
    bvec3 negative = lessThan(r.inv_dir, vec3(0.0));
    vec3 near_q = mix(bvh_root_cache[2], bvh_root_cache[3], negative);
    vec3 far_q = mix(bvh_root_cache[3], bvh_root_cache[2], negative);
    vec3 near = near_q * adjusted_inv + adjusted_origin;
    vec3 far = far_q * adjusted_inv + adjusted_origin;
    int t0 = max(max(floatBitsToInt(near.x), floatBitsToInt(near.y)),
                 max(floatBitsToInt(near.z), 0));
    int t1 = min(min(floatBitsToInt(far.x), floatBitsToInt(far.y)),
                 min(floatBitsToInt(far.z), floatBitsToInt(t_max)));
    return intBitsToFloat(t0) <= intBitsToFloat(t1);
}

// bvh_node_test of the root, in its frame (bvh_root_met's), from its planes as floats
// (GpuRootBox::planes) rather than from its bytes, which every lane took apart by shifts and
// conversions, the same values in each: the bunny's kernel 0.3% fewer instructions (the README's
// tracer notes). The same arithmetic on the same values (a byte converts to its float exactly),
// so the same hits.
uint bvh_root_hits(BvhRay r, vec3 adjusted_inv, vec3 adjusted_origin, float t_max,
                   out uvec2 bases, out uint imask) {
#ifdef BVH_COUNT_WORK
    bvh_work_nodes += 1u;
#endif
    uvec4 n1 = bvh_root_node_cache[1];
    bases = n1.xy;
    imask = bvh_root_node_cache[0].w >> 24;
    bool nx = r.inv_dir.x < 0.0;
    bool ny = r.inv_dir.y < 0.0;
    bool nz = r.inv_dir.z < 0.0;
    uint hits = 0u;
    [[unroll]] for (uint h = 0u; h < 2u; ++h) {
        vec4 lo_x = bvh_root_planes_cache[h];
        vec4 hi_x = bvh_root_planes_cache[2u + h];
        vec4 lo_y = bvh_root_planes_cache[4u + h];
        vec4 hi_y = bvh_root_planes_cache[6u + h];
        vec4 lo_z = bvh_root_planes_cache[8u + h];
        vec4 hi_z = bvh_root_planes_cache[10u + h];
        hits |= bvh_half_hits(r, adjusted_inv, adjusted_origin, nx ? hi_x : lo_x,
                              nx ? lo_x : hi_x, ny ? hi_y : lo_y, ny ? lo_y : hi_y,
                              nz ? hi_z : lo_z, nz ? lo_z : hi_z, h == 0u ? n1.z : n1.w, t_max);
    }
    return hits;
}
#endif

// The walk's stack: BVH_SMALL's one-word entries in `ladder`, read and written at constant
// indices only (a compare and select per entry), else the child bases in `stack` and the hit and
// inner mask bits in `stack_masks`, at the lane's index. Mesa 25's llvmpipe stores to a private
// array at a per-lane index lane by lane, with a branch on each lane's mask bit, and those
// branches go whichever way the lanes' pushes went: callgrind's branch simulation
// (`--branch-sim=yes`) counted 2.41 M mispredicted branches in the bunny's kernel for three
// frames with the array, 1.70 M with the ladder (the 58,784-triangle bunny 5.06 M -> 3.12 M), for
// 0.4% (0.6%) fewer instructions; the same entries, so the same walks and images. Macros rather
// than functions: an array passed as an `inout` parameter is copied at every call (the README's
// tracer notes: the Trace stack that way ran 20x slower).
#define BVH_PUSH(entry)                                                                            \
    if (BVH_SMALL) {                                                                               \
        uint word = ((entry).x << 8u) | (entry).y;                                                 \
        [[unroll]] for (uint j = 0u; j < BVH_STACK_SIZE; ++j) {                                    \
            ladder[j] = j == sp ? word : ladder[j];                                                \
        }                                                                                          \
    } else {                                                                                       \
        stack[sp] = (entry).x;                                                                     \
        stack_masks[sp] = (entry).y;                                                               \
    }                                                                                              \
    sp += 1u;
#define BVH_POP()                                                                                  \
    sp -= 1u;                                                                                      \
    if (BVH_SMALL) {                                                                               \
        uint top = ladder[0];                                                                      \
        [[unroll]] for (uint j = 1u; j < BVH_STACK_SIZE; ++j) {                                    \
            top = j == sp ? ladder[j] : top;                                                       \
        }                                                                                          \
        current = uvec2((top >> 8u) & 0xffffu, top & 0xff0000ffu);                                 \
    } else {                                                                                       \
        current = uvec2(stack[sp], stack_masks[sp]);                                               \
    }

// The walk shared by the closest-hit and any-hit queries. On return `best_t`, `best_prim` and
// `best_bary` describe the nearest hit found (with `any`, the first the tree walk met; a list's
// walk finds the nearest either way).
bool bvh_walk(BvhRay r, float t_max, bool any, out float best_t, out uint best_prim,
              out vec3 best_bary) {
    best_t = t_max;
    best_prim = 0xffffffffu;
    best_bary = vec3(0.0);
#ifdef LAMPA_BVH_LIST_ONLY
    // A kernel for list scenes only (shaders/trace/trace_list.comp): the plan binds it to no tree.
    return bvh_list_walk(r, best_t, best_prim, best_bary);
#else
#ifndef LAMPA_BVH_TREE_ONLY
    if (LIST) {
        return bvh_list_walk(r, best_t, best_prim, best_bary);
    }
#endif
    // A shadow ray a record of the list beside the tree stops needs no walk.
    if (LIST_BESIDE_TREE && bvh_list_walk(r, best_t, best_prim, best_bary) && any) {
        return true;
    }
    // The root's frame, as bvh_node_test takes a node's (its scale is 2^e, exactly).
    vec3 root_inv = bvh_root_cache[1] * r.inv_dir;
    vec3 root_origin = (bvh_root_cache[0] - r.origin) * r.inv_dir;
    if (!bvh_root_met(r, root_inv, root_origin, best_t)) {
        return best_prim != 0xffffffffu;
    }
    // The stack (BVH_PUSH and BVH_POP above).
    uint ladder[BVH_STACK_SIZE];
    uint stack[BVH_SMALL ? 1u : BVH_STACK_SIZE];
    uint stack_masks[BVH_SMALL ? 1u : BVH_STACK_SIZE];
    uint sp = 0u;
    // The nearest hit's undivided barycentrics (bvh_triangle), the list's (divided) to start.
    vec4 best_uvwd = vec4(best_bary, 1.0);
    // The root first, from what bvh_load_root loaded with the root's box (its first two texels
    // and its planes as floats, bvh_root_hits), not from bvh_nodes: every walk visits it, and
    // each of a node's five texel loads is a call in lavapipe (Mesa 25), around which every live
    // vector register is saved and restored. The same nodes and primitives in the same order,
    // so the same images; the kernels' instructions with the root's five texels
    // (jit-instructions.sh): the bunny's 2,205.8 M -> 2,113.6 M (its node loads 330.9 M ->
    // 276.2 M), the 58,784-triangle bunny's 3,236.0 M -> 3,147.4 M, the room's in raytrace mode
    // 6,630.9 M -> 6,448.7 M. On Mesa 22.3, whose texel loads are inline, the bunny's went up
    // instead, 2,585.9 M -> 2,635.2 M: the root's 20 words live across the Trace loop cost
    // spills there (the README's tracer notes).
    uvec2 root_bases;
    uint root_imask;
    uint root_hits = bvh_root_hits(r, root_inv, root_origin, best_t, root_bases, root_imask);
#ifdef TRACE_COUNT_RAYS
    // Counted as the node loop's turn it was, so that bench's walk counts keep their meaning.
    bvh_count_turn(any, false, true);
#endif
    uvec2 current = uvec2(root_bases.x, (root_hits & 0xff000000u) | root_imask);
    uvec2 prims = uvec2(root_bases.y, root_hits & 0x00ffffffu);
    if (root_hits == 0u) {
        return best_prim != 0xffffffffu;
    }
    while (true) {
        // Inner nodes until this lane has leaf primitives to test, or none left to visit. llvmpipe
        // runs a subgroup's lanes in lockstep and every loop body at least once, so with one node
        // visit per turn of the outer loop, the primitive loop after it ran at least once per node
        // visited, masked, wherever no lane had reached a leaf: on the bunny, 558 k turns of eight
        // lanes a frame for 244 k turns' worth of tests. Here lanes that have reached a leaf wait
        // for the others, then all test their primitives together: 285 k turns, and no idle one
        // at the walk's start. Each lane visits the same nodes and tests the same primitives in
        // the same order as before, so the same hits (the README's traversal notes).
        bool done = false;
        // A lane whose root has leaves tests their primitives first, as the walk did when the
        // root was its first turn here.
        if (prims.y == 0u) {
            do {
#ifdef TRACE_COUNT_RAYS
                bvh_count_turn(any, false, (current.y & 0xff000000u) != 0u);
#endif
                if ((current.y & 0xff000000u) != 0u) {
                    uint hits_imask = current.y;
                    uint offset = 24u + msb24(hits_imask >> 24u);
                    current.y &= ~(1u << offset);
                    if ((current.y & 0xff000000u) != 0u) {
                        BVH_PUSH(current)
                    }
                    uint slot = (offset - 24u) ^ r.oct_inv;
                    // The inner children in slots below `slot` (imask's low bits only: slot < 8).
                    uint relative = bit_count8(hits_imask & ~(0xffffffffu << slot));
                    uvec2 bases;
                    uint imask;
                    uint hits = bvh_node_hits(r, current.x + relative, best_t, bases, imask);
                    current = uvec2(bases.x, (hits & 0xff000000u) | imask);
                    prims = uvec2(bases.y, hits & 0x00ffffffu);
                } else {
                    current = uvec2(0u);
                }
                if (prims.y == 0u && (current.y & 0xff000000u) == 0u) {
                    if (sp == 0u) {
                        done = true;
                    } else {
                        BVH_POP()
                    }
                }
            } while (!done && prims.y == 0u);
        }
        if (done) {
            break;
        }
        // The leaf primitives in a do-while, its test at the end: lavapipe (Mesa 22.3) runs a
        // loop's body until no lane is left in it, and a while loop's lanes leave only at the test
        // at its top, so its body (a primitive's fetches and test) ran once more, masked, after the
        // last lane's last primitive. Every lane here has primitives to test (the node loop above
        // ended for it with some, or it has left the walk).
        do {
#ifdef TRACE_COUNT_RAYS
            bvh_count_turn(any, true, prims.y != 0u);
#endif
            if (prims.y != 0u) {
                uint k = msb24(prims.y);
                prims.y &= ~(1u << k);
                float t;
                vec4 uvwd;
                if (bvh_primitive(r, prims.x + k, best_t, t, uvwd)) {
                    best_t = t;
                    best_prim = prims.x + k;
                    best_uvwd = uvwd;
                    if (any) {
                        best_bary = bvh_bary(best_uvwd);
                        return true;
                    }
                }
            }
        } while (prims.y != 0u);
        // The next group now, not in a turn of the node loop of its own: a lane whose leaf's node
        // met no inner child spent that turn popping and tested nothing, and so did the batch
        // where every lane did. The same nodes and primitives in the same order (the images the
        // same); the bunny's node-loop slots (bench's `walk`) 15% fewer, lanes busy 70% -> 82%,
        // its kernel's instructions on Mesa 22.3 (which runs a turn no lane needs, masked)
        // 2,816.8 M -> 2,585.9 M and on Mesa 25 (which jumps over the node test there) 2,217.9 M
        // -> 2,205.8 M (jit-instructions.sh).
        if ((current.y & 0xff000000u) == 0u) {
            if (sp == 0u) {
                break;
            }
            BVH_POP()
        }
    }
    best_bary = bvh_bary(best_uvwd);
    return best_prim != 0xffffffffu;
#endif
}

// Row `row` of the hit primitive `prim`, of a kind whose records in a list are `first` ..
// `end - 1`. A list's from its rows (constants and registers), a select per record: a texel load
// after the walk is a gather per lane, three of them at a Whitted sphere hit. A kind the list
// has no record of is never hit, but its branch may still be compiled (the default HAS_*
// constants): it fetches rather than index the rows past their end.
vec4 bvh_hit_row(uint prim, uint row, uint first, uint end) {
    if (!LIST || first >= end) {
        return bvh_prim_row(prim, row);
    }
    vec4 v = bvh_list_row(first, row);
    [[unroll]] for (uint i = first + 1u; i < end; ++i) {
        v = prim == i ? bvh_list_row(i, row) : v;
    }
    return v;
}

bool scene_closest(vec3 origin, vec3 dir, float t_max, out SurfaceHit hit) {
    BvhRay r = bvh_ray(origin, dir);
    float t;
    uint prim;
    vec3 bary;
    hit.t = t_max;
    hit.position = vec3(0.0);
    hit.geometric_normal = vec3(0.0, 0.0, 1.0);
    hit.shading_normal = vec3(0.0, 0.0, 1.0);
    hit.material = 0u;
    hit.primitive = 0xffffffffu;
    if (!bvh_walk(r, t_max, false, t, prim, bary)) {
        return false;
    }
    // A list's hit header from the constants, a select per record, rather than a texel load per
    // lane.
    uint header = 0u;
    [[unroll]] for (uint i = 0u; i < LIST_COUNT; ++i) {
        header = prim == i ? bvh_list_headers[i] : header;
    }
    bool tree_hit = !LIST && !(LIST_BESIDE_TREE && prim < LIST_COUNT);
    // In a tree of triangles alone, from the first corner's row (src/bvh's GpuPrimitive), which
    // the hit needs anyway: one texel load per hit, of the seven, fewer.
    const bool TREE_TRIANGLES = HAS_TRIANGLES && ONE_KIND;
    vec4 corner0 = vec4(0.0);
    if (tree_hit) {
        if (TREE_TRIANGLES) {
            corner0 = bvh_prim_row(prim, 0u);
            header = floatBitsToUint(corner0.w);
        } else {
            header = bvh_prim_header(prim);
        }
    }
    uint kind = header >> 30;
    hit.t = t;
    hit.material = header & PRIM_MATERIAL_MASK;
    hit.primitive = prim;
#ifndef LAMPA_WITHOUT_TRIANGLES
    if (HIT_TRIANGLES && (HIT_ONE_KIND || kind == PRIM_TRIANGLE)) {
        vec3 p0;
        if (TREE_TRIANGLES && tree_hit) {
            p0 = corner0.xyz;
        } else {
            p0 = bvh_hit_row(prim, 0u, 0u, LIST_TRIANGLES).xyz;
        }
        vec3 p1 = bvh_hit_row(prim, 1u, 0u, LIST_TRIANGLES).xyz;
        vec3 p2 = bvh_hit_row(prim, 2u, 0u, LIST_TRIANGLES).xyz;
        // On the triangle's own plane, not the ray's rounding of it.
        hit.position = bary.x * p0 + bary.y * p1 + bary.z * p2;
        // safe_normalize: |g|^2 is an edge length to the fourth power, out of f32's range for
        // edges of 4e9 or 3e-10 units. A hit triangle has a non-zero det, hence a non-zero
        // area, but its cross product may still underflow in f32: fall back on the ray.
        vec3 g = safe_normalize(cross(p1 - p0, p2 - p0));
        hit.geometric_normal = g != vec3(0.0) ? g : -dir;
        vec3 s = bary.x * bvh_normal(prim, 0u) + bary.y * bvh_normal(prim, 1u)
               + bary.z * bvh_normal(prim, 2u);
        float s_len = length(s);
        hit.shading_normal = s_len > 0.0 ? s / s_len : hit.geometric_normal;
    } else
#endif
#ifndef LAMPA_WITHOUT_SPHERES
    if (HIT_SPHERES && (HIT_ONE_KIND || kind == PRIM_SPHERE)) {
        const uint first = LIST_TRIANGLES;
        const uint end = LIST_TRIANGLES + LIST_SPHERES;
        vec4 r0 = bvh_hit_row(prim, 0u, first, end);
        vec4 r1 = bvh_hit_row(prim, 1u, first, end);
        vec4 r2 = bvh_hit_row(prim, 2u, first, end);
        hit.position = origin + t * dir;
        vec3 q = vec3(dot(r0.xyz, hit.position), dot(r1.xyz, hit.position),
                      dot(r2.xyz, hit.position)) + vec3(r0.w, r1.w, r2.w);
        // The gradient of |W p + w|^2 is W^T q: outward whatever the transform's handedness.
        // About 1 / radius long: safe_normalize keeps radii below 1e-19 from overflowing it.
        vec3 g = safe_normalize(q.x * r0.xyz + q.y * r1.xyz + q.z * r2.xyz);
        hit.geometric_normal = g != vec3(0.0) ? g : -dir;
        hit.shading_normal = hit.geometric_normal;
    } else
#endif
    if (HIT_RECTANGLES) {
        hit.position = origin + t * dir;
        hit.geometric_normal =
            bvh_hit_row(prim, 1u, LIST_TRIANGLES + LIST_SPHERES, LIST_COUNT).xyz;
        hit.shading_normal = hit.geometric_normal;
    }
    return true;
}

bool scene_any(vec3 origin, vec3 dir, float t_max) {
    float t;
    uint prim;
    vec3 bary;
    return bvh_walk(bvh_ray(origin, dir), t_max, true, t, prim, bary);
}

#endif
