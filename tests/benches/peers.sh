#!/bin/sh
# lampa against its peers on issue 8's scenes (Whitted, bunny over a mirror floor), side by side
# in one run so a shared, noisy machine loads them alike; the bunny also Loop-subdivided to 58,784
# triangles: lampa (raytrace on lavapipe), Embree 3
# (16-ray packets on every core, on the f64 reference's own ray tree: tests/benches/embree.c)
# and POV-Ray 3.7. Prints each figure and the ratios. Usage, from the repository root:
#   sh tests/benches/peers.sh [frames] [rounds]
# lampa and Embree take turns, `rounds` times (5 unless given) per scene, lampa timing `frames`
# frames a turn: on this shared 2-core machine either one's rate moves by a third within minutes,
# so each round's ratio compares two runs seconds apart, and the median of the rounds' ratios is
# the figure, their range beside it.
# (LAMPA=path/to/lampa times another build of lampa, such as an older commit's, on the same rays.)
# Needs Debian's libembree-dev, povray and a C compiler; builds nothing that `cargo test` builds.
set -eu
frames=${1:-10}
rounds=${2:-5}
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
  # Round by round: Embree's median of its runs, then lampa's frames. Each line of $tmp/rounds:
  # Embree's median and best Mrays/s, lampa's median Mrays/s, its fastest frame's ms, its rays.
  : > "$tmp/rounds"
  for round in $(seq "$rounds"); do
    embree=$("$tmp/embree" "$tmp/$scene.rays")
    [ "$round" = 1 ] && echo "$embree"
    embree_mrays=$(echo "$embree" | sed 's/.*s, \([0-9.]*\) Mrays\/s.*/\1/')
    embree_best=$(echo "$embree" | sed 's/.*(best \([0-9.]*\)).*/\1/')
    lampa_json=$("$lampa" bench "$toml" --frames "$frames" --json)
    # Which Mesa: lavapipe's speed changes between releases, its device name does not.
    [ "$round" = 1 ] && echo "$lampa_json" | jq -r '"lampa on \(.device), \(.driver // "driver not reported")"'
    lampa_mrays=$(echo "$lampa_json" | jq '.passes[] | select(.name == "trace") | .rays_per_second / 1e6')
    # The fastest frame beside the median, against Embree's best run: the load lengthens some
    # frames and runs more than others.
    lampa_min_ms=$(echo "$lampa_json" | jq '[.per_frame[].passes[] | select(.name == "trace") | .gpu_ms] | min')
    lampa_rays=$(echo "$lampa_json" | jq '.rays.primary + .rays.secondary + .rays.shadow')
    echo "$embree_mrays $embree_best $lampa_mrays $lampa_min_ms $lampa_rays" >> "$tmp/rounds"
  done
  awk -v s="$scene" '{
      e[NR] = $1; eb[NR] = $2; l[NR] = $3; r[NR] = $3 / $1
      fast = $5 / $4 / 1e3; if (NR == 1 || fast > lf) lf = fast; if (NR == 1 || $2 > ebest) ebest = $2
      printf "%s: round %d: lampa trace pass %.2f Mrays/s, Embree %.2f Mrays/s: lampa/Embree %.3f\n", s, NR, $3, $1, $3 / $1 }
    function median(a, n,   i, j, t) {
      for (i = 2; i <= n; i++) for (j = i; j > 1 && a[j - 1] > a[j]; j--) { t = a[j]; a[j] = a[j - 1]; a[j - 1] = t }
      return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2 }
    END {
      n = NR; me = median(e, n); ml = median(l, n); mr = median(r, n)
      printf "%s: %d rounds: lampa/Embree median %.3f (range %.3f to %.3f); medians lampa %.2f, Embree %.2f Mrays/s\n", s, n, mr, r[1], r[n], ml, me
      printf "%s: fastest: lampa %.2f Mrays/s, Embree best %.2f Mrays/s: lampa/Embree %.3f\n", s, lf, ebest, lf / ebest }' "$tmp/rounds"
  # Whole processes, best of three (the first of lampa's may compile shaders: Mesa's disk cache).
  lampa_s=9999; pov_s=9999
  for i in 1 2 3; do
    t0=$(now); "$lampa" render "$toml" -o "$tmp/$scene-lampa.png" >/dev/null; t1=$(now)
    lampa_s=$(echo "$t1 - $t0 $lampa_s" | awk '{ d = $1 - $3; print (d < $4 ? d : $4) }')
    t0=$(now); povray +W640 +H480 -A -D -V +L"$lib" +Itests/benches/$pov.pov +O"$tmp/$scene-pov.png" 2>/dev/null; t1=$(now)
    pov_s=$(echo "$t1 - $t0 $pov_s" | awk '{ d = $1 - $3; print (d < $4 ? d : $4) }')
  done
  awk -v s="$scene" -v ls="$lampa_s" -v ps="$pov_s" 'BEGIN {
    printf "%s: whole process lampa %.2f s, POV-Ray %.2f s: lampa/POV-Ray %.2f\n", s, ls, ps, ls / ps }'
done
