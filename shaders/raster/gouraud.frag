#version 460
#extension GL_GOOGLE_include_directive : require
#define LAMPA_LIGHTS_IN_UNIFORM_BUFFER
#define LAMPA_RASTER_DRAW
// The forward pass's fragment stage for vertex shading: the interpolated colour of the visible
// face.
#include "lighting.glsl"

layout(location = 0) in vec3 in_front;
layout(location = 1) in vec3 in_back;

layout(location = 0) out vec4 out_colour;

void main() {
    out_colour = vec4(TWO_SIDE && !gl_FrontFacing ? in_back : in_front, 1.0);
}
