#version 460
#extension GL_GOOGLE_include_directive : require
// raytrace mode over a BVH tree (and, with the plan's --no-plan, over a list): the kernel is
// shaders/include/trace_kernel.glsl.
#include "trace_kernel.glsl"
