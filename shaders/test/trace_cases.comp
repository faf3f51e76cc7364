#version 460
#extension GL_GOOGLE_include_directive : require
// trace.glsl over a brute-force scene (a few triangles and exact spheres in a storage buffer), so
// tests can hold the shader's Trace loop, Fresnel terms and spawning to the double-precision
// reference tracer (src/reference/trace.rs) without a BVH. The intersection tests are the
// reference's: watertight triangles (Woop, Benthin and Wald 2013), the careful sphere quadratic.
#include "bindings.glsl"

layout(local_size_x = 64) in;

struct TestPrimitive {
    vec4 p0;     // triangle: vertex 0; sphere: xyz centre, w radius
    vec4 p1;     // triangle: vertex 1
    vec4 p2;     // triangle: vertex 2
    vec4 n0;     // triangle: vertex normals (zero: the geometric normal)
    vec4 n1;
    vec4 n2;
    uvec4 info;  // x: 0 triangle, 1 sphere; y: material
};

struct TestRay {
    vec4 origin;  // xyz, camera-relative
    vec4 dir;     // xyz, unit
    vec4 second;  // xyz: TRACE_TEST_MODE 1's spawned direction, unit
};

layout(std430, set = 0, binding = 2) readonly buffer TestPrimitives { TestPrimitive primitives[]; };
layout(std430, set = 0, binding = 3) readonly buffer TestRays { TestRay rays[]; };
layout(std430, set = 0, binding = 4) writeonly buffer TestResults { vec4 results[]; };

// 0: results[i].xyz = the seed's Trace of ray i (trace.glsl's trace_items, one item).
// 1: re-intersection: the first hit of ray i, then a ray spawned there with offset_ray_origin
//    along `second`; results[i] = (first primitive or -1, second primitive or -1, second t,
//    dot(geometric normal, second)).
// 2: Fresnel: results[i].xyz = fresnel_exact3(origin.x, dir.xyz, second.xyz, origin.y > 0.5).
// 3: Fresnel: results[i].xyz = fresnel_schlick(fresnel_f0(dir.xyz, second.xyz), origin.x).
layout(constant_id = 30) const uint TRACE_TEST_MODE = 0u;

struct SurfaceHit {
    float t;
    vec3 position;
    vec3 geometric_normal;
    vec3 shading_normal;
    uint material;
    uint primitive;
};

bool hit_triangle(vec3 o, vec3 d, vec3 p0, vec3 p1, vec3 p2, float t_max, out float t,
                  out vec3 bary) {
    vec3 ad = abs(d);
    int kz = ad.x >= ad.y && ad.x >= ad.z ? 0 : (ad.y >= ad.z ? 1 : 2);
    int kx = (kz + 1) % 3;
    int ky = (kx + 1) % 3;
    if (d[kz] < 0.0) {
        int k = kx;
        kx = ky;
        ky = k;
    }
    float sx = d[kx] / d[kz];
    float sy = d[ky] / d[kz];
    float sz = 1.0 / d[kz];
    vec3 a = p0 - o;
    vec3 b = p1 - o;
    vec3 c = p2 - o;
    float ax = a[kx] - sx * a[kz], ay = a[ky] - sy * a[kz];
    float bx = b[kx] - sx * b[kz], by = b[ky] - sy * b[kz];
    float cx = c[kx] - sx * c[kz], cy = c[ky] - sy * c[kz];
    float u = cx * by - cy * bx;
    float v = ax * cy - ay * cx;
    float w = bx * ay - by * ax;
    if ((u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0)) {
        return false;
    }
    float det = u + v + w;
    if (det == 0.0) {
        return false;
    }
    float tt = (u * sz * a[kz] + v * sz * b[kz] + w * sz * c[kz]) / det;
    if (!(tt > 0.0 && tt < t_max)) {
        return false;
    }
    t = tt;
    bary = vec3(u, v, w) / det;
    return true;
}

bool hit_sphere(vec3 o, vec3 d, vec3 centre, float r, float t_max, out float t) {
    vec3 f = o - centre;
    float b = dot(f, d);
    vec3 perpendicular = f - b * d;
    float disc = r * r - dot(perpendicular, perpendicular);
    if (!(disc >= 0.0)) {
        return false;
    }
    float c = dot(f, f) - r * r;
    float root = sqrt(disc);
    float q = b >= 0.0 ? -(b + root) : -(b - root);
    float t0 = 0.0, t1 = 0.0;
    if (q != 0.0) {
        t0 = min(c / q, q);
        t1 = max(c / q, q);
    }
    if (t0 > 0.0 && t0 < t_max) {
        t = t0;
        return true;
    }
    if (t1 > 0.0 && t1 < t_max) {
        t = t1;
        return true;
    }
    return false;
}

bool hit_primitive(uint i, vec3 o, vec3 d, float t_max, out SurfaceHit hit) {
    TestPrimitive p = primitives[i];
    float t;
    if (p.info.x == 0u) {
        vec3 bary;
        if (!hit_triangle(o, d, p.p0.xyz, p.p1.xyz, p.p2.xyz, t_max, t, bary)) {
            return false;
        }
        vec3 g = safe_normalize(cross(p.p1.xyz - p.p0.xyz, p.p2.xyz - p.p0.xyz));
        vec3 s = safe_normalize(p.n0.xyz * bary.x + p.n1.xyz * bary.y + p.n2.xyz * bary.z);
        hit.geometric_normal = g;
        hit.shading_normal = s == vec3(0.0) ? g : s;
    } else {
        if (!hit_sphere(o, d, p.p0.xyz, p.p0.w, t_max, t)) {
            return false;
        }
        vec3 n = safe_normalize(o + d * t - p.p0.xyz);
        hit.geometric_normal = n;
        hit.shading_normal = n;
    }
    hit.t = t;
    hit.position = o + d * t;
    hit.material = p.info.y;
    hit.primitive = i;
    return true;
}

bool scene_closest(vec3 origin, vec3 dir, float t_max, out SurfaceHit hit) {
    bool found = false;
    float best = t_max;
    for (uint i = 0u; i < primitives.length(); ++i) {
        SurfaceHit h;
        if (hit_primitive(i, origin, dir, best, h)) {
            best = h.t;
            hit = h;
            found = true;
        }
    }
    return found;
}

bool scene_any(vec3 origin, vec3 dir, float t_max) {
    for (uint i = 0u; i < primitives.length(); ++i) {
        SurfaceHit h;
        if (hit_primitive(i, origin, dir, t_max, h)) {
            return true;
        }
    }
    return false;
}

// Its items are walked rays, so it runs the raytrace kernel's Trace loop.
#define TRACE_ITEMS_WALKED
#include "trace.glsl"

// Mode 0's one work item per invocation: its ray, unclipped.
bool trace_item_begin(inout uint k, out TraceItem item) {
    TestRay ray = rays[gl_GlobalInvocationID.x];
    item = trace_primary_item(ray.origin.xyz, ray.dir.xyz, 0.0, TRACE_INFINITY);
    return k == 0u;
}

void trace_item_end(uint k, vec3 colour) {
    results[gl_GlobalInvocationID.x] = vec4(colour, 0.0);
}

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= rays.length()) {
        return;
    }
    TestRay ray = rays[i];
    if (TRACE_TEST_MODE == 0u) {
        trace_items();
        return;
    }
    if (TRACE_TEST_MODE == 2u) {
        results[i] = vec4(fresnel_exact3(ray.origin.x, ray.dir.xyz, ray.second.xyz,
                                         ray.origin.y > 0.5), 0.0);
        return;
    }
    if (TRACE_TEST_MODE == 3u) {
        results[i] = vec4(fresnel_schlick(fresnel_f0(ray.dir.xyz, ray.second.xyz), ray.origin.x),
                          0.0);
        return;
    }
    SurfaceHit first;
    if (!scene_closest(ray.origin.xyz, ray.dir.xyz, TRACE_INFINITY, first)) {
        results[i] = vec4(-1.0, -1.0, 0.0, 0.0);
        return;
    }
    vec3 s = ray.second.xyz;
    vec3 o = offset_ray_origin(first.position, first.geometric_normal, s);
    SurfaceHit second;
    bool again = scene_closest(o, s, TRACE_INFINITY, second);
    results[i] = vec4(float(first.primitive), again ? float(second.primitive) : -1.0,
                      again ? second.t : 0.0, dot(first.geometric_normal, s));
}
