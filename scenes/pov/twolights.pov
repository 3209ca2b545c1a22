// twolights.pov -- a foggy room lit by two coloured point lights; an opaque sphere and a post in
// the fog cast shadow shafts through it and shadows on the floor.
#version 3.7;
global_settings { assumed_gamma 1.0 }
camera { location <0, 2.4, -7.5> look_at <0, 1.4, 0> angle 52 }
background { rgb 0 }
light_source { <-2.6, 4.2, 1.5> color rgb <1.4, 0.55, 0.35> }
light_source { <2.8, 3.8, 0.5> color rgb <0.35, 0.6, 1.5> }
plane { y, 0 pigment { rgb 0.7 } }
plane { z, 3 hollow pigment { rgb 0.6 } }
sphere { <-0.9, 2.2, 0.8>, 0.5 pigment { rgb <0.9, 0.9, 0.8> } }
box { <0.7, 0, -0.2>, <1.0, 3.0, 0.1> pigment { rgb 0.5 } }
box {
  <-3.5, 0.01, -3>, <3.5, 4.5, 2.99>
  pigment { rgbt 1 }
  hollow
  interior { media { scattering { 1, rgb 0.09 } } }
}
