// spherical.pov -- a ball of smoke: the spherical density pattern (1 at the centre, 0 at the
// surface) in a sphere container, Henyey-Greenstein forward scattering, a sun from behind.
#version 3.7;
global_settings { assumed_gamma 1.0 }
camera { location <0, 1.6, -7> look_at <0, 1.4, 0> angle 42 }
background { rgb <0.05, 0.06, 0.09> }
light_source { <-30, 40, 60> color rgb 1.6 parallel point_at <0, 0, 0> }
plane { y, 0 pigment { rgb 0.7 } }
sphere {
  <0, 1.5, 0>, 1.4
  pigment { rgbt 1 }
  hollow
  interior {
    media {
      scattering { 5, rgb <0.9, 0.85, 0.8> eccentricity 0.45 }
      absorption rgb 0.1
      density { spherical scale 1.4 translate <0, 1.5, 0> }
    }
  }
}
