// Fresnel reflectance, Schlick's approximation and the exact Fresnel equations, in single
// precision. Its double-precision twin is src/reference/fresnel.rs; tests hold the two to each
// other, so change both together.
//
// Complex numbers are vec2 (re, im). The relative index `eta` is n2 / n1: the medium the ray
// enters over the one it leaves (a ray leaving a transparent object has 1 / (n + i kappa)).
#ifndef LAMPA_FRESNEL_GLSL
#define LAMPA_FRESNEL_GLSL

vec2 c_mul(vec2 a, vec2 b) {
    return vec2(a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x);
}

// a / b; 0 where b is 0, which only happens as 0 / 0 in fresnel_exact (eta = 1 at grazing
// incidence, where no interface reflects anything).
vec2 c_div(vec2 a, vec2 b) {
    float d = dot(b, b);
    return d > 0.0 ? vec2(a.x * b.x + a.y * b.y, a.y * b.x - a.x * b.y) / d : vec2(0.0);
}

// The principal square root, without the cancellation of sqrt((|z| - re) / 2) for re > 0.
vec2 c_sqrt(vec2 z) {
    float r = length(z);
    if (r == 0.0) {
        return vec2(0.0);
    }
    float s = sqrt(0.5 * (r + abs(z.x)));
    return z.x >= 0.0 ? vec2(s, z.y / (2.0 * s))
                      : vec2(abs(z.y) / (2.0 * s), z.y < 0.0 ? -s : s);
}

// Reflectance at normal incidence of an interface with complex relative index n + i kappa:
// ((n - 1)^2 + kappa^2) / ((n + 1)^2 + kappa^2). The same for 1 / (n + i kappa).
vec3 fresnel_f0(vec3 n, vec3 kappa) {
    vec3 k2 = kappa * kappa;
    return ((n - 1.0) * (n - 1.0) + k2) / ((n + 1.0) * (n + 1.0) + k2);
}

// Schlick: F0 + (1 - F0)(1 - cos)^5, cos clamped to [0, 1]; 0 where F0 is 0 (n = 1, kappa = 0:
// no interface, so nothing reflects, as the exact equations give, and ior = 1 is invisible).
vec3 fresnel_schlick(vec3 f0, float cos_theta) {
    float m = 1.0 - clamp(cos_theta, 0.0, 1.0);
    float m2 = m * m;
    return mix(f0 + (1.0 - f0) * (m2 * m2 * m), vec3(0.0), equal(f0, vec3(0.0)));
}

// The Fresnel equations for unpolarised light meeting an interface of complex relative index eta
// at cos_i (clamped to [0, 1]): conductors (kappa > 0) and dielectrics (kappa = 0) alike; a real
// eta < 1 past the critical angle gives a purely imaginary cos_t, hence |r| = 1 (total internal
// reflection).
float fresnel_exact(float cos_i, vec2 eta) {
    cos_i = clamp(cos_i, 0.0, 1.0);
    // cos_t^2 = 1 - (1 - cos_i^2) / eta^2, as ((eta - 1)(eta + 1) + cos_i^2) / eta^2: near eta = 1
    // and grazing incidence the first form rounds 1 - cos_i^2 to 1 in f32 and reflects everything.
    vec2 eta2 = c_mul(eta, eta);
    vec2 cos2_t = c_div(c_mul(eta - vec2(1.0, 0.0), eta + vec2(1.0, 0.0)) + vec2(cos_i * cos_i, 0.0),
                        eta2);
    vec2 cos_t = c_sqrt(cos2_t);
    vec2 eta_cos_i = eta * cos_i;
    vec2 eta_cos_t = c_mul(eta, cos_t);
    vec2 r_parallel = c_div(eta_cos_i - cos_t, eta_cos_i + cos_t);
    vec2 r_perpendicular = c_div(vec2(cos_i, 0.0) - eta_cos_t, vec2(cos_i, 0.0) + eta_cos_t);
    return min(0.5 * (dot(r_parallel, r_parallel) + dot(r_perpendicular, r_perpendicular)), 1.0);
}

// fresnel_exact per channel, each channel with its own n + i kappa (or its inverse when leaving).
vec3 fresnel_exact3(float cos_i, vec3 n, vec3 kappa, bool inverse) {
    vec3 f;
    for (int c = 0; c < 3; ++c) {
        vec2 eta = vec2(n[c], kappa[c]);
        f[c] = fresnel_exact(cos_i, inverse ? c_div(vec2(1.0, 0.0), eta) : eta);
    }
    return f;
}

#endif
