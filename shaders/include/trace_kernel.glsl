// The raytrace kernel (shaders/trace/trace.comp for a tree, trace_list.comp for a list), included
// after #version and the include extension.
#ifndef LAMPA_TRACE_KERNEL_GLSL
#define LAMPA_TRACE_KERNEL_GLSL
#extension GL_EXT_control_flow_attributes : require
// raytrace mode: the primary rays from the camera through each pixel's samples, the seed's Trace
// (trace.glsl's trace_items, each sample an item, TRACE_ITEMS_PER_LANE pixels per invocation) over
// the BVH (bvh.glsl), the samples' mean written to the colour target. Rays are counted per level
// of the ray tree (trace.glsl's trace_level_rays, bench's `rays`).

#define TRACE_COUNT_RAYS
// Every item's first ray is walked from the camera (trace.glsl's trace_items says what it changes).
#define TRACE_ITEMS_WALKED
// Samples per pixel (output.samples): this many of TraceCamera's offsets are averaged, each
// sample an item (trace.glsl's counts).
layout(constant_id = 41) const uint SAMPLES = 1u;
#define TRACE_LANE_ITEMS (TRACE_ITEMS_PER_LANE * SAMPLES)

// Every invocation reads the same light: from a uniform buffer where they fit (bindings.glsl).
#define LAMPA_LIGHTS_IN_EITHER_BUFFER
#define LAMPA_MATERIALS_AS_TEXELS
#define LAMPA_MATERIAL_CONSTANTS
// The frame, trace_row_stride and trace_check_turns as push constants (bindings.glsl).
#define LAMPA_TRACE_PUSH
#include "bvh.glsl"
#include "trace.glsl"

// 64 x 1 rather than 8 x 8 (trace.glsl's trace_item_pixel makes each invocation's pixel from its
// index alone): a pipeline that requires full subgroups needs its x size a multiple of the
// device's largest subgroup (VUID-VkPipelineShaderStageCreateInfo-flags-02759).
layout(local_size_x = TRACE_GROUP_SIZE) in;

// Primary rays as src/reference/render.rs's CameraBasis::ray: through pixel coordinates
// (px, py), top-left (0, 0), dir = forward + right * sx + up * sy with
// sx = (2 px / w - 1) tan(fov_y / 2) w / h and sy = (1 - 2 py / h) tan(fov_y / 2).
// A uniform block: the camera is read inside the bounds check, where llvmpipe (Mesa 22.3) would
// read a storage buffer lane by lane (bindings.glsl), and a uniform block at a constant offset is
// one load for all lanes. A 640x480 kernel that only wrote each ray's direction took 20 ms with
// the camera in a storage buffer, 3 ms with it in a uniform block.
layout(std140, set = 0, binding = 5) uniform TraceCamera {
    vec4 camera_forward;     // xyz: unit
    vec4 camera_right;       // xyz: unit right * tan(fov_y / 2) * w / h
    vec4 camera_up;          // xyz: unit up * tan(fov_y / 2)
    vec4 camera_size;        // xy: width, height; zw: near, far (distances along forward)
    vec4 sample_offsets[8];  // xy: sub-pixel offsets from the pixel centre
};

// The plan's colour target (plan.rs's colour_target): RGBA32F for float frames, RGBA8 UNORM for
// an 8-bit output (PNG, GIF), a quarter of the bytes to store and read back, and one store per
// pixel rather than one per channel (llvmpipe, Mesa 22.3, stores an image texel as a loop over the
// lanes per 32-bit word: 11% of a Whitted frame's samples, most of them write misses, with the
// float target). Declared without a format (shaderStorageImageWriteWithoutFormat), so that one
// kernel writes either; llvmpipe compiles the store for the bound view's format.
#ifdef LAMPA_TRACE_FLOAT_TARGET
// A kernel whose lights are shared out among dispatches (trace_grouped.comp) adds to the float
// target, so it reads it too, which needs the format (lavapipe has no
// shaderStorageImageReadWithoutFormat). It reads through a second, read-only binding of the same
// image, colour_before (see there).
layout(set = 0, binding = 7, rgba32f) writeonly uniform image2D colour_target;
#include "colour_before.glsl"
#else
layout(set = 0, binding = 7) writeonly uniform image2D colour_target;
#endif

// What the target stores (plan.rs's trace_target_encoding): 0 floats, the colour as traced; 1
// 8-bit linear, which the UNORM store clamps and rounds as capture.rs's encoder does; 2 8-bit sRGB,
// encoded here first, as no storage image takes an _SRGB format.
layout(constant_id = 27) const uint TARGET_ENCODING = 0u;

// A pixel's colour as the target stores it. For 8 bits, clamped to [0, 1] with NaN as 0 (as
// capture.rs's encoder does), and for sRGB passed through the piecewise sRGB curve (IEC
// 61966-2-1, capture.rs's srgb_oetf) in f32; the UNORM store then rounds x * 255. Within one
// step of the f64 encoder on every channel (tests/it/colour_target.rs).
vec4 trace_target_texel(vec3 c) {
    if (TARGET_ENCODING == 0u) {
        return vec4(c, 1.0);
    }
    vec3 x = mix(vec3(0.0), min(c, vec3(1.0)), greaterThan(c, vec3(0.0)));
    if (TARGET_ENCODING == 2u) {
        vec3 curve = 1.055 * pow(x, vec3(1.0 / 2.4)) - 0.055;
        x = mix(curve, 12.92 * x, lessThanEqual(x, vec3(0.0031308)));
    }
    return vec4(x, 1.0);
}

// The samples of the pixel being traced, summed (its items are its samples in turn).
vec3 sample_sum = vec3(0.0);

// Item k is sample k % SAMPLES of the invocation's pixel k / SAMPLES (trace_item_pixel); a pixel
// past the image's edge is skipped whole (trace_item_inside).
bool trace_item_begin(inout uint k, out TraceItem item) {
    vec2 size = camera_size.xy;
    k = trace_item_inside(k, SAMPLES, TRACE_LANE_ITEMS, uvec2(size));
    uvec2 pixel = trace_item_pixel(k / SAMPLES);
    // The sample's offset by a compare and select per sample: k differs between lanes, and a
    // uniform block read at a per-lane index crashed lavapipe 22.3 (the README's tracer notes).
    vec2 offset = sample_offsets[0].xy;
    [[unroll]] for (uint s = 1u; s < SAMPLES; ++s) {
        offset = s == k % SAMPLES ? sample_offsets[s].xy : offset;
    }
    vec2 p = vec2(pixel) + 0.5 + offset;
    float sx = 2.0 * p.x / size.x - 1.0;
    float sy = 1.0 - 2.0 * p.y / size.y;
    vec3 dir = camera_forward.xyz + camera_right.xyz * sx + camera_up.xyz * sy;
    float len = length(dir);
    dir = len > 0.0 ? dir / len : camera_forward.xyz;
    // Clipped to near <= depth <= far along the forward axis, as the raster pass's clip
    // volume: t from near / cos to far / cos (the reference's primary rays too).
    float cos_inverse = 1.0 / dot(dir, camera_forward.xyz);
    item = trace_primary_item(vec3(0.0), dir, camera_size.z * cos_inverse,
                              camera_size.w * cos_inverse);
    return k < TRACE_LANE_ITEMS;
}

// A pixel's colour into the target: inside the image.
void trace_store(uvec2 at, vec3 colour) {
    ivec2 pixel = ivec2(at);
#ifdef LAMPA_TRACE_FLOAT_TARGET
    vec4 before = trace_first_group() ? vec4(0.0) : imageLoad(colour_before, pixel);
    imageStore(colour_target, pixel, vec4(before.xyz + colour, 1.0));
#else
    imageStore(colour_target, pixel, trace_target_texel(colour));
#endif
}

// A pixel's last sample done: its mean stored now or kept (trace.glsl's TRACE_STORE_PER_ITEM).
void trace_item_end(uint k, vec3 colour) {
    sample_sum += colour;
    if (k % SAMPLES == SAMPLES - 1u) {
        vec3 mean = sample_sum / float(SAMPLES);
        if (TRACE_STORE_PER_ITEM) {
            trace_store(trace_item_pixel(k / SAMPLES), mean);
        } else {
            trace_keep(k / SAMPLES, mean);
        }
        sample_sum = vec3(0.0);
    }
}

void main() {
    bvh_load_list();
    lights_load();
    // One turn per unit of work (trace.glsl's trace_next_work): the dispatch's own workgroup, or
    // units from the frame's counter until none is left. The rays are counted per unit: a lane's
    // counts stay within the bounds trace_lane_packed takes, whatever its units.
    for (bool first = true; trace_next_work(first); first = false) {
#ifdef TRACE_COUNT_RAYS
        trace_count_begin();
#endif
        trace_items();
        [[unroll]] for (uint q = 0u; q < TRACE_KEPT_ITEMS; ++q) {
            uvec2 pixel = trace_item_pixel(q);
            if (pixel.x < uint(camera_size.x) && pixel.y < uint(camera_size.y)) {
                trace_store(pixel, trace_kept[q]);
            }
        }
#ifdef TRACE_COUNT_RAYS
        trace_count_end();
#endif
    }
#ifdef TRACE_COUNT_RAYS
    trace_loop_check();
#endif
}

#endif
