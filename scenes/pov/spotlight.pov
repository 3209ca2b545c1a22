// spotlight.pov -- a spotlight cone in haze (radius, falloff, tightness), a faded point light,
// and a cylinder, a cone and a torus on the floor.
#version 3.7;
global_settings { assumed_gamma 1.0 }
camera { location <0, 2.8, -8> look_at <0, 1.2, 0> angle 50 }
background { rgb 0 }
light_source {
  <0, 5.5, 0> color rgb 2.5
  spotlight point_at <0.4, 0, 0.3> radius 16 falloff 26 tightness 4
}
light_source { <-3, 1.5, -3> color rgb <0.5, 0.45, 0.4> fade_distance 2 fade_power 2 media_interaction off }
plane { y, 0 pigment { rgb 0.75 } }
cylinder { <-1.6, 0, 0.4>, <-1.6, 1.4, 0.4>, 0.35 pigment { rgb <0.8, 0.4, 0.3> } }
cone { <1.5, 0, 0.2>, 0.5, <1.5, 1.3, 0.2>, 0.05 pigment { rgb <0.3, 0.7, 0.4> } }
torus { 0.45, 0.15 rotate x * 20 translate <0.3, 0.5, -0.8> pigment { rgb <0.85, 0.8, 0.3> } }
box {
  <-4, 0.01, -3.5>, <4, 6, 3.5>
  pigment { rgbt 1 }
  hollow
  interior { media { scattering { 1, rgb 0.06 } } }
}
