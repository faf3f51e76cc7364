#version 460
#extension GL_GOOGLE_include_directive : require
#define LAMPA_LIGHTS_IN_UNIFORM_BUFFER
#define LAMPA_RASTER_DRAW
// Hybrid mode's G-buffer pass with vertex shading: what the pixel-shading vertex stage hands on
// (the hit's position, normal and material, for the trace pass), and OpenGL's Gouraud colours as
// gouraud.vert computes them (the primary surface's local colour).
#include "lighting.glsl"

layout(location = 0) in vec3 in_position;  // camera-relative world position
layout(location = 1) in vec3 in_normal;

layout(location = 0) out vec3 out_position;
layout(location = 1) out vec3 out_normal;
layout(location = 3) out vec3 out_front;
layout(location = 4) out vec3 out_back;  // written and read only with TWO_SIDE

void main() {
    gl_Position = frame.view_proj * vec4(in_position, 1.0);
    out_position = in_position;
    out_normal = in_normal;
    vec3 n = safe_normalize(in_normal);
    vec3 v = frame.view_back.xyz;
    if (LOCAL_VIEWER) {
        float dist = length(in_position);
        // At the eye itself V is undefined; the reference takes V = 0 there.
        v = dist > 0.0 ? -in_position / dist : vec3(0.0);
    }
    Material m = material_at(draw_material);
    out_front = clamp(shade(m, frame.global_ambient.xyz, in_position, n, v), 0.0, 1.0);
    out_back = out_front;
    if (TWO_SIDE) {
        Material b = material_at(draw_back_material);
        out_back = clamp(shade(b, frame.global_ambient.xyz, in_position, -n, v), 0.0, 1.0);
    }
}
