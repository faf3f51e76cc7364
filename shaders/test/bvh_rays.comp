#version 460
#extension GL_GOOGLE_include_directive : require
// Runs bvh.glsl's queries on a buffer of rays, so tests can hold the GPU traversal to the CPU
// (src/bvh/traverse.rs and a brute-force loop): same rays, same hits.
#define BVH_COUNT_WORK
#include "bvh.glsl"

layout(local_size_x = 64) in;

struct Ray {
    vec4 origin;     // xyz: camera-relative; w: t_max
    vec4 dir;        // xyz: unit
};

struct Result {
    vec4 hit;        // x: t; y: primitive bits (0xffffffff: miss); z: material bits; w: scene_any bits
    vec4 position;   // xyz; w: node visits of the closest-hit query (bits)
    vec4 geometric;  // xyz
    vec4 shading;    // xyz
};

layout(std430, set = 0, binding = 0) readonly buffer BvhTestRays { Ray rays[]; };
layout(std430, set = 0, binding = 1) writeonly buffer BvhTestResults { Result results[]; };

void main() {
    bvh_load_list();
    uint i = gl_GlobalInvocationID.x;
    if (i >= rays.length()) {
        return;
    }
    Ray ray = rays[i];
    SurfaceHit hit;
    bool found = scene_closest(ray.origin.xyz, ray.dir.xyz, ray.origin.w, hit);
    uint nodes = bvh_work_nodes;
    bool any_hit = scene_any(ray.origin.xyz, ray.dir.xyz, ray.origin.w);
    Result r;
    r.hit = vec4(hit.t, uintBitsToFloat(found ? hit.primitive : 0xffffffffu),
                 uintBitsToFloat(hit.material), uintBitsToFloat(any_hit ? 1u : 0u));
    r.position = vec4(hit.position, uintBitsToFloat(nodes));
    r.geometric = vec4(hit.geometric_normal, 0.0);
    r.shading = vec4(hit.shading_normal, 0.0);
    results[i] = r;
}
