#version 460
#extension GL_GOOGLE_include_directive : require
// Hybrid mode's G-buffer pass with vertex shading: the primary hit, and OpenGL's Gouraud colour
// of the visible face as the primary surface's local colour (the trace pass adds the traced terms).
#include "gbuffer_write.glsl"

layout(location = 3) in vec3 in_front;
layout(location = 4) in vec3 in_back;

layout(location = 2) out vec4 out_colour;

void main() {
    gbuffer_write();
    out_colour = vec4(gl_FrontFacing ? in_front : in_back, 1.0);
}
