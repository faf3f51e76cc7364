#version 460
#extension GL_GOOGLE_include_directive : require
#define LAMPA_LIGHTS_IN_UNIFORM_BUFFER
#define LAMPA_RASTER_DRAW
// The forward pass's vertex stage for vertex shading, OpenGL 1.x's Gouraud stage: the light model
// at the vertex, each channel clamped to [0, 1], and a back colour for two-sided lighting. Only
// the colours go on to the fragment stage: it needs nothing else.
#include "lighting.glsl"

layout(location = 0) in vec3 in_position;  // camera-relative world position
layout(location = 1) in vec3 in_normal;

layout(location = 0) out vec3 out_front;
layout(location = 1) out vec3 out_back;  // written and read only with TWO_SIDE

void main() {
    gl_Position = frame.view_proj * vec4(in_position, 1.0);
    vec3 n = safe_normalize(in_normal);
    vec3 v = frame.view_back.xyz;
    if (LOCAL_VIEWER) {
        float dist = length(in_position);
        // At the eye itself V is undefined; the reference takes V = 0 there.
        v = dist > 0.0 ? -in_position / dist : vec3(0.0);
    }
    Material m = material_at(draw_material);
    out_front = clamp(shade(m, frame.global_ambient.xyz, in_position, n, v), 0.0, 1.0);
    if (TWO_SIDE) {
        Material b = material_at(draw_back_material);
        out_back = clamp(shade(b, frame.global_ambient.xyz, in_position, -n, v), 0.0, 1.0);
    }
}
