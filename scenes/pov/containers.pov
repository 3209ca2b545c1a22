// containers.pov -- several media containers: a sphere of Rayleigh-scattering mist, a rotated
// box of Henyey-Greenstein smoke (a noise pattern with a colour map) overlapping it, and an
// emitting, absorbing column in front of an opaque ball; a spotlight and a point light. Where
// containers overlap, their media add (POV-Ray's rule); the floor is lit through all of them.
#version 3.7;
global_settings { assumed_gamma 1.0 }
camera { location <0, 1.5, -6> look_at <0, 0.5, 0> angle 50 }
background { rgb <0.1, 0.12, 0.2> }
light_source { <4, 6, -3> color rgb 1.4 }
light_source { <-5, 4, -2> color rgb <1.2, 0.9, 0.6>
  spotlight point_at <0, 0, 0> radius 12 falloff 20 tightness 5 }
plane { y, -1 pigment { rgb 0.7 } }
sphere { <0.3, 0, 1>, 0.4 pigment { rgb <0.8, 0.2, 0.2> } }
sphere { <-1.1, 0.2, 0>, 1 hollow pigment { rgbt 1 }
  interior { media { scattering { 4, 1.5 } absorption 0.2
    density { spherical color_map { [0 rgb 0] [1 rgb 1] } } } } }
box { -0.8, 0.8 rotate <20, 35, 10> translate <0.9, 0.3, 0.5> hollow pigment { rgbt 1 }
  interior { media { scattering { 5, <0.6, 0.9, 1.2> eccentricity 0.4 }
    density { bozo noise_generator 3 scale 0.4
      color_map { [0 rgb 0] [0.5 rgb 0.3] [1 rgb 1.5] } } } } }
box { <-0.4, -0.99, -0.4>, <0.4, 1.5, 0.4> translate <0.1, 0, -1.2> hollow pigment { rgbt 1 }
  interior { media { emission <0.3, 0.15, 0.05> absorption 0.4 } } }
