// homogeneous.pov -- constant scattering and absorbing media in a box on a floor, lit by a
// point light; the floor and the back wall (a plane) are dimmed where the light crosses the box.
// POV-Ray 3.7 scene; sdray renders it unchanged (homogeneous.sds adds the render settings).
#version 3.7;
global_settings { assumed_gamma 1.0 }
camera { location <3.2, 2.6, -6.5> look_at <0, 1.0, 0> angle 48 }
background { rgb <0.02, 0.02, 0.035> }
light_source { <3.5, 7.5, -2.5> color rgb 1.3 }
plane { y, 0 pigment { rgb <0.75, 0.72, 0.68> } finish { diffuse 0.8 } }
plane { z, 3.5 hollow pigment { rgb <0.55, 0.6, 0.65> } }
box {
  <-1.5, 0.01, -1.5>, <1.5, 2.6, 1.5>
  pigment { rgbt 1 }
  hollow
  interior {
    media {
      scattering { 1, rgb <0.30, 0.34, 0.40> extinction 1.0 }
      absorption rgb 0.06
    }
  }
}
