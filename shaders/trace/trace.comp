#version 460
#extension GL_GOOGLE_include_directive : require
// raytrace mode over a BVH tree (the plan builds one for every scene but a list scene, and for
// every scene with --no-plan): the kernel is shaders/include/trace_kernel.glsl, without the walk
// of a list scene, which lavapipe would otherwise inline at both query sites and optimise before
// dropping it as dead (trace_list.comp is the converse). A list beside the tree (bvh.glsl's
// LIST_BESIDE_TREE) is walked here.
#define LAMPA_BVH_TREE_ONLY
// Also compiled without the triangle code, the sphere code and the exact-Fresnel code, in every
// combination (build.rs); the plan picks the variant without what its scene lacks.
// lampa-variants: LAMPA_WITHOUT_TRIANGLES LAMPA_WITHOUT_SPHERES LAMPA_WITHOUT_EXACT_FRESNEL
#include "trace_kernel.glsl"
