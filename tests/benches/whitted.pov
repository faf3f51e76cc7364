// assets/scenes/whitted.toml for POV-Ray 3.7, the comparison of the tracer's numbers:
//   povray +W640 +H480 -A -D +Itests/benches/whitted.pov +O/tmp/whitted-pov.png
// POV-Ray is left-handed: z is negated, so the image matches lampa's. Depth 6 and shadows from
// the one point light, one ray per pixel, as lampa's scene.
global_settings { max_trace_level 7 assumed_gamma 1.0 ambient_light rgb <1, 1, 1> }
background { rgb <0.3, 0.5, 0.8> }
camera {
  perspective
  location <0, 2, -7>
  look_at <0, 0.8, 0>
  right x * 640 / 480
  // fov_y 45 at 4:3: a horizontal angle of 2 atan(tan(22.5 deg) * 4 / 3)
  angle 57.82
}
light_source { <4, 6, -5> rgb <1, 1, 1> }
#declare Mirror = finish { ambient 0 diffuse 0.05 specular 0.8 roughness 0.005 reflection { 0.8 } }
sphere { <-1.6, 0.8, 0>, 0.8 texture { pigment { rgb <1, 1, 1> } finish { Mirror } } }
sphere { <0, 0.8, -1.0>, 0.8
  texture { pigment { rgbf <1, 1, 1, 1> } finish { ambient 0 diffuse 0 specular 0.8 roughness 0.003 reflection { 0.04, 1 fresnel on } conserve_energy } }
  interior { ior 1.5 } }
sphere { <1.6, 0.8, 0>, 0.8 texture { pigment { rgb <0.7, 0.1, 0.1> } finish { ambient 0.2 diffuse 1 specular 0.5 roughness 0.02 } } }
sphere { <0, 1.2, 1.8>, 1.2 texture { pigment { rgb <1, 1, 1> } finish { Mirror } } }
box { <-10, -0.001, -10>, <10, 0, 10> texture { pigment { rgb <0.6, 0.6, 0.55> } finish { ambient 0.5 diffuse 1 } } }
