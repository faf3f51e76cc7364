// Bit tricks for llvmpipe, shared by bvh.glsl and trace.glsl.
#ifndef LAMPA_BITS_GLSL
#define LAMPA_BITS_GLSL

// findMSB(x) for 0 < x < 2^24, from the exponent of x's float, which is exact: LLVM 15 has no
// vector leading-zero count on AVX2 and builds llvmpipe's findMSB from byte shuffles. The BVH
// walk's two calls (a leaf's next primitive, a node's nearest child) this way: the bunny kernel's
// instructions 2.8% fewer (callgrind, the README's traversal notes).
uint msb24(uint x) {
    return (floatBitsToUint(float(int(x))) >> 23u) - 127u;
}

// bitCount(x) for x < 256: the byte's eight bits spread one to a nibble (copies of x at bits 0,
// 9, 18 and 27, shifted down 3 and masked), then the nibbles summed into the top one by a
// multiply. Exact for every byte (a unit test in src/bvh/traverse.rs holds it to count_ones).
// LLVM 15 builds a vector bitCount on AVX2 from byte shuffles and sums of absolute differences:
// the walk's one call (a node's nearest child's index among the inner children) this way, the
// bunny kernel's instructions 1.1% fewer and the 58,784-triangle bunny's 1.2% (jit-instructions.sh,
// the README's tracer notes), images byte-identical.
uint bit_count8(uint x) {
    return ((((x * 0x08040201u) >> 3u) & 0x11111111u) * 0x11111111u) >> 28u;
}

#endif
