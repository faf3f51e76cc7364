#version 460
#extension GL_GOOGLE_include_directive : require
// Hybrid mode's G-buffer pass with pixel shading: only the primary hit; the trace pass lights it.
#include "gbuffer_write.glsl"

void main() {
    gbuffer_write();
}
