// safe_normalize, for the passes (through bindings.glsl) and the BVH's hit normals (bvh.glsl).
#ifndef LAMPA_NORMALIZE_GLSL
#define LAMPA_NORMALIZE_GLSL

// normalize() of a zero vector is NaN, which would blacken whole triangles; zero stays zero here
// and the light model treats a zero normal as lighting nothing but the ambient terms.
// Scaled by its largest component first: length() squares the components, which overflows above
// about 1.8e19 and flushes to zero below about 1e-19, and a cross product of two edges reaches
// those at edges of 4e9 and 3e-10 units: hybrid's facet normals came out zero and its glass
// speckled in a scene scaled by 1e11 or 1e-9 (the precision study, tests/it/precision.rs).
vec3 safe_normalize(vec3 v) {
    float largest = max(abs(v.x), max(abs(v.y), abs(v.z)));
    if (!(largest > 0.0)) {
        return vec3(0.0);
    }
    // An overflowed component keeps its sign as the direction; the finite ones are nothing beside it.
    vec3 scaled = isinf(largest) ? mix(vec3(0.0), sign(v), isinf(v)) : v / largest;
    return scaled / length(scaled);
}

#endif
