// apart.pov -- three media containers whose boxes do not meet: a mist sphere in front of a
// rotated box of noisy smoke (many eye rays cross both), and an emitting, absorbing column
// beside them, over a lit floor. sdray gives each group of containers its own line space; a ray
// through the sphere and the box is answered in two pieces, composited front to back.
#version 3.7;
global_settings { assumed_gamma 1.0 }
camera { location <0, 2, -9> look_at <0, 0.6, 0> angle 58 }
background { rgb <0.1, 0.12, 0.2> }
light_source { <4, 6, -3> color rgb 1.4 }
light_source { <-5, 3, -4> color rgb <0.9, 0.7, 0.5> }
plane { y, -1 pigment { rgb 0.7 } }
sphere { 0, 0.9 hollow pigment { rgbt 1 }
  interior { media { scattering { 1, 1.4 } absorption 1.6
    density { spherical color_map { [0 rgb 0] [1 rgb 1] } } } }
  translate <-0.6, 0.6, -2.2> }
box { <-0.8, -0.5, -0.6>, <0.8, 1.6, 0.6> rotate <0, 30, 0> translate <-0.4, 0, 1.6>
  hollow pigment { rgbt 1 }
  interior { media { scattering { 1, <0.6, 0.9, 1.2> }
    density { bozo noise_generator 3 scale 0.5
      color_map { [0 rgb 0] [0.5 rgb 0.3] [1 rgb 1.5] } } } } }
cylinder { <2.6, -0.99, -0.5>, <2.6, 2, -0.5>, 0.6 hollow pigment { rgbt 1 }
  interior { media { emission <0.3, 0.15, 0.05> absorption 0.4 } } }
