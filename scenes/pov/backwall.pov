// backwall.pov -- planes used as walls, as POV-Ray shadows them: a plane is a solid half-space,
// and a shadow ray is blocked where it crosses a surface. The back wall (solid z < 3) holds the
// whole room, lights included, so it shadows nothing in front of it; the light behind it (z = 5)
// lights nothing in the room, and the one under the floor nothing above it. A red light in front
// and a sphere give a shaft to see.
#version 3.7;
global_settings { assumed_gamma 1.0 }
camera { location <0, 2.2, -7.5> look_at <0, 1.6, 0> angle 54 }
background { rgb 0 }
light_source { <-2.2, 3.9, -1.0> color rgb <1.5, 0.5, 0.4> }
light_source { <1.0, 2.5, 5.0> color rgb <0.4, 1.2, 1.6> }
light_source { <2.0, -2.0, 0.0> color rgb <1.0, 1.0, 0.2> }
plane { y, 0 pigment { rgb 0.7 } }
plane { z, 3 hollow pigment { rgb 0.6 } }
sphere { <-0.6, 2.3, 0.4>, 0.55 pigment { rgb <0.9, 0.9, 0.8> } }
box {
  <-3.5, 0.01, -3>, <3.5, 4.5, 2.99>
  pigment { rgbt 1 }
  hollow
  interior { media { scattering { 1, rgb 0.08 } } }
}
