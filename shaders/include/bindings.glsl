// The descriptor set and push constants every lampa pass shares.
#ifndef LAMPA_BINDINGS_GLSL
#define LAMPA_BINDINGS_GLSL

#include "types.glsl"
#include "normalize.glsl"

// The scene's number of lights: lighting.glsl's light loop runs over them.
layout(constant_id = 0) const uint LIGHT_COUNT = 1u;

#if defined(LAMPA_LIGHTS_IN_UNIFORM_BUFFER)
// The raster pass reads its lights from a uniform buffer: every fragment reads the same light, and
// llvmpipe loads a uniform-buffer value at a uniform offset once for all lanes, where a storage
// buffer load is a masked load per lane (lp_bld_nir_soa.c). LIGHT_CAPACITY (at least 1) sizes it.
layout(constant_id = 10) const uint LIGHT_CAPACITY = 1u;
layout(std140, set = 0, binding = 0) uniform Lights { Light lights[LIGHT_CAPACITY]; };
Light light_at(uint i) { return lights[i]; }
#elif defined(LAMPA_LIGHTS_IN_EITHER_BUFFER)
// The traced kernels read them from the uniform buffer (as the raster pass, for the same reason)
// where they fit one (LIGHTS_UNIFORM), else from a storage buffer, which holds over a million on
// lavapipe. The plan binds the one buffer as both and picks.
layout(constant_id = 10) const uint LIGHT_CAPACITY = 1u;
layout(constant_id = 11) const bool LIGHTS_UNIFORM = true;
layout(std140, set = 0, binding = 0) uniform Lights { Light lights_uniform[LIGHT_CAPACITY]; };
layout(std430, set = 0, binding = 10) readonly buffer LightsStorage { Light lights_storage[]; };
// A scene's only light is loaded once, before any branch (lights_load, which each such kernel
// calls first): read inside the Trace loop, even at a constant index, llvmpipe (Mesa 22.3)
// gathered each of its components lane by lane, as it reads a uniform block anywhere inside
// control flow (Whitted's trace pass 6% faster loaded first). With more lights they are read
// where the light loop reads them: the first light loaded first and the others there made
// glass.toml's two 10% slower (the README's tracer notes).
Light light_only;
// That light's terms that do not move (its colours, attenuation, spot cutoff and exponent) as
// specialisation constants where the plan sets LIGHT_CONSTANTS (plan.rs's light_specialisation,
// the bits the buffer holds): a light's and a material's colours then multiply into constants,
// and the light's take no register across the Trace loop (Whitted's kernel 2.7% fewer
// instructions). Its position and direction stay in the buffer: a motion or aim_at moves them.
layout(constant_id = 640) const bool LIGHT_CONSTANTS = false;
layout(constant_id = 641) const float LIGHT_AMBIENT_R = 0.0;
layout(constant_id = 642) const float LIGHT_AMBIENT_G = 0.0;
layout(constant_id = 643) const float LIGHT_AMBIENT_B = 0.0;
layout(constant_id = 644) const float LIGHT_SPOT_EXPONENT = 0.0;
layout(constant_id = 645) const float LIGHT_DIFFUSE_R = 0.0;
layout(constant_id = 646) const float LIGHT_DIFFUSE_G = 0.0;
layout(constant_id = 647) const float LIGHT_DIFFUSE_B = 0.0;
layout(constant_id = 648) const float LIGHT_SPECULAR_R = 0.0;
layout(constant_id = 649) const float LIGHT_SPECULAR_G = 0.0;
layout(constant_id = 650) const float LIGHT_SPECULAR_B = 0.0;
layout(constant_id = 651) const float LIGHT_K0 = 0.0;
layout(constant_id = 652) const float LIGHT_K1 = 0.0;
layout(constant_id = 653) const float LIGHT_K2 = 0.0;
layout(constant_id = 654) const float LIGHT_COS_CUTOFF = 0.0;
void lights_load() {
    if (LIGHT_COUNT == 1u) {
        light_only = LIGHTS_UNIFORM ? lights_uniform[0] : lights_storage[0];
        if (LIGHT_CONSTANTS) {
            light_only.ambient =
                vec4(LIGHT_AMBIENT_R, LIGHT_AMBIENT_G, LIGHT_AMBIENT_B, LIGHT_SPOT_EXPONENT);
            light_only.diffuse.xyz = vec3(LIGHT_DIFFUSE_R, LIGHT_DIFFUSE_G, LIGHT_DIFFUSE_B);
            light_only.specular.xyz = vec3(LIGHT_SPECULAR_R, LIGHT_SPECULAR_G, LIGHT_SPECULAR_B);
            light_only.attenuation.xyz = vec3(LIGHT_K0, LIGHT_K1, LIGHT_K2);
            light_only.direction.w = LIGHT_COS_CUTOFF;
        }
    }
}
Light light_at(uint i) {
    if (LIGHT_COUNT == 1u) {
        return light_only;
    }
    return LIGHTS_UNIFORM ? lights_uniform[i] : lights_storage[i];
}
#elif defined(LAMPA_LIGHTS_AS_TEXELS)
// The pixel-shading pass reads its lights as RGBA32UI texels, GpuLight's 7 vec4s in order:
// Mesa 22.3's llvmpipe reads a uniform block in a fragment shader as a gather per component and
// lane, whatever the offset (about 20 instructions each, 40% of the eight-light fragment
// shader's samples), where a texel load is one 16-byte load per lane (bvh.glsl's bvh_nodes says
// why a storage texel buffer). The same buffer, so the lights' number is bound by
// maxTexelBufferElements, not by the uniform range.
layout(set = 0, binding = 3, rgba32ui) uniform readonly uimageBuffer light_texels;
const uint TEXELS_PER_LIGHT = 7u;
vec4 light_row(uint i, uint row) {
    return uintBitsToFloat(imageLoad(light_texels, int(TEXELS_PER_LIGHT * i + row)));
}
Light light_at(uint i) {
    Light light;
    light.position = light_row(i, 0u);
    light.direction = light_row(i, 1u);
    light.ambient = light_row(i, 2u);
    light.diffuse = light_row(i, 3u);
    light.specular = light_row(i, 4u);
    light.attenuation = light_row(i, 5u);
    light.kind = imageLoad(light_texels, int(TEXELS_PER_LIGHT * i + 6u));
    return light;
}
#else
layout(std430, set = 0, binding = 0) readonly buffer Lights { Light lights[]; };
Light light_at(uint i) { return lights[i]; }
#endif
#if defined(LAMPA_MATERIALS_AS_TEXELS)
// The traced kernels read a hit's material at a per-lane index inside the Trace loop, and pixel
// shading's fragment stage reads its draw's. Mesa 22.3's llvmpipe reads a storage buffer inside
// any branch or loop as a loop over the lanes with a bounds-checked branch per lane and
// component, and a uniform block there or in a fragment shader as a gather per lane and
// component, where a texel load is one 16-byte load per lane: so they read the material buffer
// as RGBA32UI texels, GpuMaterial's 10 vec4s in order (a storage texel buffer, as bvh.glsl's
// bvh_nodes).
layout(set = 0, binding = 1, rgba32ui) uniform readonly uimageBuffer material_texels;
const uint MATERIAL_TEXELS = 10u;
vec4 material_row(uint i, uint row) {
    return uintBitsToFloat(imageLoad(material_texels, int(MATERIAL_TEXELS * i + row)));
}
#ifdef LAMPA_MATERIAL_CONSTANTS
// The trace kernels' materials where a scene has at most 8 (the plan's material_specialisation):
// specialisation constants, and a hit's material a select among them (material_at below), where
// texels are ten loads per lane: a select of constants is a few instructions, and a field every
// material shares folds away. (Measured when each texel fetch was a function call; bvh.glsl's
// bvh_nodes.) MATERIAL_CONSTANTS = 0: read them as texels.
layout(constant_id = 25) const uint MATERIAL_CONSTANTS = 0u;
#include "material_constants.glsl"
#else
const uint MATERIAL_CONSTANTS = 0u;
Material material_constant(uint i) { Material m; return m; }
#endif
Material material_at(uint i) {
    if (MATERIAL_CONSTANTS > 0u) {
        return material_constant(i);
    }
    Material m;
    m.ambient = material_row(i, 0u);
    m.diffuse = material_row(i, 1u);
    m.specular = material_row(i, 2u);
    m.emission = material_row(i, 3u);
    m.back = imageLoad(material_texels, int(MATERIAL_TEXELS * i + 4u));
    m.reflectance = material_row(i, 5u);
    m.ior = material_row(i, 6u);
    m.kappa = material_row(i, 7u);
    m.transmittance = material_row(i, 8u);
    m.trace = imageLoad(material_texels, int(MATERIAL_TEXELS * i + 9u));
    return m;
}
#elif defined(LAMPA_RASTER_DRAW)
// The raster passes read a draw's materials at push-constant indices (uniform), from a uniform
// buffer where they all fit one (MATERIALS_UNIFORM), else from the same buffer bound as storage.
// llvmpipe (Mesa 22.3) reads a storage buffer in a fragment shader, or inside any branch, lane by
// lane whatever the index; a uniform block at a uniform offset is one load for all lanes.
// MATERIAL_CAPACITY (at least 1) sizes the block.
layout(constant_id = 12) const uint MATERIAL_CAPACITY = 1u;
layout(constant_id = 13) const bool MATERIALS_UNIFORM = true;
layout(std140, set = 0, binding = 1) uniform Materials { Material materials_uniform[MATERIAL_CAPACITY]; };
// The raster passes' set has bindings 0..2 only (src/passes/raster.rs): 2 is not a BVH there.
layout(std430, set = 0, binding = 2) readonly buffer MaterialsStorage { Material materials_storage[]; };
Material material_at(uint i) {
    return MATERIALS_UNIFORM ? materials_uniform[i] : materials_storage[i];
}
#else
layout(std430, set = 0, binding = 1) readonly buffer Materials { Material materials[]; };
Material material_at(uint i) { return materials[i]; }
#endif
#ifdef LAMPA_RASTER_DRAW
// The raster passes draw once per material (src/plan.rs's raster_draws) and push its index, and
// its back material's, after the frame: indices llvmpipe knows to be uniform, so a material in
// the uniform block is loaded once for all lanes.
layout(push_constant) uniform PushFrame { Frame frame; uint draw_material; uint draw_back_material; };
#elif defined(LAMPA_TRACE_PUSH)
// The trace kernels get the stride of their rows' order after the frame (trace.glsl's
// trace_group_at; src/passes/trace.rs's row_stride computes it once per dispatch), then the
// turns of trace_loop_check's loop (3, src/passes/trace.rs's LOOP_CHECK_TURNS: a value the
// compiler cannot fold), then the dispatch's lights where a frame's are shared out among several
// (trace.glsl's LIGHT_GROUPS), then for work taken from a counter (trace.glsl's
// TRACE_SHARED_WORK) the grid it is cut from (columns | rows << 16) and the dispatch's counter.
layout(push_constant) uniform PushFrame {
    Frame frame;
    uint trace_row_stride;
    uint trace_check_turns;
    uint trace_light_first;
    uint trace_light_end;
    uint trace_grid;
    uint trace_work_slot;
};
#else
layout(push_constant) uniform PushFrame { Frame frame; };
#endif

#endif
