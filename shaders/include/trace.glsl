// The seed's Trace (SPEC 3's traced rays) without recursion, in single precision. Its
// double-precision twin is src/reference/trace.rs, whose module notes state every choice made
// here; tests hold the two to each other, so change both together.
//
// Include it after a provider of SurfaceHit, scene_closest and scene_any (bvh.glsl in the trace
// kernels, a brute-force loop in shaders/test/trace_cases.comp). The kernel that calls
// trace_items defines its work items (trace_item_begin and trace_item_end, declared below) after
// including it. Positions are camera-relative, directions unit length.
//
// A kernel may define TRACE_COUNT_RAYS before including this file to count the rays it casts, per
// level of the ray tree, where the plan asks (COUNT_RAYS; bench's `rays` and their levels): it
// then has the TraceRays buffer at binding 6, defines TRACE_LANE_ITEMS (the items an invocation
// takes) as well, and calls trace_count_begin first and trace_count_end last (see
// trace_level_rays).
//
// A kernel whose items all start with a ray to walk (TRACE_FIRST_WALK: raytrace mode's camera
// rays, the test kernel's) defines TRACE_ITEMS_WALKED before including this file, and trace_items
// then shades only the rays that met something (see there).
#ifndef LAMPA_TRACE_GLSL
#define LAMPA_TRACE_GLSL

#extension GL_EXT_control_flow_attributes : require

#include "lighting.glsl"
#include "fresnel.glsl"
#include "bits.glsl"

// Ids 16 and up: lighting.glsl owns 0..15.
layout(constant_id = 16) const uint MAX_DEPTH = 5u;      // render.max_depth
layout(constant_id = 17) const float MIN_WEIGHT = 0.001; // render.min_weight
layout(constant_id = 18) const bool SHADOWS = false;     // render.shadows
layout(constant_id = 19) const float BACKGROUND_R = 0.0; // output.background
layout(constant_id = 20) const float BACKGROUND_G = 0.0;
layout(constant_id = 21) const float BACKGROUND_B = 0.0;
// The plan turns these off where no material refracts or asks for exact Fresnel, so the
// compiler drops that code (a material without the flag never takes it either way).
layout(constant_id = 22) const bool HAS_REFRACTION = true;
// A kernel compiled with LAMPA_WITHOUT_EXACT_FRESNEL (a variant, build.rs) has no exact-Fresnel
// code at all (bvh.glsl's kinds say why).
#ifdef LAMPA_WITHOUT_EXACT_FRESNEL
const bool HAS_EXACT_FRESNEL = false;
#else
layout(constant_id = 23) const bool HAS_EXACT_FRESNEL = true;
#endif
// The items each invocation of a trace kernel takes in turn (the plan's TRACE_ITEMS_PER_LANE).
layout(constant_id = 24) const uint TRACE_ITEMS_PER_LANE = 1u;
// The dispatches a frame's lights are shared out among (the plan's light_groups): 1 but where
// lavapipe's loop limit calls for more (the README's Limits). Each dispatch traces every pixel's
// whole ray tree and shades it with lights trace_light_first .. trace_light_end - 1 only (push
// constants), and the kernel adds its colour to the target's: the Trace is linear in the lights,
// so the sum is the frame, to rounding. What no light gives (emission, the global ambient term,
// the background, hybrid's Gouraud colour) and the closest-hit rays' counts belong to the first.
layout(constant_id = 29) const uint LIGHT_GROUPS = 1u;
const bool TRACE_GROUPED = LIGHT_GROUPS > 1u;

// The dispatch's lights: every light but in a kernel with the trace push constants
// (LAMPA_TRACE_PUSH, bindings.glsl) of a grouped plan. Products with the constant rather than
// `TRACE_GROUPED ? trace_light_first : 0u`: glslang makes that a branch, and the kernels of
// plans without groups then ran 0.7% more instructions (Whitted's, `jit-instructions.sh`); the
// products fold to the constants and the kernels are the same to the instruction.
#ifdef LAMPA_TRACE_PUSH
#define TRACE_LIGHT_FIRST (trace_light_first * uint(TRACE_GROUPED))
#define TRACE_LIGHT_END (LIGHT_COUNT + (trace_light_end - LIGHT_COUNT) * uint(TRACE_GROUPED))
#else
#define TRACE_LIGHT_FIRST 0u
#define TRACE_LIGHT_END LIGHT_COUNT
#endif

// Whether this dispatch is a frame's first (or only) one.
bool trace_first_group() {
    return TRACE_LIGHT_FIRST == 0u;
}

// The most entries a local array is read or written through an unrolled compare-and-select
// ladder (trace_push) rather than at a per-lane index: llvmpipe runs every step of the ladder, so
// its cost grows with the entries, and by 2x at max_depth 64 (two facing mirrors) it cost more
// than the per-lane index; at 8 or fewer it costs less (the README's tracer notes).
const uint TRACE_LADDER_LIMIT = 8u;
// The ladders' lengths, 0 where the array is longer: a loop over the levels or the ray stack
// unrolled for max_depth 64 would be for nothing.
const uint TRACE_LEVEL_LADDER = MAX_DEPTH + 1u > TRACE_LADDER_LIMIT ? 0u : MAX_DEPTH + 1u;
// The Trace stack's slots (trace_items): depth-first, each hit makes at most two rays one level
// deeper and the loop continues with the reflected one, so a waiting ray (a refracted one) is
// deeper than every ray waiting before it, and no deeper than MAX_DEPTH: at most one per level
// 1..MAX_DEPTH waits, and slot d - 1 holds the one of depth d. (At least one slot: a GLSL array is
// never empty.) Each slot costs every push and pop a step of its ladder.
const uint TRACE_STACK_SIZE = MAX_DEPTH > 0u ? MAX_DEPTH : 1u;
const uint TRACE_STACK_LADDER = TRACE_STACK_SIZE > TRACE_LADDER_LIMIT ? 0u : TRACE_STACK_SIZE;

#ifdef TRACE_COUNT_RAYS
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_basic : require
// Per frame and level of the ray tree: x closest-hit rays, y shadow rays; sized on the host for
// the deepest max_depth the scene format allows.
layout(std430, set = 0, binding = 6) buffer TraceRays { uvec2 level_rays[]; };

// The work items each invocation takes (TRACE_ITEMS_PER_LANE pixels, times the samples in raytrace
// mode): the kernel defines TRACE_LANE_ITEMS before including this file, and the counts' bounds
// below follow from it.
#ifndef TRACE_LANE_ITEMS
#error "a kernel that counts rays defines TRACE_LANE_ITEMS"
#endif

// COUNT_RAYS, whether this pipeline counts at all: declared in bvh.glsl where a kernel walks a
// BVH, which counts its walks' work too (bvh_walk_work).
#ifndef LAMPA_COUNT_RAYS_DECLARED
#define LAMPA_COUNT_RAYS_DECLARED
// Whether this pipeline counts at all (the plan's `count_rays`: bench and `lampa view` ask, a
// render does not). Off, the compiler drops every count below: they were 8% of a Whitted frame's
// instructions and trace pass (callgrind and alternating runs), mostly the subgroup sums at the end,
// which llvmpipe runs as a loop over the lanes per level and which an invocation of few rays
// does not amortise. The counts never change what is traced, so the images are the same.
layout(constant_id = 26) const bool COUNT_RAYS = false;
#endif

// This invocation's rays per level d (0..MAX_DEPTH), as the reference's ray tree counts them:
// the closest-hit rays of depth d (the primary ray at 0, reflected and refracted ones deeper) and
// the shadow rays cast from hits of depth d. The kernel zeroes them first (trace_count_begin) and
// adds them to level_rays at the end (trace_count_end): a counter per ray would be an atomic per
// lane, which lavapipe runs lane by lane. Where a level's two counts fit 16 bits each
// (trace_lane_packed), they are one word, x = closest | shadow << 16, and y stays 0.
uvec2 trace_level_rays[MAX_DEPTH + 1u];

// The shadow rays the current turn of the Trace loop has cast (trace_local counts them), added to
// their level once per turn with its closest-hit ray (trace_count).
uint trace_turn_shadows = 0u;

// Shadow rays per hit, at most.
const uint TRACE_SHADOWS_PER_HIT = SHADOWS && LIGHT_COUNT > 1u ? LIGHT_COUNT : 1u;

// Whether level d's two counts share a word in each lane: a lane casts at most
// TRACE_LANE_ITEMS * 2^d closest-hit rays of depth d (a ray makes at most two one level deeper)
// and up to LIGHT_COUNT shadow rays from each of their hits. Only with the levels' ladder (the
// per-lane index of a deeper tree picks no constant level).
bool trace_lane_packed(uint d) {
    return TRACE_LEVEL_LADDER != 0u && d < 16u
        && TRACE_LANE_ITEMS <= (0xffffu >> d) / TRACE_SHADOWS_PER_HIT;
}

// Adds one turn's rays to level `depth`: its closest-hit ray (closest is 1, or 0 where the turn's
// first hit was given) and the shadow rays its hit cast. Once per turn rather than once per ray:
// llvmpipe runs the ladder (a compare and a masked add per level, trace_push says why) wherever
// any lane might count, so counting the shadow rays inside the light loop had run a second ladder
// in every turn and a third per further light: Whitted's kernel 1.7% and the bunny's 2.1% more
// instructions (callgrind).
void trace_count(uint depth, uint closest, uint shadows) {
    if (!COUNT_RAYS) {
        return;
    }
    // Every group walks the same closest-hit rays; the first counts them.
    closest = trace_first_group() ? closest : 0u;
    if (TRACE_LEVEL_LADDER == 0u) {
        trace_level_rays[depth] += uvec2(closest, shadows);
    }
    [[unroll]] for (uint d = 0u; d < TRACE_LEVEL_LADDER; ++d) {
        if (trace_lane_packed(d)) {
            trace_level_rays[d].x += d == depth ? closest | (shadows << 16u) : 0u;
        } else {
            trace_level_rays[d] += d == depth ? uvec2(closest, shadows) : uvec2(0u);
        }
    }
}

void trace_count_begin() {
    [[unroll]] for (uint d = 0u; d <= MAX_DEPTH; ++d) {
        trace_level_rays[d] = uvec2(0u);
    }
#ifdef LAMPA_BVH_GLSL
    // trace_count_end adds them for each unit of work the invocation takes.
    bvh_walk_work = uvec4[2](uvec4(0u), uvec4(0u));
#endif
}

// The most lanes a subgroup has (Vulkan's limit on maxSubgroupSize), for trace_count_end's bound.
const uint TRACE_SUBGROUP_LIMIT = 128u;

// The entries of level_rays after the loop check's (src/passes/trace.rs's WALK_ENTRY): per query
// kind (closest-hit, then shadow) bvh_walk_work's four counts, each a 64-bit sum as two words
// (x low, y high).
const uint TRACE_WALK_ENTRY = 66u;

// Adds v to entry `entry`'s 64-bit sum: the high word takes the carry out of the low one (an atomic
// returns the value it added to). A frame's walks can exceed 2^32 node visits (a deep glass tree at
// 4K); a lane's own counts stay 32-bit.
void trace_add_wide(uint entry, uint v) {
    if (v != 0u) {
        uint before = atomicAdd(level_rays[entry].x, v);
        if (before + v < before) {
            atomicAdd(level_rays[entry].y, 1u);
        }
    }
}

// The counts added to level_rays. Each level is summed over the subgroup, then lane i adds level
// first + i of the sums, a round of as many levels as the subgroup has lanes. llvmpipe (Mesa
// 22.3) runs an atomic as a loop over the eight lanes with a branch per lane, whatever lanes are
// active, so one elected lane adding each level's two counts, 14 such loops at max_depth 6 and 130
// at 64, took as long as all lanes adding theirs: Whitted's trace pass min 26.1 -> 24.7 ms, two
// facing mirrors (depth 64) 92.1 -> 85.8 (alternating runs; with no atomics at all Whitted's is
// 23.9). A subgroup sum is such a loop too, so a level's two counts are summed as one word where
// the subgroup's sums fit its halves too (TRACE_LANE_ITEMS * 2^d per lane, as above, times the
// subgroup's lanes).
void trace_count_end() {
    if (!COUNT_RAYS) {
        return;
    }
#ifdef LAMPA_BVH_GLSL
    // The walks' work: eight atomics per lane, which llvmpipe runs lane by lane (the levels below
    // are summed over the subgroup first to avoid that), a fixed cost per invocation.
    [[unroll]] for (uint c = 0u; c < 4u; ++c) {
        trace_add_wide(TRACE_WALK_ENTRY + c, bvh_walk_work[0][c]);
        trace_add_wide(TRACE_WALK_ENTRY + 4u + c, bvh_walk_work[1][c]);
    }
#endif
    [[unroll]] for (uint d = 0u; d <= MAX_DEPTH; ++d) {
        uvec2 lane = trace_lane_packed(d)
            ? uvec2(trace_level_rays[d].x & 0xffffu, trace_level_rays[d].x >> 16u)
            : trace_level_rays[d];
        if (d < 16u
            && TRACE_LANE_ITEMS <= ((0xffffu >> d) / TRACE_SUBGROUP_LIMIT) / TRACE_SHADOWS_PER_HIT) {
            uint both = subgroupAdd(lane.x | (lane.y << 16u));
            trace_level_rays[d] = uvec2(both & 0xffffu, both >> 16u);
        } else {
            trace_level_rays[d] = subgroupAdd(lane);
        }
    }
    for (uint first = 0u; first <= MAX_DEPTH; first += gl_SubgroupSize) {
        uint level = first + gl_SubgroupInvocationID;
        uvec2 mine = uvec2(0u);
        [[unroll]] for (uint d = 0u; d <= MAX_DEPTH; ++d) {
            mine = d == level ? trace_level_rays[d] : mine;
        }
        if (mine.x != 0u) {
            atomicAdd(level_rays[level].x, mine.x);
        }
        if (mine.y != 0u) {
            atomicAdd(level_rays[level].y, mine.y);
        }
    }
}
#endif

// Spawned rays start this fraction of the hit point's largest coordinate off the surface: 2^-16,
// 128 ulps of that coordinate in f32. The hit point's own rounding error is a few ulps of it (the
// coordinates are camera-relative, so it scales with the hit's distance from the eye, whatever the
// scene's size or place), and the offset must exceed it with room for the re-intersection's own
// error; at 1.5e-5 relative it is still far below anything an image shows.
// (Wächter and Binder, "A Fast and Robust Method for Avoiding Self-Intersection", Ray Tracing
// Gems ch. 6, offset by integer ulps per component; this is the same idea with one bound for all
// three, so a coordinate near 0 gets the offset the others need too, and no fixed epsilon at all.)
const float SPAWN_OFFSET = 1.0 / 65536.0;

const float TRACE_INFINITY = uintBitsToFloat(0x7f800000u);

vec3 trace_background() {
    return trace_first_group() ? vec3(BACKGROUND_R, BACKGROUND_G, BACKGROUND_B) : vec3(0.0);
}

// The spawn point for a ray leaving the surface at p (geometric normal g) along dir: p pushed
// along g, to the side dir goes, by SPAWN_OFFSET of p's largest coordinate.
vec3 offset_ray_origin(vec3 p, vec3 g, vec3 dir) {
    vec3 a = abs(p);
    float d = max(max(a.x, a.y), a.z) * SPAWN_OFFSET;
    return p + g * (dot(g, dir) < 0.0 ? -d : d);
}

// SPEC 3's local colour at x (normal n, viewer v, geometric normal g for the shadow rays' spawn):
// with SHADOWS, a light whose diffuse and specular terms can be non-zero is tested with a shadow
// ray, and where anything lies between x and the light, the light keeps only its ambient term.
vec3 trace_local(Material m, vec3 x, vec3 n, vec3 v, vec3 g) {
    vec3 colour = trace_first_group()
        ? m.emission.xyz + m.ambient.xyz * frame.global_ambient.xyz
        : vec3(0.0);
    // A do-while, its test at the end (bvh_walk's leaf loop says why): as a for loop, which
    // lavapipe kept a loop with two lights or more, its whole body, the shadow walk included, ran
    // once more with every lane masked (glass.toml's trace pass 197-219 -> 169-182 ms). Not
    // unrolled: unrolled, glass.toml's kernel grew from 11,210 instructions to 14,141, and was no
    // faster than the for loop. A single light is a loop of one turn too: 43 instructions more
    // than none, and mirrors.toml's trace pass about 1.5% longer. A second call site for a single
    // light took lavapipe 10 ms longer to build the bunny's kernel (setup_ms 57-70 -> 67-88),
    // which costs its process more than that.
    uint i = TRACE_LIGHT_FIRST;
    uint end = TRACE_LIGHT_END;
    if (LIGHT_COUNT > 0u && i < end) {
        [[dont_unroll]] do {
            Light light = light_at(i);
            vec3 ambient_only;
            vec3 full = light_contribution_split(light, m, x, n, v, ambient_only);
            if (SHADOWS && any(greaterThan(full, vec3(0.0)))) {
                bool directional = HAS_DIRECTIONAL && light.kind.x == LIGHT_DIRECTIONAL;
                vec3 l = directional ? -light.direction.xyz : light.position.xyz - x;
                // A light at x (l = 0) has nothing between it and x.
                if (dot(n, l) > 0.0) {
                    vec3 o = offset_ray_origin(x, g, l);
                    vec3 dir;
                    float t_max;
                    if (directional) {
                        dir = l;
                        t_max = TRACE_INFINITY;
                    } else {
                        vec3 to_light = light.position.xyz - o;
                        float len = length(to_light);
                        dir = to_light * (1.0 / len);
                        // The far end is pulled in as the near end is pushed out: a light placed
                        // on a surface (a lamp on a ceiling) lies on it to the hit's rounding,
                        // which shadowed a random half of the points it lights.
                        vec3 a = abs(light.position.xyz);
                        t_max = len - max(max(a.x, a.y), a.z) * SPAWN_OFFSET;
                    }
#ifdef TRACE_COUNT_RAYS
                    trace_turn_shadows += 1u;
#endif
                    if (t_max > 0.0 && scene_any(o, dir, t_max)) {
                        full = ambient_only;
                    }
                }
            }
            colour += full;
        } while (++i < end);
    }
    return colour;
}

// What a hit passes on: its local colour and up to two rays with their factors (kr, kt).
struct TraceHitResult {
    vec3 local;
    vec3 kr;
    vec3 reflected_origin;
    vec3 reflected;
    vec3 kt;
    vec3 refracted_origin;
    vec3 refracted;
};

// With_local false skips the local colour (hybrid's vertex shading gives the primary's own); v is
// the direction to the viewer it is lit for (-dir but for hybrid's primary hits).
TraceHitResult trace_hit(SurfaceHit hit, vec3 dir, bool with_local, vec3 v) {
    TraceHitResult r;
    vec3 g = hit.geometric_normal;
    bool front = dot(g, dir) < 0.0;
    // Lighting as the raster pass: a back face takes the back material and the negated normal
    // with two-sided lighting, the front material and the unflipped normal without.
    bool back_lit = TWO_SIDE && !front;
    uint mi = back_lit ? material_at(hit.material).back.x : hit.material;
    Material m = material_at(mi);
    vec3 n_light = back_lit ? -hit.shading_normal : hit.shading_normal;
    r.local = with_local ? trace_local(m, hit.position, n_light, v, g) : vec3(0.0);
    r.kr = vec3(0.0);
    r.kt = vec3(0.0);
    r.reflected_origin = vec3(0.0);
    r.reflected = vec3(0.0);
    r.refracted_origin = vec3(0.0);
    r.refracted = vec3(0.0);

    uint flags = m.trace.x;
    if ((flags & (MATERIAL_MIRROR | MATERIAL_FRESNEL | MATERIAL_TRANSPARENT)) == 0u) {
        return r;
    }
    // The normal the ray meets: the shading normal turned to the ray's side of the surface,
    // or the geometric one where the shading normal faces away from the ray.
    vec3 g_facing = front ? g : -g;
    vec3 n = front ? hit.shading_normal : -hit.shading_normal;
    if (!(dot(n, dir) < 0.0)) {
        n = g_facing;
    }
    float cos_i = clamp(-dot(n, dir), 0.0, 1.0);
    // dir and n are unit vectors, so the mirror direction is one to rounding, and its length
    // neither overflows nor vanishes: normalised without safe_normalize's scaling.
    vec3 reflected = dir + (2.0 * cos_i) * n;
    r.reflected = reflected * (1.0 / length(reflected));

    bool transparent = HAS_REFRACTION && (flags & MATERIAL_TRANSPARENT) != 0u;
    bool leaving = transparent && !front;
    // Relative index n2 / n1: 1 / n for a ray leaving a transparent object.
    float ior_inverse = 1.0 / m.ior.x;
    float eta = leaving ? ior_inverse : m.ior.x;
    float eta_inverse = leaving ? m.ior.x : ior_inverse;
    // cos_t^2 = 1 - sin_t^2 = 1 - (1 - cos_i^2) / eta^2, written so that it does not cancel near
    // eta = 1 at grazing incidence (where 1 - cos_i^2 rounds to 1 and ior = 1 would reflect).
    float cos2_t = ((eta - 1.0) * (eta + 1.0) + cos_i * cos_i) * (eta_inverse * eta_inverse);
    bool tir = transparent && cos2_t < 0.0;
    float cos_t = sqrt(max(cos2_t, 0.0));

    vec3 f = vec3(0.0);
    if ((flags & MATERIAL_MIRROR) != 0u) {
        f = m.reflectance.xyz;
    } else if ((flags & MATERIAL_FRESNEL) != 0u) {
#ifndef LAMPA_WITHOUT_EXACT_FRESNEL
        if (HAS_EXACT_FRESNEL && (flags & MATERIAL_EXACT) != 0u) {
            f = fresnel_exact3(cos_i, m.ior.xyz, m.kappa.xyz, leaving);
        } else
#endif
        if (tir) {
            f = vec3(1.0);
        } else {
            // Into a less dense medium the cosine of the larger (transmitted) angle.
            float c = transparent && eta < 1.0 ? cos_t : cos_i;
            f = fresnel_schlick(fresnel_f0(m.ior.xyz, m.kappa.xyz), c);
        }
    }
    r.kr = f;
    if (transparent) {
        r.kt = (1.0 - f) * m.transmittance.xyz;
        if (tir) {
            // Total internal reflection: the refraction's weight goes to the reflection.
            r.kr += r.kt;
            r.kt = vec3(0.0);
        } else {
            r.refracted = safe_normalize(dir * eta_inverse + n * (cos_i * eta_inverse - cos_t));
            r.refracted_origin = offset_ray_origin(hit.position, g, r.refracted);
        }
    }
    r.reflected_origin = offset_ray_origin(hit.position, g, r.reflected);
    return r;
}

struct TracePending {
    vec3 origin;
    vec3 dir;
    vec3 weight;
    uint depth;
};

// Where every material's traced factors are grey (reflectance, transmittance, ior and kappa the
// same in all three channels; the plan's grey_weights), kr and kt are too, as each channel is
// worked out alike, and so is every ray's weight: the Trace loop builds each from one channel,
// so that the compiler can carry and stack one value where it kept three.
layout(constant_id = 28) const bool GREY_WEIGHTS = false;

vec3 trace_weight(vec3 w) {
    return GREY_WEIGHTS ? vec3(w.x) : w;
}

// TRACE_STACK_SIZE (the Trace stack's slots) is defined with the ladders' lengths, above.

// A ray waiting on the Trace stack: its depth is its slot's (slot + 1), so no word holds it.
// (With the depth in each entry and a count of entries as the top, Whitted's kernel ran 1.0% more
// instructions, glass.toml's 2.4%: every word of the stack is carried across the Trace loop.)
struct TraceWaiting {
    vec3 origin;
    vec3 dir;
    float weight_r;
    vec2 weight_gb; // with GREY_WEIGHTS, never written or read
};

// The stack is written and read through a loop over its slots unrolled at pipeline build time, a
// slot moved where its index is the lane's: llvmpipe (Mesa 22.3) turns a local array read or
// written at a per-lane index into a loop over the lanes per component, 9 per slot here (the
// README's tracer notes have the measurements).
// Module scope, not a parameter: GLSL copies an array parameter in and out, which the compiler
// removes only where every index is a constant.
TraceWaiting trace_stack[TRACE_STACK_SIZE];

// Slot k of the stack holds p (its fields one by one: with GREY_WEIGHTS, weight_gb is left alone).
void trace_stack_write(uint k, TracePending p) {
    trace_stack[k].origin = p.origin;
    trace_stack[k].dir = p.dir;
    trace_stack[k].weight_r = p.weight.x;
    if (!GREY_WEIGHTS) {
        trace_stack[k].weight_gb = p.weight.yz;
    }
}

// The ray p waits in its level's slot (p.depth - 1).
void trace_push(TracePending p) {
    uint slot = p.depth - 1u;
    if (TRACE_STACK_LADDER == 0u) {
        trace_stack_write(slot, p);
    }
    [[unroll]] for (uint k = 0u; k < TRACE_STACK_LADDER; ++k) {
        if (k == slot) {
            trace_stack_write(k, p);
        }
    }
}

TracePending trace_pop(uint slot) {
    TraceWaiting w = trace_stack[0];
    if (TRACE_STACK_LADDER == 0u) {
        w = trace_stack[slot];
    }
    [[unroll]] for (uint k = 1u; k < TRACE_STACK_LADDER; ++k) {
        if (k == slot) {
            w = trace_stack[k];
        }
    }
    vec3 weight = GREY_WEIGHTS ? vec3(w.weight_r) : vec3(w.weight_r, w.weight_gb);
    return TracePending(w.origin, w.dir, weight, slot + 1u);
}

// The slots holding a ray, bit s of word s / 32 for slot s; the second word only past depth 32.
const bool TRACE_WAITING_WIDE = MAX_DEPTH > 32u;

uvec2 trace_flip_waiting(uvec2 waiting, uint slot) {
    uint bit = 1u << (slot & 31u);
    return waiting ^ (TRACE_WAITING_WIDE && slot >= 32u ? uvec2(0u, bit) : uvec2(bit, 0u));
}

// The deepest slot holding a ray (waiting is not zero): the ray put there last, as no deeper one
// waits below it.
uint trace_deepest_waiting(uvec2 waiting) {
    if (MAX_DEPTH <= 24u) {
        return msb24(waiting.x);
    }
    return TRACE_WAITING_WIDE && waiting.y != 0u ? 32u + uint(findMSB(waiting.y))
                                                : uint(findMSB(waiting.x));
}

// How a work item's first ray starts: walked from its origin, or already met (hybrid's G-buffer
// hit) or missed (a G-buffer pixel with nothing drawn).
#define TRACE_FIRST_WALK 0u
#define TRACE_FIRST_HIT 1u
#define TRACE_FIRST_MISS 2u

// One work item of trace_items: a ray tree whose colour the kernel takes (a pixel's sample).
struct TraceItem {
    TracePending first; // its first ray (weight 1, depth 0)
    float t_max;        // the first ray meets surfaces below t_max only (the camera's far clip)
    uint start;         // TRACE_FIRST_*
    SurfaceHit hit;     // with TRACE_FIRST_HIT, what the first ray met
    vec3 view;          // the direction to the viewer the first hit is lit for
    bool given_local;   // with TRACE_FIRST_HIT: `local` stands for the first hit's local colour
    vec3 local;
};

// The kernel's work items, numbered from 0 for each invocation: begin moves k on past any items
// the invocation has none of (a pixel past the image's edge: trace_item_pixel's regions do not
// keep those last), fills item k and returns true, or false when no item k or after it is left;
// end takes item k's colour.
bool trace_item_begin(inout uint k, out TraceItem item);
void trace_item_end(uint k, vec3 colour);

// Whether the kernel stores each pixel as soon as its items are done, inside the Trace loop
// (the plan's default), or keeps the invocation's colours (trace_keep) until its loop is done and
// stores them all after trace_items with its lanes in step (false: lavapipe on Mesa 22.3, the
// plan's DeviceCaps::trace_stores_after_loop). An image store in Mesa 22.3's llvmpipe is a loop
// over the lanes with a branch per lane and component; inside the Trace loop it ran every turn,
// its branches taken by whichever lanes had just finished an item, and it was the hottest spot of
// a Whitted kernel's profile (7% of its samples). Mesa 25's is one call, jumped over where no
// lane has finished an item, and the kept colours (three words an item) cost every item's end a
// compare and select per item and word, and their room across the loop: kept, the kernels ran
// 0.8% more instructions (`jit-instructions.sh`: the bunny, Whitted, the 58,784-triangle bunny).
// The same colours in the same pixels either way.
layout(constant_id = 32) const bool TRACE_STORE_PER_ITEM = true;
// The items whose colours are kept, for the kernels' stores after the loop. (A product, not a
// `?:`, of the constants: see LIST_BESIDE in bvh.glsl.)
const uint TRACE_KEPT_ITEMS = (1u - uint(TRACE_STORE_PER_ITEM)) * TRACE_ITEMS_PER_LANE;
vec3 trace_kept[TRACE_ITEMS_PER_LANE];

// Keeps item k's colour, through a compare and select per item (trace_push says why).
void trace_keep(uint k, vec3 colour) {
    [[unroll]] for (uint q = 0u; q < TRACE_ITEMS_PER_LANE; ++q) {
        if (q == k) {
            trace_kept[q] = colour;
        }
    }
}

// The row of workgroups, counted from the image's top, that this invocation's work takes, its
// column of workgroups, and its index within the workgroup (trace_item_pixel): a dispatch's own
// (trace_group_begin) or those of a unit taken from the frame's counter (trace_take_unit).
uint trace_group_row = 0u;
uint trace_group_column = 0u;
uint trace_group_local = 0u;

#ifdef LAMPA_TRACE_PUSH
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require
// Whether the kernel's subgroups take their work from a counter, one subgroup's share of a
// workgroup (a unit) at a time, until none is left (trace_take_unit), rather than each workgroup
// the pixels of its own gl_WorkGroupID. lavapipe (lp_cs_tpool.c) hands each of its threads one
// contiguous run of a dispatch's workgroups, fixed before any runs, so when another process takes
// a core for a while the frame waits for the thread that lost it: with one busy loop beside it the
// bunny's trace pass took 1.9x its time where Embree's bench, whose threads take 16-ray packets
// from a counter, took 1.4-1.75x. With units from a counter the host dispatches a few workgroups
// (at most 64, src/passes/trace.rs's shared_work_groups), the first subgroup each thread runs
// takes units until the counter runs out, and a thread that is held up takes fewer. Only where
// the driver shares dispatches out so, no loop limiter counts a batch's turns (Mesa 22.3's would
// end a batch's loops part way through its units: the README's Limits) and a subgroup fits a
// workgroup (renderer.rs's device_caps): a GPU hands workgroups to its cores as they free up.
layout(constant_id = 31) const bool TRACE_SHARED_WORK = false;
// The invocations of a trace workgroup (the kernels' local size), the pixels of one item each.
const uint TRACE_GROUP_SIZE = 64u;
// Per dispatch of the frame, the units taken so far (the host zeroes them before the first).
layout(std430, set = 0, binding = 13) buffer TraceWork { uint trace_units_taken[]; };

// Sets the workgroup row, column and local index of the work: the row y of `rows` takes the
// image's row y * s mod rows, s = trace_row_stride (coprime to rows, from the host: a gcd search
// here ran once per eight lanes, each llvmpipe integer division one scalar division per lane, and
// cost Whitted's trace pass 5%). The remainder without an integer division, for the same reason:
// y * s is below rows^2 <= 2^26 (output.height is at most 65,536, rows at most 8,192), so the
// float quotient is within one of the true one.
//
// Why the order: lavapipe (Mesa 22.3's lp_cs_tpool_queue_task, 25.0's too) splits a dispatch into
// one contiguous run of workgroups per thread, in gl_WorkGroupID order with x fastest, so with the
// rows in image order each of its two threads here took one half of the image, and where the
// halves differ (the bunny's mirror floor below it, glass.toml's glass) one thread sat idle for a
// quarter to a third of the pass. The stride order is a bijection under which every contiguous run
// of workgroups is spread over the whole image, whatever the thread count. (Quarter rows as the
// unit were slower, glass.toml by 6%: neighbouring workgroups along a row trace alike rays. The
// README's tracer notes.) Units from a counter keep the order: the last units taken, which decide
// how long the first thread to finish waits for the other, are then spread as thinly.
void trace_group_at(uint column, uint y, uint rows, uint local) {
    int p = int(y * trace_row_stride);
    int r = p - int(rows) * int(float(p) / float(rows));
    r += r < 0 ? int(rows) : 0;
    r -= r >= int(rows) ? int(rows) : 0;
    trace_group_row = uint(r);
    trace_group_column = column;
    trace_group_local = local;
}

// A dispatch's own workgroup.
void trace_group_begin() {
    trace_group_at(gl_WorkGroupID.x, gl_WorkGroupID.y, gl_NumWorkGroups.y,
                   gl_LocalInvocationIndex);
}

// The units a subgroup takes from the counter at once. Each take is an atomic on one cache line
// that both of lavapipe's threads write, so the line moves between the cores at nearly every
// take: one unit at a time, the atomic's `lock xadd` held 2.1% of the samples of Whitted's
// kernel (perf) and 1.3% of the bunny's, four at a time 0.3% and 0.4%, and Whitted's trace pass
// was faster in seven of eight alternating runs (their medians 10.3-15.9 ms against 11.9-16.7).
// Four of the bunny's units are about 50 us of one thread's work, so the thread that finishes
// first waits at most that much longer.
const uint TRACE_UNITS_PER_TAKE = 4u;
// The subgroup's next unit. Every take adds TRACE_UNITS_PER_TAKE to the counter, so a take starts
// at a multiple of it, and the next unit is one of a take's where it is not: one word of state
// across the kernel's loop rather than two (the unit and the units left: the bunny's JIT code
// 1,995.9 M instructions with two, 1,990.9 M with one; Whitted's 651.9 M and 657.9 M).
uint trace_next_unit = 0u;

// Takes the subgroup's next unit, from the counter where its last take is used up: true with the
// work set, false where none is left. Unit u is subgroup u % n of workgroup u / n of the
// dispatch's grid (trace_grid: columns | rows << 16), n = TRACE_GROUP_SIZE / gl_SubgroupSize,
// its lanes the consecutive local indices from (u % n) * gl_SubgroupSize. One atomic per take, by
// one lane: llvmpipe runs an atomic as a loop over the lanes.
bool trace_take_unit() {
    if (trace_next_unit % TRACE_UNITS_PER_TAKE == 0u) {
        uint taken = 0u;
        if (subgroupElect()) {
            taken = atomicAdd(trace_units_taken[trace_work_slot], TRACE_UNITS_PER_TAKE);
        }
        trace_next_unit = subgroupBroadcastFirst(taken);
    }
    uint unit = trace_next_unit;
    trace_next_unit += 1u;
    uint columns = trace_grid & 0xffffu;
    uint rows = trace_grid >> 16u;
    uint per_group = TRACE_GROUP_SIZE / gl_SubgroupSize;
    if (unit >= columns * rows * per_group) {
        return false;
    }
    uint group = unit / per_group;
    uint y = group / columns;
    trace_group_at(group - y * columns, y, rows,
                   (unit - group * per_group) * gl_SubgroupSize + gl_SubgroupInvocationID);
    return true;
}

// The invocation's next work: its workgroup's once (`first`), or with TRACE_SHARED_WORK its
// subgroup's next unit. One site for the kernel's loop over its work, so that lavapipe inlines
// trace_items once.
bool trace_next_work(bool first) {
    if (TRACE_SHARED_WORK) {
        return trace_take_unit();
    }
    if (first) {
        trace_group_begin();
    }
    return first;
}
#endif

// The pixel of a workgroup's invocation for its item k: each workgroup covers 8 *
// TRACE_ITEMS_PER_LANE columns and 8 rows (of its row trace_group_row), cut into 4 x 2 tiles, one
// per item of a batch of eight lanes (llvmpipe runs consecutive invocations eight at a time), the
// lane its pixel within the tile: nearer pixels, more alike rays, so a batch's lanes part ways in
// the tree less often than along a row of 8. A batch's items are the tiles of one region of the
// band (an 8 x 8 block at eight items a lane, 8 x 4 at four), so that lanes which have drifted to
// different items, as they do once their ray trees differ, still trace pixels within a few of
// each other: with a batch's items in eight blocks side by side, two lanes could be 56 pixels
// apart (the README's tracer notes). Rows of workgroups 8 pixels high, not 32, for the order
// trace_group_at shares out (the room in hybrid mode took 223.2 -> 190.6 ms with them, glass.toml
// in hybrid mode 455.8 -> 433.4: alternating runs).
uvec2 trace_item_pixel(uint k) {
    uint batch = trace_group_local >> 3;
    uint lane = trace_group_local & 7u;
    // The region's tiles down and across (TRACE_ITEMS_PER_LANE of them), and the regions down the
    // band's 8 rows (4 rows of tiles; the band holds 8 regions). Nested selects, no `&&`: glslang
    // made `&&` of specialisation constants an OpSpecConstantOp naming an id it never defined.
    // They fold once the pipeline is specialised.
    uint down = TRACE_ITEMS_PER_LANE % 4u == 0u ? (TRACE_ITEMS_PER_LANE >= 8u ? 4u : 2u)
              : (TRACE_ITEMS_PER_LANE % 2u == 0u ? 2u : 1u);
    uint across = TRACE_ITEMS_PER_LANE / down;
    uint regions_down = 4u / down;
    uvec2 region = uvec2(batch / regions_down, batch % regions_down);
    uvec2 tile = region * uvec2(across, down) + uvec2(k % across, k / across);
    uvec2 in_band = tile * uvec2(4u, 2u) + uvec2(lane & 3u, lane >> 2);
    return uvec2(trace_group_column * 8u * TRACE_ITEMS_PER_LANE + in_band.x,
                 trace_group_row * 8u + in_band.y);
}

// The first of the invocation's items k' >= k, `per_pixel` items a pixel (trace_item_pixel(k' /
// per_pixel)) and `items` in all, whose pixel lies inside an image of `size`; `items` where none
// is left. A region's tiles are not left to right (trace_item_pixel), so a pixel past the image's
// edge may come before one inside: the kernels' trace_item_begin skips, rather than stops at, it.
// Called at a pixel's first item: the items of a pixel begun are all inside.
uint trace_item_inside(uint k, uint per_pixel, uint items, uvec2 size) {
    uvec2 pixel = trace_item_pixel(k / per_pixel);
    while (k < items && (pixel.x >= size.x || pixel.y >= size.y)) {
        k += per_pixel;
        pixel = trace_item_pixel(k / per_pixel);
    }
    return k;
}

// Where the invocation goes after a ray that made no next ray: to the deepest waiting ray, or
// else, with the colour of the item just done taken, to its next item's first ray. False when it
// has no item left.
bool trace_advance(inout uvec2 waiting, inout vec3 colour, inout TracePending p, inout uint k,
                   inout TraceItem item) {
    if (HAS_REFRACTION && waiting != uvec2(0u)) {
        // (Only a refracting hit makes two rays, and the compiler keeps the per-lane path's
        // stack, max_depth above 8, unless told: mirrors.toml's kernel 9% more instructions.)
        uint slot = trace_deepest_waiting(waiting);
        waiting = trace_flip_waiting(waiting, slot);
        p = trace_pop(slot);
        return true;
    }
    trace_item_end(k, colour);
    k += 1u;
    if (!trace_item_begin(k, item)) {
        return false;
    }
    colour = vec3(0.0);
    p = item.first;
    return true;
}

// Shades the hit of ray p (the first ray of `item` where is_first): adds its local colour to
// `colour` and returns whether it makes a next ray, `next`; of two, the refracted one waits on the
// stack and the reflected one is next. A ray of weight w is dropped (it adds nothing) when its
// largest channel is zero or below MIN_WEIGHT, returns the background past MAX_DEPTH (the primary
// ray is depth 0), and is traced otherwise.
bool trace_shade(SurfaceHit hit, TracePending p, TraceItem item, inout vec3 colour,
                 inout uvec2 waiting, out TracePending next) {
    bool have_next = false;
    next = p;
    // Only an item's first ray has depth 0.
    bool is_first = p.depth == 0u;
    bool own_local = !(is_first && item.given_local);
#ifdef TRACE_ITEMS_WALKED
    // Every item's first ray is walked from where its viewer looks (trace_primary_item): its view
    // is -p.dir, so item.view need not be carried through the loop.
    vec3 view = -p.dir;
#else
    vec3 view = is_first ? item.view : -p.dir;
#endif
    TraceHitResult r = trace_hit(hit, p.dir, own_local, view);
    colour += p.weight * (own_local ? r.local : item.local);
    for (int child = 0; child < 2; ++child) {
        vec3 w = trace_weight(p.weight * (child == 0 ? r.kt : r.kr));
        float largest = max(max(w.x, w.y), w.z);
        if (!(largest > 0.0) || largest < MIN_WEIGHT) {
            continue;
        }
        if (p.depth + 1u > MAX_DEPTH) {
            colour += w * trace_background();
            continue;
        }
        if (have_next) {
            trace_push(next);
            waiting = trace_flip_waiting(waiting, p.depth);
        }
        next = child == 0
            ? TracePending(r.refracted_origin, r.refracted, w, p.depth + 1u)
            : TracePending(r.reflected_origin, r.reflected, w, p.depth + 1u);
        have_next = true;
    }
    return have_next;
}

// The seed's Trace for every work item of this invocation, as one loop over the rays of their ray
// trees, depth first: each turn walks the scene for one ray (one closest-hit query site, inlined
// once) and shades what it meets, and a lane whose ray tree is done starts its next item in the
// same turn.
//
// Why items: llvmpipe (Mesa 22.3) runs a shader's lanes in lockstep, so a loop runs until its
// last lane leaves it, and every turn costs a whole walk and shading, masked, whatever the lanes
// left in it. With one ray tree per lane, a lane whose pixel saw the background waited for the
// deepest glass pixel beside it; with several items per lane each lane's turns are the sum of its
// items' rays, which varies far less between lanes than one tree's (Aila and Laine 2009's
// persistent threads that fetch new work, without the atomics, which lavapipe runs lane by lane).
// The README's tracer notes have the measurements.
//
// One walk per turn, at its top: llvmpipe runs a loop's body at least once even when no lane
// enters it, and both sides of every branch, masked. So a loop nested inside for the next ray's
// walk ran one masked walk more after every pixel's last hit, and one query site is one walk for
// lavapipe to inline and compile, not two. A lane whose first ray's hit is given still runs that
// turn's walk, masked, beside the others.
void trace_items() {
    if (!TRACE_STORE_PER_ITEM) {
        [[unroll]] for (uint q = 0u; q < TRACE_ITEMS_PER_LANE; ++q) {
            trace_kept[q] = vec3(0.0);
        }
    }
    TraceItem item;
    uint k = 0u;
    if (!trace_item_begin(k, item)) {
        return;
    }
    uvec2 waiting = uvec2(0u);
    vec3 colour = vec3(0.0);
    TracePending p = item.first;
#ifdef TRACE_ITEMS_WALKED
    // Where every item's first ray is walked (raytrace mode), a ray that meets nothing is not
    // shaded: the lane takes its next ray and walks again in the same turn, until it has a hit to
    // shade or no item left, and lanes with a hit wait. llvmpipe runs the shading, masked,
    // whatever lanes need it, so it ran for every ray; now once per hit. The rays and their order
    // are the same, so the images. glass.toml's trace pass 128.1 -> 110.7 ms (the README's tracer
    // notes). The advance to the next ray at the walk's loop top, one site, so that lavapipe
    // inlines the next item's start once.
    bool advance = false;
    for (;;) {
        SurfaceHit hit;
        bool found;
        do {
            if (advance && !trace_advance(waiting, colour, p, k, item)) {
                return;
            }
            advance = false;
            float t_max = p.depth == 0u ? item.t_max : TRACE_INFINITY;
            found = scene_closest(p.origin, p.dir, t_max, hit);
            if (!found) {
                colour += p.weight * trace_background();
#ifdef TRACE_COUNT_RAYS
                trace_count(p.depth, 1u, 0u);
#endif
                advance = true;
            }
        } while (!found);
#ifdef TRACE_COUNT_RAYS
        uint turn_depth = p.depth;
        trace_turn_shadows = 0u;
#endif
        TracePending next;
        bool have_next = trace_shade(hit, p, item, colour, waiting, next);
#ifdef TRACE_COUNT_RAYS
        trace_count(turn_depth, 1u, trace_turn_shadows);
#endif
        if (have_next) {
            p = next;
        } else {
            advance = true;
        }
    }
#else
    // Items whose first hit may be given (hybrid mode's): one walk and one shading per turn. The
    // order above cost hybrid mode's room 8% more instructions, even with its walk loop left at
    // one turn (not found why), and a lane whose next item starts at a given hit would walk
    // nothing in its extra turn.
    for (;;) {
        SurfaceHit hit = item.hit;
        bool found = item.start != TRACE_FIRST_MISS;
        bool walked = p.depth != 0u || item.start == TRACE_FIRST_WALK;
        if (walked) {
            float t_max = p.depth == 0u ? item.t_max : TRACE_INFINITY;
            found = scene_closest(p.origin, p.dir, t_max, hit);
        }
#ifdef TRACE_COUNT_RAYS
        uint turn_depth = p.depth;
        trace_turn_shadows = 0u;
#endif
        bool have_next = false;
        TracePending next;
        if (found) {
            have_next = trace_shade(hit, p, item, colour, waiting, next);
        } else {
            colour += p.weight * trace_background();
        }
#ifdef TRACE_COUNT_RAYS
        trace_count(turn_depth, walked ? 1u : 0u, trace_turn_shadows);
#endif
        if (have_next) {
            p = next;
        } else if (!trace_advance(waiting, colour, p, k, item)) {
            return;
        }
    }
#endif
}

// A SurfaceHit for items whose first ray is walked (its fields are never read).
SurfaceHit trace_no_hit() {
    SurfaceHit none;
    none.t = 0.0;
    none.position = vec3(0.0);
    none.geometric_normal = vec3(0.0, 0.0, 1.0);
    none.shading_normal = vec3(0.0, 0.0, 1.0);
    none.material = 0u;
    none.primitive = 0xffffffffu;
    return none;
}

// A work item that walks a primary ray from origin along the unit dir, meeting surfaces with
// t_min < t < t_max only (the camera's clip planes). The walk starts at t_min (every provider
// takes a t_max only); the hit's position is on its surface whatever the start.
TraceItem trace_primary_item(vec3 origin, vec3 dir, float t_min, float t_max) {
    TraceItem item;
    item.first = TracePending(origin + t_min * dir, dir, vec3(1.0), 0u);
    item.t_max = t_max - t_min;
    item.start = TRACE_FIRST_WALK;
    item.hit = trace_no_hit();
    item.view = -dir;
    item.given_local = false;
    item.local = vec3(0.0);
    return item;
}

#ifdef TRACE_COUNT_RAYS
// The entry of level_rays after its levels (src/passes/trace.rs's LEVELS) where a kernel says that
// llvmpipe cut its loops short (trace_loop_check).
const uint TRACE_LOOP_CHECK_ENTRY = 65u;

// Whether this invocation's loops ran to their end. llvmpipe (Mesa 22.3, lp_bld_ir_common.c's
// lp_exec_endloop) counts every turn of every loop of an invocation batch against one limiter,
// LP_MAX_TGSI_LOOP_ITERATIONS (65,535), and past it ends each loop at its next turn, silently:
// a batch whose ray trees need more loses rays (the README's Limits). So once its work is done the
// kernel runs a loop of trace_check_turns turns (a push constant, so the compiler keeps the loop):
// past the limit it ends after one or two (NIR peels the first turn out of the loop), and the
// kernel flags the frame in TRACE_LOOP_CHECK_ENTRY, which the host turns into an error rather
// than deliver it with rays missing. Other drivers have no limiter, and the loop runs out.
// (A batch within trace_check_turns of the limit is flagged too; it gives up nothing but those
// few turns.)
void trace_loop_check() {
    uint turns = 0u;
    do {
        ++turns;
    } while (turns < trace_check_turns);
    // Not `turns < trace_check_turns`: NIR knows the loop's exit condition to be false after it,
    // and folded that check away.
    if (turns != trace_check_turns) {
        level_rays[TRACE_LOOP_CHECK_ENTRY].x = 1u;
    }
}
#endif

#endif
