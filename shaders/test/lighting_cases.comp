#version 460
#extension GL_GOOGLE_include_directive : require
// Evaluates lighting.glsl on a buffer of independent cases, one light and one material each, so
// tests can hold the shader's light model to the double-precision reference (src/reference).
#include "lighting.glsl"

layout(local_size_x = 64) in;

struct Case {
    vec4 x;               // xyz: surface point (relative to the light frame)
    vec4 n;               // xyz: normal, used as given
    vec4 v;               // xyz: unit vector to the viewer
    vec4 global_ambient;  // xyz
};

layout(std430, set = 0, binding = 2) readonly buffer Cases { Case cases[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Results { vec4 results[]; };

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= cases.length()) {
        return;
    }
    Case c = cases[i];
    Material m = materials[i];
    // shade() with exactly one light: light i, saturated as shade() saturates.
    vec3 colour = saturate_colour(
        saturate_colour(m.emission.xyz + saturate_colour(m.ambient.xyz * c.global_ambient.xyz))
        + light_contribution(lights[i], m, c.x.xyz, c.n.xyz, c.v.xyz));
    results[i] = vec4(colour, 0.0);
}
