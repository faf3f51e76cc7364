#version 460
#extension GL_GOOGLE_include_directive : require
// raytrace mode over a scene of a few primitives without a tree (bvh.glsl's list): the same kernel
// as trace.comp without the tree walk, which lavapipe would otherwise inline at both query sites
// and optimise before dropping it as dead: the pipeline's build (`bench`'s setup_ms) 144-157 ->
// 108-121 ms for Whitted, 128-144 -> 96-110 for glass (alternating runs), the image the same.
#define LAMPA_BVH_LIST_ONLY
// Also compiled without the triangle code, the sphere code and the exact-Fresnel code, in every
// combination (build.rs); the plan picks the variant without what its scene lacks.
// lampa-variants: LAMPA_WITHOUT_TRIANGLES LAMPA_WITHOUT_SPHERES LAMPA_WITHOUT_EXACT_FRESNEL
#include "trace_kernel.glsl"
