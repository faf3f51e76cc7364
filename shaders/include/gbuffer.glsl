// Hybrid mode's G-buffer, written by shaders/raster/gbuffer*.frag and read by
// shaders/trace/hybrid.comp: what the trace pass needs of the primary hit, and nothing else.
//
//   gbuffer_hit (rgba32ui, 16 bytes): xyz the camera-relative hit point's f32 bits (the primary
//     ray's direction is its normalisation: the eye is the origin), w the GPU material index of
//     the triangle's front, GBUFFER_MISS where nothing was drawn.
//   gbuffer_normals (rg32ui, 8 bytes): the shading normal (interpolated, renormalised; the
//     geometric normal where it is zero) and the geometric normal (the triangle's
//     counter-clockwise front, as bvh.glsl's SurfaceHit), each octahedral in two snorm16.
//
// Why these formats: the point is kept in full f32 (a 16-bit depth or position would move the
// spawn point by more than trace.glsl's SPAWN_OFFSET and make acne); snorm16 octahedral normals
// err by at most about 4e-5 radians (a bound from the 16-bit step, not a measurement), which
// moves a shininess-100 highlight by well under one 8-bit step and a reflected ray by 1e-4 of its
// length; only the end-to-end image error is measured (tests/it/hybrid.rs, against the f64
// reference).
#ifndef LAMPA_GBUFFER_GLSL
#define LAMPA_GBUFFER_GLSL

const uint GBUFFER_MISS = 0xffffffffu;

vec2 gbuffer_oct_wrap(vec2 v) {
    return (1.0 - abs(v.yx)) * vec2(v.x >= 0.0 ? 1.0 : -1.0, v.y >= 0.0 ? 1.0 : -1.0);
}

// A unit vector (or zero, which decodes to +z) to the octahedron's square, packed as snorm16.
uint gbuffer_pack_normal(vec3 n) {
    float l1 = abs(n.x) + abs(n.y) + abs(n.z);
    if (!(l1 > 0.0)) {
        return packSnorm2x16(vec2(0.0));
    }
    n /= l1;
    vec2 e = n.z >= 0.0 ? n.xy : gbuffer_oct_wrap(n.xy);
    return packSnorm2x16(e);
}

vec3 gbuffer_unpack_normal(uint packed) {
    vec2 e = unpackSnorm2x16(packed);
    vec3 n = vec3(e, 1.0 - abs(e.x) - abs(e.y));
    if (n.z < 0.0) {
        n.xy = gbuffer_oct_wrap(n.xy);
    }
    return normalize(n);
}

#endif
