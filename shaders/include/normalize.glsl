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
    // Scaled by 2^-e for largest's exponent e (clamped so that the factor, 2^-126 at its
    // smallest, is never a denormal): exact, so the one rounding is the final product's, and the
    // largest component lands in [1, 2) (in [2, 4) above 2^127, below 2 for a denormal). Three
    // multiplies where v / largest was three divisions; v * (1.0 / largest), one division but a
    // rounded factor, made --no-plan's glass image differ from the planned one by more than the
    // few ulps hybrid.rs's test allows. An overflowed component keeps its sign as the direction;
    // the finite ones are nothing beside it.
    uint e = min(floatBitsToUint(largest) >> 23, 253u);
    vec3 scaled = isinf(largest) ? mix(vec3(0.0), sign(v), isinf(v))
                                 : v * uintBitsToFloat((254u - e) << 23);
    return scaled * (1.0 / length(scaled));
}

#endif
