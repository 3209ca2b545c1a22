// df3.pov: POV-Ray density files (df3) in three boxes, one per interpolation: trilinear
// (interpolate 1) smoke lit by a light and shadowing the floor, tricubic (2) and none (0)
// emitting spheres. The files are generated next to this scene (bench/pov/run.sh and
// tests/sdray/test_pov.sh run gen_grids): df3-smoke.df3, sdray's smoke pattern on the unit
// cube (48^3, 16-bit, frequency 4), and df3-sphere.df3, the spherical pattern (32^3).
#version 3.7;
global_settings { assumed_gamma 1.0 }
camera { location <0.5, 1.3, -4.5> look_at <0.5, 0.45, 0.5> angle 45 }
background { rgb 0.05 }
light_source { <3, 5, -4> color rgb 1.5 }
plane { y, -0.01 pigment { rgb 0.6 } }
box { 0, 1 pigment { rgbt 1 } hollow
  interior { media { scattering { 1, 4 } absorption 1 samples 20
    density { density_file df3 "df3-smoke.df3" interpolate 1 } } } }
box { <1.2, 0, 0>, <2.2, 1, 1> pigment { rgbt 1 } hollow
  interior { media { emission 2 absorption 2 samples 20
    density { density_file df3 "df3-sphere.df3" interpolate 2 translate x * 1.2 } } } }
box { <-1.2, 0, 0>, <-0.2, 1, 1> pigment { rgbt 1 } hollow
  interior { media { emission <2, 1, 0.5> absorption 2 samples 20
    density { density_file df3 "df3-sphere.df3" translate -x * 1.2 } } } }
