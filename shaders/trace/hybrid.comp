#version 460
#extension GL_GOOGLE_include_directive : require
// hybrid mode: each pixel's primary hit from the G-buffer (gbuffer.glsl), rebuilt as bvh.glsl's
// SurfaceHit, then the seed's Trace from it (trace.glsl's trace_items, TRACE_ITEMS_PER_LANE pixels
// per invocation: reflected and refracted rays over the BVH, shadow rays). The BVH holds the
// triangles the raster pass drew (spheres tessellated), so no spawned ray starts inside a surface
// it was not drawn on. Rays are counted per level as in trace_kernel.glsl (hybrid casts no primary
// rays: its level 0 has only shadow rays).

// Also compiled without the triangle code, the sphere code and the exact-Fresnel code, in every
// combination (build.rs); the plan picks the variant without what its scene lacks.
// lampa-variants: LAMPA_WITHOUT_TRIANGLES LAMPA_WITHOUT_SPHERES LAMPA_WITHOUT_EXACT_FRESNEL

#define TRACE_COUNT_RAYS
// Each item a pixel (trace.glsl's counts).
#define TRACE_LANE_ITEMS TRACE_ITEMS_PER_LANE

// Every invocation reads the same light: from a uniform buffer where they fit (bindings.glsl).
#define LAMPA_LIGHTS_IN_EITHER_BUFFER
#define LAMPA_MATERIALS_AS_TEXELS
#define LAMPA_MATERIAL_CONSTANTS
// The frame, trace_row_stride and trace_check_turns as push constants (bindings.glsl).
#define LAMPA_TRACE_PUSH
#include "bvh.glsl"
#include "trace.glsl"
#include "gbuffer.glsl"

// 64 x 1, as trace_kernel.glsl's (see there).
layout(local_size_x = TRACE_GROUP_SIZE) in;

layout(constant_id = 6) const bool VERTEX_SHADING = false;

layout(set = 0, binding = 5, rgba32ui) readonly uniform uimage2D gbuffer_hit;
layout(set = 0, binding = 7, rgba32f) writeonly uniform image2D colour_target;
#include "colour_before.glsl"
layout(set = 0, binding = 8, rg32ui) readonly uniform uimage2D gbuffer_normals;

// Item k is the pixel trace_item_pixel(k): its G-buffer hit is the first ray's. Pixels past the
// image's edge are skipped (trace_item_inside).
bool trace_item_begin(inout uint k, out TraceItem item) {
    ivec2 size = imageSize(colour_target);
    k = trace_item_inside(k, 1u, TRACE_ITEMS_PER_LANE, uvec2(size));
    ivec2 pixel = ivec2(trace_item_pixel(k));
    // Past the image's edge (no item there) the loads read its last pixel instead: an image load
    // out of bounds is undefined without robustImageAccess.
    ivec2 at = min(pixel, size - 1);
    uvec4 h = imageLoad(gbuffer_hit, at);
    uvec2 normals = imageLoad(gbuffer_normals, at).xy;
    SurfaceHit hit;
    hit.position = uintBitsToFloat(h.xyz);
    hit.t = length(hit.position);
    hit.shading_normal = gbuffer_unpack_normal(normals.x);
    hit.geometric_normal = gbuffer_unpack_normal(normals.y);
    hit.material = h.w;
    hit.primitive = 0xffffffffu;
    // The eye is the origin: the primary ray runs from it through the hit.
    vec3 dir = hit.t > 0.0 ? hit.position / hit.t : -hit.geometric_normal;
    item.first = TracePending(vec3(0.0), dir, vec3(1.0), 0u);
    item.t_max = TRACE_INFINITY;
    item.start = h.w != GBUFFER_MISS ? TRACE_FIRST_HIT : TRACE_FIRST_MISS;
    item.hit = hit;
    // The primary surface's local colour is the raster pass's (SPEC 3): OpenGL's infinite
    // viewer unless local_viewer, with shadow rays; or with vertex shading the Gouraud colour,
    // which has no per-light terms left to shadow.
    item.view = LOCAL_VIEWER ? -dir : frame.view_back.xyz;
    item.given_local = VERTEX_SHADING;
    // (Only the first of a frame's light groups: the target holds the groups' sum after it.)
    item.local = VERTEX_SHADING && trace_first_group() ? imageLoad(colour_before, at).xyz
                                                       : vec3(0.0);
    return k < TRACE_ITEMS_PER_LANE;
}

// A pixel's colour into the target, added to the frame's earlier light groups': inside the
// image.
void trace_store(ivec2 pixel, vec3 colour) {
    vec4 before = trace_first_group() ? vec4(0.0) : imageLoad(colour_before, pixel);
    imageStore(colour_target, pixel, vec4(before.xyz + colour, 1.0));
}

// Stored now or kept (trace.glsl's TRACE_STORE_PER_ITEM).
void trace_item_end(uint k, vec3 colour) {
    if (TRACE_STORE_PER_ITEM) {
        trace_store(ivec2(trace_item_pixel(k)), colour);
    } else {
        trace_keep(k, colour);
    }
}

void main() {
    bvh_load_list();
    lights_load();
    ivec2 size = imageSize(colour_target);
    // One turn per unit of work, counted per unit (trace_kernel.glsl's main says why).
    for (bool first = true; trace_next_work(first); first = false) {
        trace_count_begin();
        trace_items();
        [[unroll]] for (uint q = 0u; q < TRACE_KEPT_ITEMS; ++q) {
            ivec2 pixel = ivec2(trace_item_pixel(q));
            if (all(lessThan(pixel, size))) {
                trace_store(pixel, trace_kept[q]);
            }
        }
        trace_count_end();
    }
    trace_loop_check();
}
