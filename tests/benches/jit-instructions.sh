#!/bin/sh
# The instructions lavapipe's JIT code executes for a `lampa bench` of a scene, counted by
# callgrind: the same to the instruction from run to run, where this 2-core machine's timings
# wander by 2x within minutes. A shader change that keeps the traversal's work (the same nodes
# and primitives) shows its cost here at once; one that trades instructions for latency
# (divisions, cache misses) needs the timings too. Usage, from the repository root:
#   sh tests/benches/jit-instructions.sh SCENE [lampa bench arguments]
# (LAMPA=path/to/lampa counts another build.) Prints the total and the four largest functions:
# the kernel first (hybrid mode: the raster pass's shaders next), then smaller JIT code. Builds
# before the storage texel buffers (README's tracer notes) list the node and primitive
# texel-fetch functions next, which llvmpipe called for every fetch, and whose counts were the
# traversal's work.
# Needs Debian's valgrind. About 40 s for the bunny.
set -eu
scene=$1
shift
lampa=${LAMPA:-./target/release/lampa}
out=${TMPDIR:-/tmp}/lampa-callgrind.$$
# The timed frames only: bench's second run, which counts the rays, compiles a kernel of its own
# (builds older than --no-rays count in the timed frames and have no second run).
no_rays=
if "$lampa" bench --help 2> /dev/null | grep -q -- --no-rays; then
    no_rays=--no-rays
fi
# hugetlb=0: lampa otherwise starts itself again (src/cli/heap.rs), which valgrind refuses.
GLIBC_TUNABLES=glibc.malloc.hugetlb=0 valgrind --tool=callgrind --callgrind-out-file="$out" \
    "$lampa" bench "$scene" --frames 3 --no-encode $no_rays --json "$@" > /dev/null 2>&1
# JIT code has no symbols: its functions are the ones in no file ("???:0x... [???]").
callgrind_annotate "$out" 2> /dev/null | awk '/\[\?\?\?\]$/ {
        gsub(",", "", $1); total += $1; if (n < 4) { top = top " " $1; n++ } }
    END { printf "JIT instructions: %.0f (largest functions:%s)\n", total, top }'
rm -f "$out"
