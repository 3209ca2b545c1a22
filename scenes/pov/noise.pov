// noise.pov -- patchy smoke: the bozo noise pattern (noise_generator 3, POV-Ray's Perlin noise)
// through a colour map that leaves empty gaps, in a rotated box, lit by a point light.
#version 3.7;
global_settings { assumed_gamma 1.0 }
camera { location <0, 2.2, -7> look_at <0, 1.3, 0> angle 50 }
background { rgb 0 }
light_source { <-4, 6, -4> color rgb <1.3, 1.2, 1.0> }
plane { y, 0 pigment { rgb <0.5, 0.55, 0.5> } }
box {
  <-1.6, 0.01, -1.2>, <1.6, 2.6, 1.2>
  pigment { rgbt 1 }
  hollow
  interior {
    media {
      scattering { 1, rgb 1.2 }
      density {
        bozo
        noise_generator 3
        color_map {
          [0.00 rgb 0]
          [0.45 rgb 0]
          [0.70 rgb <0.6, 0.5, 0.4>]
          [1.00 rgb 1]
        }
        scale 0.55
      }
    }
  }
  rotate y * 25
}
