#version 460
#extension GL_GOOGLE_include_directive : require
// raytrace mode over a BVH tree (the plan builds one for every scene but a list scene, and for
// every scene with --no-plan): the kernel is shaders/include/trace_kernel.glsl, without the list
// walk, which lavapipe would otherwise inline at both query sites and optimise before dropping it
// as dead (trace_list.comp is the converse).
#define LAMPA_BVH_TREE_ONLY
#include "trace_kernel.glsl"
