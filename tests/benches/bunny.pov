// assets/scenes/bunny.toml for POV-Ray 3.7, the comparison of the tracer's numbers. The bunny's
// mesh2 is generated from assets/models/bunny.obj by tests/benches/peers.sh (bunny-mesh.inc,
// with z negated), then:
//   povray +W640 +H480 -A -D +L/tmp/lampa-peers +Itests/benches/bunny.pov +O/tmp/bunny-pov.png
// POV-Ray is left-handed: z is negated, so the image matches lampa's. Depth 4 (max_trace_level
// 5: the primary ray and four bounces) and shadows from the one point light, one ray per pixel.
// The mesh is flat-shaded (mesh2 without normal_vectors); lampa smooths its normals, which
// costs the tracer nothing in traversal.
global_settings { max_trace_level 5 assumed_gamma 1.0 ambient_light rgb <1, 1, 1> }
background { rgb <0.25, 0.3, 0.4> }
camera {
  perspective
  location <0, 7, -16>
  look_at <0, 3.5, 0>
  right x * 640 / 480
  // fov_y 45 at 4:3: a horizontal angle of 2 atan(tan(22.5 deg) * 4 / 3)
  angle 57.82
}
light_source { <8, 14, -10> rgb <1, 0.95, 0.9> }
#include "bunny-mesh.inc"
object { Bunny
  texture { pigment { rgb <0.75, 0.7, 0.62> } finish { ambient 0.03 diffuse 1 specular 0.3 roughness 0.033 } } }
box { <-15, -0.001, -15>, <15, 0, 15>
  texture { pigment { rgb <0.1, 0.1, 0.12> } finish { ambient 0.002 diffuse 1 reflection { 0.7 } } } }
