#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : require
// hybrid mode: each pixel's primary hit from the G-buffer (gbuffer.glsl), rebuilt as bvh.glsl's
// SurfaceHit, then the seed's Trace from it (trace.glsl's trace_secondary_with: reflected and
// refracted rays over the BVH, shadow rays). The BVH holds the triangles the raster pass drew
// (spheres tessellated), so no spawned ray starts inside a surface it was not drawn on. Rays are counted per
// level as in trace.comp (hybrid casts no primary rays: its level 0 has only shadow rays).

#define TRACE_COUNT_RAYS

// Every invocation reads the same light: from a uniform buffer where they fit (bindings.glsl).
#define LAMPA_LIGHTS_IN_EITHER_BUFFER
#define LAMPA_MATERIALS_AS_TEXELS
#include "bvh.glsl"
#include "trace.glsl"
#include "gbuffer.glsl"

layout(local_size_x = 8, local_size_y = 8) in;

layout(constant_id = 6) const bool VERTEX_SHADING = false;

layout(set = 0, binding = 5, rgba32ui) readonly uniform uimage2D gbuffer_hit;
layout(std430, set = 0, binding = 6) buffer TraceRays { uvec2 level_rays[]; };
layout(set = 0, binding = 7, rgba32f) uniform image2D colour_target;
layout(set = 0, binding = 8, rg32ui) readonly uniform uimage2D gbuffer_normals;

void main() {
    for (uint d = 0u; d <= MAX_DEPTH; ++d) {
        trace_level_rays[d] = uvec2(0u);
    }
    ivec2 pixel = ivec2(gl_GlobalInvocationID.xy);
    if (all(lessThan(pixel, imageSize(colour_target)))) {
        uvec4 h = imageLoad(gbuffer_hit, pixel);
        vec3 colour = trace_background();
        if (h.w != GBUFFER_MISS) {
            uvec2 normals = imageLoad(gbuffer_normals, pixel).xy;
            SurfaceHit hit;
            hit.position = uintBitsToFloat(h.xyz);
            hit.t = length(hit.position);
            hit.shading_normal = gbuffer_unpack_normal(normals.x);
            hit.geometric_normal = gbuffer_unpack_normal(normals.y);
            hit.material = h.w;
            hit.primitive = 0xffffffffu;
            // The eye is the origin: the primary ray runs from it through the hit.
            vec3 dir = hit.t > 0.0 ? hit.position / hit.t : -hit.geometric_normal;
            // The primary surface's local colour is the raster pass's (SPEC 3): OpenGL's infinite
            // viewer unless local_viewer, with shadow rays; or with vertex shading the Gouraud
            // colour, which has no per-light terms left to shadow.
            vec3 local;
            if (VERTEX_SHADING) {
                local = imageLoad(colour_target, pixel).xyz;
            } else {
                bool back_lit = TWO_SIDE && !(dot(hit.geometric_normal, dir) < 0.0);
                uint mi = back_lit ? material_at(hit.material).back.x : hit.material;
                vec3 n = back_lit ? -hit.shading_normal : hit.shading_normal;
                vec3 v = LOCAL_VIEWER ? -dir : frame.view_back.xyz;
                local = trace_local(material_at(mi), hit.position, n, v, hit.geometric_normal);
            }
            colour = trace_secondary_with(hit, dir, true, local);
        }
        imageStore(colour_target, pixel, vec4(colour, 1.0));
    }
    for (uint d = 0u; d <= MAX_DEPTH; ++d) {
        uvec2 c = subgroupAdd(trace_level_rays[d]);
        if (subgroupElect()) {
            if (c.x != 0u) {
                atomicAdd(level_rays[d].x, c.x);
            }
            if (c.y != 0u) {
                atomicAdd(level_rays[d].y, c.y);
            }
        }
    }
}
