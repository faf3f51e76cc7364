#version 460
#extension GL_GOOGLE_include_directive : require
#define LAMPA_LIGHTS_AS_TEXELS
#define LAMPA_MATERIALS_AS_TEXELS
#define LAMPA_RASTER_DRAW
// The forward pass's vertex stage for pixel shading: hands the camera-relative position and the
// normal to the fragment stage, which lights every fragment.
#include "bindings.glsl"

layout(location = 0) in vec3 in_position;  // camera-relative world position
layout(location = 1) in vec3 in_normal;

layout(location = 0) out vec3 out_position;
layout(location = 1) out vec3 out_normal;

void main() {
    gl_Position = frame.view_proj * vec4(in_position, 1.0);
    out_position = in_position;
    out_normal = in_normal;
}
