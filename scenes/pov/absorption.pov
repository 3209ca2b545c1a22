// absorption.pov -- absorption only: a tinted block of media in front of coloured posts and a
// wall; the light through the block casts a coloured shadow on the floor and the wall.
#version 3.7;
global_settings { assumed_gamma 1.0 }
camera { location <0, 2, -6.5> look_at <0, 1, 0> angle 46 }
background { rgb <0.1, 0.1, 0.12> }
light_source { <-2.5, 6, -5> color rgb 1.2 }
plane { y, 0 pigment { rgb 0.8 } }
plane { z, 2.5 hollow pigment { rgb 0.85 } }
box { <-2.2, 0, 1>, <-1.6, 2.2, 1.6> pigment { rgb <0.9, 0.2, 0.15> } }
box { <-0.3, 0, 1.2>, <0.3, 2.2, 1.8> pigment { rgb <0.2, 0.8, 0.25> } }
box { <1.6, 0, 1>, <2.2, 2.2, 1.6> pigment { rgb <0.2, 0.3, 0.9> } }
box {
  <-1.3, 0.01, -1.0>, <1.3, 1.8, 0.2>
  pigment { rgbt 1 }
  hollow
  interior { media { absorption rgb <0.15, 0.45, 0.9> } }
}
