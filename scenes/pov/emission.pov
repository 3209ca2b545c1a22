// emission.pov -- a glowing orb: emitting and absorbing media whose density is the product of
// two density blocks (spherical, and an onion pattern that makes shells), no light at all.
#version 3.7;
global_settings { assumed_gamma 1.0 }
camera { location <0, 0, -6> look_at <0, 0, 0> angle 40 }
background { rgb <0.01, 0.01, 0.02> }
sphere {
  0, 1.6
  pigment { rgbt 1 }
  hollow
  interior {
    media {
      emission rgb <1.6, 0.7, 0.25>
      absorption rgb <0.3, 0.5, 0.9>
      density { spherical scale 1.6 }
      density { onion scale 0.5 color_map { [0 rgb 0.2] [0.6 rgb 1] [1 rgb 0.2] } }
    }
  }
}
