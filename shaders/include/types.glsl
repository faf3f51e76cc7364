// GPU-visible structs, std430. Mirrored field for field by src/gpu/types.rs, whose tests check
// every offset: change both together. Only vec4-sized members, so no std430 packing surprises.
#ifndef LAMPA_TYPES_GLSL
#define LAMPA_TYPES_GLSL

#define LIGHT_DIRECTIONAL 0u
#define LIGHT_POINT 1u
#define LIGHT_SPOT 2u

// Material.trace.x: which traced terms a material has (SPEC 2's ray-traced keys).
#define MATERIAL_MIRROR 1u       // `reflectance` given: kr is that constant
#define MATERIAL_FRESNEL 2u      // `ior` or `kappa` given (and no `reflectance`): kr = F(theta)
#define MATERIAL_TRANSPARENT 4u  // refracts with kt = (1 - kr) * transmittance
#define MATERIAL_EXACT 8u        // fresnel = "exact" (the Fresnel equations), else Schlick

struct Light {
    vec4 position;     // xyz: position relative to the camera eye (point, spot); w: unused
    vec4 direction;    // xyz: unit, the way the light travels / points; w: cos(cutoff)
    vec4 ambient;      // xyz; w: spot exponent
    vec4 diffuse;      // xyz; w: unused
    vec4 specular;     // xyz; w: unused
    vec4 attenuation;  // xyz: k0 k1 k2; w: unused
    uvec4 kind;        // x: LIGHT_*; yzw: unused
};

struct Material {
    vec4 ambient;      // xyz: ka
    vec4 diffuse;      // xyz: kd
    vec4 specular;     // xyz: ks; w: shininess
    vec4 emission;     // xyz: ke
    uvec4 back;        // x: index of the back material (itself when it has none)
    // The ray-traced terms (no effect in raster mode); see src/reference/trace.rs.
    vec4 reflectance;  // xyz: constant kr (MATERIAL_MIRROR)
    vec4 ior;          // xyz: refractive index n per channel (1 where not given)
    vec4 kappa;        // xyz: extinction coefficient per channel (0 where not given)
    vec4 transmittance;// xyz
    uvec4 trace;       // x: MATERIAL_* flags
};

// Per-frame values that are neither lights nor materials; a push-constant block.
struct Frame {
    mat4 view_proj;        // camera-relative world -> clip, reversed Z
    vec4 view_back;        // xyz: the camera's backward axis (OpenGL's infinite viewer)
    vec4 global_ambient;   // xyz: GL_LIGHT_MODEL_AMBIENT
};

#endif
