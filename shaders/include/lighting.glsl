// The light model of SPEC section 3, in single precision. Its double-precision twin is
// src/reference/light.rs; tests hold the two to each other, so change both together.
//
// Positions are relative to the camera eye (camera-relative rendering keeps f32 precise for scenes
// far from the origin). Specialisation constants drop the work a scene does not need.
#ifndef LAMPA_LIGHTING_GLSL
#define LAMPA_LIGHTING_GLSL

#include "bindings.glsl"

// LIGHT_COUNT (constant 0) is bindings.glsl's.
layout(constant_id = 1) const bool HAS_DIRECTIONAL = true;
layout(constant_id = 2) const bool HAS_POINT = true;
layout(constant_id = 3) const bool HAS_SPOT = true;
layout(constant_id = 4) const bool LOCAL_VIEWER = false;
layout(constant_id = 5) const bool TWO_SIDE = false;
// The lights grouped by kind: the light buffer holds DIRECTIONAL_COUNT directional lights, then
// POINT_COUNT point lights, then SPOT_COUNT spots, so shade() knows each light's kind when the
// pipeline is built and runs only that kind's code (as Mesa generates a fixed-function program
// per light setup). Where the three do not add up to LIGHT_COUNT (left at their defaults), the
// lights are in any order and shade() reads each one's kind.
layout(constant_id = 7) const uint DIRECTIONAL_COUNT = 0u;
layout(constant_id = 8) const uint POINT_COUNT = 0u;
layout(constant_id = 9) const uint SPOT_COUNT = 0u;
const bool GROUPED_BY_KIND = DIRECTIONAL_COUNT + POINT_COUNT + SPOT_COUNT == LIGHT_COUNT;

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

// The ambient, diffuse and specular terms of `light` arriving along unit l (before attenuation
// and the spot factor). A zero normal lights nothing but the ambient term; opposite L and V have
// N.H = 0. Each product of two colours saturates before anything multiplies it (the reference does
// the same, at the same points).
vec3 light_terms(Light light, Material m, vec3 l, vec3 n, vec3 v) {
    float n_dot_l = dot(n, l);
    vec3 colour = saturate_colour(m.ambient.xyz * light.ambient.xyz)
                + saturate_colour(m.diffuse.xyz * light.diffuse.xyz) * max(n_dot_l, 0.0);
    if (n_dot_l > 0.0) {
        vec3 h = l + v;
        float h_len = length(h);
        float n_dot_h = h_len > 0.0 ? max(dot(n, h) / h_len, 0.0) : 0.0;
        colour += saturate_colour(m.specular.xyz * light.specular.xyz)
                * spec_power(n_dot_h, m.specular.w);
    }
    return saturate_colour(colour);
}

vec3 directional_contribution(Light light, Material m, vec3 n, vec3 v) {
    return light_terms(light, m, -light.direction.xyz, n, v);
}

// A point light's (spot = false) or a spot's (spot = true; a constant at every call, so the cone
// test is compiled in or out) attenuation times its spot factor at x, and in `l` the unit vector
// to it. A light at x has L = n; the attenuation denominator is at least
// MIN_ATTENUATION_DENOMINATOR; the spot's cos(cutoff) comes from the host in double precision
// (exactly 0 at 90 degrees).
float positional_factor(Light light, vec3 x, vec3 n, bool spot_light, out vec3 l) {
    vec3 to_light = light.position.xyz - x;
    // Scaled by its largest component first: length() squares the components, which overflows
    // beyond 1.8e19 and left a far light lighting nothing (issue 15).
    float largest = max(abs(to_light.x), max(abs(to_light.y), abs(to_light.z)));
    vec3 scaled = largest > 0.0 ? to_light * (1.0 / largest) : vec3(0.0);
    float scaled_len = length(scaled);
    l = largest > 0.0 ? scaled * (1.0 / scaled_len) : n;
    // Finite, so that a zero coefficient times it stays 0 rather than NaN.
    float d = min(largest * scaled_len, FLT_MAX);
    vec3 k = light.attenuation.xyz;
    float att = 1.0 / max(k.x + k.y * d + k.z * d * d, MIN_ATTENUATION_DENOMINATOR);
    float spot = 1.0;
    if (spot_light) {
        float c = dot(-l, light.direction.xyz);
        spot = c >= light.direction.w ? spec_power(max(c, 0.0), light.ambient.w) : 0.0;
    }
    return att * spot;
}

vec3 positional_contribution(Light light, Material m, vec3 x, vec3 n, vec3 v, bool spot_light) {
    vec3 l;
    float factor = positional_factor(light, x, n, spot_light, l);
    return saturate_colour(factor * light_terms(light, m, l, n, v));
}

// Light `light` at surface point x (camera-relative) with unit normal n and unit view vector v,
// of whichever kind it is, and in `ambient_only` what it is for m without its diffuse and
// specular colours (a shadowed light's term, SPEC 3), from the same evaluation of the light. With
// those two zero, light_terms adds +0 to the ambient product (finite colours times finite
// cosines) and returns that product, so `ambient_only` equals this function's result for such a
// material to the bit. Degenerate cases are those of the reference (src/reference/light.rs lists
// them).
vec3 light_contribution_split(Light light, Material m, vec3 x, vec3 n, vec3 v,
                              out vec3 ambient_only) {
    vec3 ambient = saturate_colour(m.ambient.xyz * light.ambient.xyz);
    uint kind = light.kind.x;
    if (HAS_DIRECTIONAL && kind == LIGHT_DIRECTIONAL) {
        ambient_only = ambient;
        return directional_contribution(light, m, n, v);
    }
    vec3 l;
    float factor = positional_factor(light, x, n, HAS_SPOT && kind == LIGHT_SPOT, l);
    ambient_only = saturate_colour(factor * ambient);
    return saturate_colour(factor * light_terms(light, m, l, n, v));
}

// light_contribution_split without the shadowed term (the compiler drops it).
vec3 light_contribution(Light light, Material m, vec3 x, vec3 n, vec3 v) {
    vec3 unused;
    return light_contribution_split(light, m, x, n, v, unused);
}

vec3 shade(Material m, vec3 global_ambient, vec3 x, vec3 n, vec3 v) {
    vec3 colour = saturate_colour(m.emission.xyz + saturate_colour(m.ambient.xyz * global_ambient));
    if (GROUPED_BY_KIND) {
        for (uint i = 0u; i < DIRECTIONAL_COUNT; ++i) {
            colour = saturate_colour(colour + directional_contribution(light_at(i), m, n, v));
        }
        for (uint i = DIRECTIONAL_COUNT; i < DIRECTIONAL_COUNT + POINT_COUNT; ++i) {
            colour = saturate_colour(colour + positional_contribution(light_at(i), m, x, n, v, false));
        }
        for (uint i = DIRECTIONAL_COUNT + POINT_COUNT; i < LIGHT_COUNT; ++i) {
            colour = saturate_colour(colour + positional_contribution(light_at(i), m, x, n, v, true));
        }
    } else {
        for (uint i = 0u; i < LIGHT_COUNT; ++i) {
            colour = saturate_colour(colour + light_contribution(light_at(i), m, x, n, v));
        }
    }
    return colour;
}

#endif
