// The G-buffer pass's fragment work (gbuffer.glsl has the layout), shared by its pixel and
// Gouraud variants.
#ifndef LAMPA_GBUFFER_WRITE_GLSL
#define LAMPA_GBUFFER_WRITE_GLSL

#define LAMPA_LIGHTS_IN_UNIFORM_BUFFER
#define LAMPA_RASTER_DRAW
#include "bindings.glsl"
#include "gbuffer.glsl"

layout(location = 0) in vec3 in_position;
layout(location = 1) in vec3 in_normal;

layout(location = 0) out uvec4 out_hit;
layout(location = 1) out uvec2 out_normals;

void gbuffer_write() {
    // Derivatives are taken in uniform control flow, before any branch.
    vec3 geometric = safe_normalize(cross(dFdx(in_position), dFdy(in_position)));
    // The counter-clockwise front faces the viewer on a front face: orient the screen-space
    // normal so (an edge-on triangle, whose derivatives vanish, faces along the ray).
    if (geometric == vec3(0.0)) {
        geometric = -safe_normalize(in_position);
    }
    bool toward_viewer = dot(geometric, -in_position) >= 0.0;
    vec3 g = (toward_viewer == gl_FrontFacing) ? geometric : -geometric;
    vec3 n = safe_normalize(in_normal);
    if (n == vec3(0.0)) {
        n = g;
    }
    out_hit = uvec4(floatBitsToUint(in_position), draw_material);
    out_normals = uvec2(gbuffer_pack_normal(n), gbuffer_pack_normal(g));
}

#endif
