#!/bin/sh
# lampa against its peers on issue 8's scenes (Whitted, bunny over a mirror floor), side by side
# in one run so a shared, noisy machine loads them alike; the bunny also Loop-subdivided to 58,784
# triangles: lampa (raytrace on lavapipe), Embree 3
# (16-ray packets on every core, on the f64 reference's own ray tree: tests/benches/embree.c)
# and POV-Ray 3.7. Prints each figure and the ratios. Usage, from the repository root:
#   sh tests/benches/peers.sh [frames]
# (LAMPA=path/to/lampa times another build of lampa, such as an older commit's, on the same rays.)
# Needs Debian's libembree-dev, povray and a C compiler; builds nothing that `cargo test` builds.
set -eu
frames=${1:-10}
lampa=${LAMPA:-./target/release/lampa}
tmp=${TMPDIR:-/tmp}/lampa-peers
mkdir -p "$tmp"
cargo build --release --quiet --bin lampa
cc -O2 -o "$tmp/embree" tests/benches/embree.c -lembree3 -lpthread -lm
# A mesh2 for bunny.pov from an OBJ (z negated, as the .pov files do): mesh_inc OBJ DIR writes
# DIR/bunny-mesh.inc.
mesh_inc() {
  mkdir -p "$2"
  awk 'BEGIN { nv = 0; nf = 0 }
  $1 == "v" { v[nv++] = sprintf("<%s, %s, %s>", $2, $3, -$4) }
  $1 == "f" { split($2, a, "/"); split($3, b, "/"); split($4, c, "/")
              f[nf++] = sprintf("<%d, %d, %d>", a[1] - 1, b[1] - 1, c[1] - 1) }
  END { print "#declare Bunny = mesh2 {"; print "  vertex_vectors { " nv;
        for (i = 0; i < nv; i++) print "    " v[i]; print "  }"
        print "  face_indices { " nf; for (i = 0; i < nf; i++) print "    " f[i]; print "  }"
        print "}" }' "$1" > "$2/bunny-mesh.inc"
}
mesh_inc assets/models/bunny.obj "$tmp"
# The 70k-class scanned mesh of issue 8: the bunny Loop-subdivided twice (58,784 triangles),
# generated here rather than shipped, in bunny.toml's scene.
cargo bench --quiet --bench subdivide -- assets/models/bunny.obj 2 "$tmp/bunny-59k.obj" | sed 's/^/subdivide: /'
sed "s#\"../models/bunny.obj\"#\"$tmp/bunny-59k.obj\"#" assets/scenes/bunny.toml > "$tmp/bunny59k.toml"
mesh_inc "$tmp/bunny-59k.obj" "$tmp/59k"

now() { date +%s.%N; }
for scene in whitted bunny bunny59k; do
  case $scene in
    bunny59k) toml=$tmp/bunny59k.toml; pov=bunny; lib=$tmp/59k ;;
    *) toml=assets/scenes/$scene.toml; pov=$scene; lib=$tmp ;;
  esac
  cargo bench --quiet --bench raytree -- "$toml" "$tmp/$scene.rays" | sed 's/^/raytree: /'
  embree=$("$tmp/embree" "$tmp/$scene.rays")
  echo "$embree"
  embree_mrays=$(echo "$embree" | sed 's/.*s, \([0-9.]*\) Mrays\/s.*/\1/')
  lampa_json=$("$lampa" bench "$toml" --frames "$frames" --json)
  # Which Mesa: lavapipe's speed changes between releases, its device name does not.
  echo "$lampa_json" | jq -r '"lampa on \(.device), \(.driver // "driver not reported")"'
  lampa_mrays=$(echo "$lampa_json" | jq '.passes[] | select(.name == "trace") | .rays_per_second / 1e6')
  lampa_trace_ms=$(echo "$lampa_json" | jq '.passes[] | select(.name == "trace") | .gpu_ms.median')
  # The fastest frame beside the median, against Embree's best run: on a shared machine the
  # load lengthens some frames and runs more than others, and the two runs last differently long
  # (Embree's about 20 ms), so the medians alone can compare unlike hours.
  lampa_min_ms=$(echo "$lampa_json" | jq '[.per_frame[].passes[] | select(.name == "trace") | .gpu_ms] | min')
  lampa_rays=$(echo "$lampa_json" | jq '.rays.primary + .rays.secondary + .rays.shadow')
  embree_best=$(echo "$embree" | sed 's/.*(best \([0-9.]*\)).*/\1/')
  # Whole processes, best of three (the first of lampa's may compile shaders: Mesa's disk cache).
  lampa_s=9999; pov_s=9999
  for i in 1 2 3; do
    t0=$(now); "$lampa" render "$toml" -o "$tmp/$scene-lampa.png" >/dev/null; t1=$(now)
    lampa_s=$(echo "$t1 - $t0 $lampa_s" | awk '{ d = $1 - $3; print (d < $4 ? d : $4) }')
    t0=$(now); povray +W640 +H480 -A -D -V +L"$lib" +Itests/benches/$pov.pov +O"$tmp/$scene-pov.png" 2>/dev/null; t1=$(now)
    pov_s=$(echo "$t1 - $t0 $pov_s" | awk '{ d = $1 - $3; print (d < $4 ? d : $4) }')
  done
  awk -v s="$scene" -v lm="$lampa_mrays" -v em="$embree_mrays" -v lt="$lampa_trace_ms" \
      -v ln="$lampa_min_ms" -v lr="$lampa_rays" -v eb="$embree_best" \
      -v ls="$lampa_s" -v ps="$pov_s" 'BEGIN {
    printf "%s: lampa trace pass %.2f Mrays/s (%.0f ms/frame), Embree %.2f Mrays/s: lampa/Embree %.3f\n", s, lm, lt, em, lm / em
    printf "%s: fastest: lampa %.2f Mrays/s (%.1f ms), Embree best %.2f Mrays/s: lampa/Embree %.3f\n", s, lr / ln / 1e3, ln, eb, lr / ln / 1e3 / eb
    printf "%s: whole process lampa %.2f s, POV-Ray %.2f s: lampa/POV-Ray %.2f\n", s, ls, ps, ls / ps }'
done
