// The light model of SPEC section 3, in single precision. Its double-precision twin is
// src/reference/light.rs; tests hold the two to each other, so change both together.
//
// Positions are relative to the camera eye (camera-relative rendering keeps f32 precise for scenes
// far from the origin). Specialisation constants drop the work a scene does not need.
#ifndef LAMPA_LIGHTING_GLSL
#define LAMPA_LIGHTING_GLSL

#include "bindings.glsl"

layout(constant_id = 0) const uint LIGHT_COUNT = 1u;
layout(constant_id = 1) const bool HAS_DIRECTIONAL = true;
layout(constant_id = 2) const bool HAS_POINT = true;
layout(constant_id = 3) const bool HAS_SPOT = true;
layout(constant_id = 4) const bool LOCAL_VIEWER = false;
layout(constant_id = 5) const bool TWO_SIDE = false;

// The smallest denominator the attenuation divides by (MIN_ATTENUATION_DENOMINATOR in the
// reference): a light at the surface with k0 = 0 stays finite.
const float MIN_ATTENUATION_DENOMINATOR = 1e-12;

// Where products and sums of colours saturate (MAX_COLOUR in src/scene/types.rs, which also bounds
// every colour the parser accepts): finite input never shades to infinity, and so never to NaN
// (infinity times a zero cosine), whatever the colours' magnitudes.
const float MAX_COLOUR = 1e30;
const float FLT_MAX = 3.402823466e38;

vec3 saturate_colour(vec3 c) {
    return min(c, vec3(MAX_COLOUR));
}

// base^s with OpenGL's 0^0 = 1 (GLSL leaves pow(0, 0) undefined), and never NaN for base <= 0.
float spec_power(float base, float s) {
    if (s == 0.0) {
        return 1.0;
    }
    return base > 0.0 ? pow(base, s) : 0.0;
}

// Light `light` at surface point x (camera-relative) with unit normal n and unit view vector v.
// Degenerate cases, as the reference (src/reference/light.rs lists them): a zero normal lights
// nothing but the ambient terms; a light at x has L = n; opposite L and V have N.H = 0; the
// attenuation denominator is at least MIN_ATTENUATION_DENOMINATOR; the spot's cos(cutoff) comes
// from the host in double precision (exactly 0 at 90 degrees).
vec3 light_contribution(Light light, Material m, vec3 x, vec3 n, vec3 v) {
    uint kind = light.kind.x;
    vec3 l;
    float att = 1.0;
    float spot = 1.0;
    if (HAS_DIRECTIONAL && kind == LIGHT_DIRECTIONAL) {
        l = -light.direction.xyz;
    } else {
        vec3 to_light = light.position.xyz - x;
        // Scaled by its largest component first: length() squares the components, which
        // overflows beyond 1.8e19 and left a far light lighting nothing (issue 15).
        float largest = max(abs(to_light.x), max(abs(to_light.y), abs(to_light.z)));
        vec3 scaled = largest > 0.0 ? to_light / largest : vec3(0.0);
        float scaled_len = length(scaled);
        l = largest > 0.0 ? scaled / scaled_len : n;
        // Finite, so that a zero coefficient times it stays 0 rather than NaN.
        float d = min(largest * scaled_len, FLT_MAX);
        vec3 k = light.attenuation.xyz;
        att = 1.0 / max(k.x + k.y * d + k.z * d * d, MIN_ATTENUATION_DENOMINATOR);
        if (HAS_SPOT && kind == LIGHT_SPOT) {
            float c = dot(-l, light.direction.xyz);
            spot = c >= light.direction.w ? spec_power(max(c, 0.0), light.ambient.w) : 0.0;
        }
    }
    float n_dot_l = dot(n, l);
    // Each product of two colours saturates before anything multiplies it (the reference does the
    // same, at the same points).
    vec3 colour = saturate_colour(m.ambient.xyz * light.ambient.xyz)
                + saturate_colour(m.diffuse.xyz * light.diffuse.xyz) * max(n_dot_l, 0.0);
    if (n_dot_l > 0.0) {
        vec3 h = l + v;
        float h_len = length(h);
        float n_dot_h = h_len > 0.0 ? max(dot(n, h / h_len), 0.0) : 0.0;
        colour += saturate_colour(m.specular.xyz * light.specular.xyz)
                * spec_power(n_dot_h, m.specular.w);
    }
    return saturate_colour((att * spot) * saturate_colour(colour));
}

vec3 shade(Material m, vec3 global_ambient, vec3 x, vec3 n, vec3 v) {
    vec3 colour = saturate_colour(m.emission.xyz + saturate_colour(m.ambient.xyz * global_ambient));
    for (uint i = 0u; i < LIGHT_COUNT; ++i) {
        colour = saturate_colour(colour + light_contribution(lights[i], m, x, n, v));
    }
    return colour;
}

#endif
