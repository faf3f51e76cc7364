#version 460
#extension GL_GOOGLE_include_directive : require
// raytrace mode with a frame's lights shared out among dispatches (trace.glsl's LIGHT_GROUPS, the
// plan's light_groups: only where lavapipe's loop limit calls for it): the kernel of trace.comp
// and trace_list.comp, with both walks and no variants (it is a fallback, so its longer pipeline
// build does not matter), adding each dispatch's colour to a float target.
#define LAMPA_TRACE_FLOAT_TARGET
#include "trace_kernel.glsl"
