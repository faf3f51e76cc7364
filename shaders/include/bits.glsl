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

#endif
