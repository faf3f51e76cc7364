#version 460
#extension GL_GOOGLE_include_directive : require
#define LAMPA_LIGHTS_AS_TEXELS
#define LAMPA_MATERIALS_AS_TEXELS
#define LAMPA_RASTER_DRAW
// The forward pass's fragment stage for pixel shading: lights the fragment with the
// interpolated, renormalised normal (unclamped).
#include "lighting.glsl"

layout(location = 0) in vec3 in_position;
layout(location = 1) in vec3 in_normal;

layout(location = 0) out vec4 out_colour;

void main() {
    // Derivatives are taken in uniform control flow, before any branch.
    vec3 geometric = safe_normalize(cross(dFdx(in_position), dFdy(in_position)));
    vec3 n = safe_normalize(in_normal);
    if (n == vec3(0.0)) {
        // Opposed vertex normals can cancel; the face normal, oriented to the front, stands in.
        bool toward_viewer = dot(geometric, -in_position) >= 0.0;
        n = (toward_viewer == gl_FrontFacing) ? geometric : -geometric;
    }
    vec3 v = frame.view_back.xyz;
    if (LOCAL_VIEWER) {
        float dist = length(in_position);
        // At the eye itself V is undefined; the reference takes V = 0 there.
        v = dist > 0.0 ? -in_position / dist : vec3(0.0);
    }
    // Each load at a uniform index, loaded once for all lanes; the face picks per lane.
    Material m = material_at(draw_material);
    if (TWO_SIDE && !gl_FrontFacing) {
        m = material_at(draw_back_material);
        n = -n;
    }
    out_colour = vec4(shade(m, frame.global_ambient.xyz, in_position, n, v), 1.0);
}
