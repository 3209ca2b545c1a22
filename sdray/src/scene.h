/* scene.h: sdray's scene model, the contract between the parser and the renderer.
 *
 * The parser (parser.c and parse_*.c) fills an sdr_scene_t from a .sds file; the renderer only
 * reads it.
 * Everything is in world space, POV-Ray's left-handed convention: +x right, +y up, +z into
 * the screen. Arrays are owned by the scene and freed by sdr_scene_free().
 */
#ifndef SDR_SCENE_H
#define SDR_SCENE_H

#include <stddef.h>

typedef struct sdr_vec3 {
  double x, y, z;
} sdr_vec3_t;

typedef struct sdr_rgb {
  double r, g, b;
} sdr_rgb_t;

/* Affine map p' = M p + c, stored with its inverse; applied in the order written. */
typedef struct sdr_xform {
  double m[3][3];
  double c[3];
  double inv_m[3][3];
  double inv_c[3];
} sdr_xform_t;

typedef enum sdr_shape_kind {
  SDR_SHAPE_BOX = 0,          /* corners a (min) and b (max), object space */
  SDR_SHAPE_SPHERE = 1,       /* centre a, radius r */
  SDR_SHAPE_PLANE = 2,        /* normal a (unit), offset r: inside is a.p < r (POV) */
  SDR_SHAPE_UNION = 3,        /* children */
  SDR_SHAPE_DIFFERENCE = 4,   /* first child minus all others */
  SDR_SHAPE_INTERSECTION = 5, /* all children */
  SDR_SHAPE_CYLINDER = 6,     /* axis a -> b, radius r; open: no end caps */
  SDR_SHAPE_CONE = 7,         /* base a radius r, cap b radius r2; open: no end caps */
  SDR_SHAPE_TORUS = 8         /* major radius r, minor radius r2, about the y axis */
} sdr_shape_kind_t;

/* Shapes are the primitives up to SDR_SHAPE_PLANE and from SDR_SHAPE_CYLINDER on. */
#define SDR_SHAPE_IS_CSG(k) ((k) >= SDR_SHAPE_UNION && (k) <= SDR_SHAPE_INTERSECTION)

/* POV-Ray pigment and finish, reduced to what the smoke scenes need. */
typedef struct sdr_material {
  sdr_rgb_t color; /* pigment colour */
  double transmit; /* rgbt's t: 1 = fully transparent (the media container) */
  double ambient;  /* finish ambient (default 0.1 like POV 3.7) */
  double diffuse;  /* finish diffuse (default 0.6 like POV) */
} sdr_material_t;

typedef struct sdr_object {
  sdr_shape_kind_t kind;
  sdr_vec3_t a, b; /* shape parameters, see sdr_shape_kind_t */
  double r, r2;
  int open;           /* cylinder and cone: POV's `open` (no end caps) */
  size_t first_child; /* CSG: children are scene->children[first_child .. +n_children) */
  size_t n_children;  /*   (indices into scene->objects) */
  int has_xform;      /* object -> world transform present; for a CSG child this is the whole
                       * map to world (the enclosing CSGs' transforms are folded in by the
                       * parser), so a CSG's own xform is never applied again to its children */
  sdr_xform_t xform;
  sdr_material_t mat; /* resolved: inherited from the enclosing CSG when not given */
  int no_shadow;      /* casts no shadow */
  int line;           /* source line that opened it, for messages */
  int hollow;         /* POV `hollow` given: a media container needs it, as in POV-Ray */
  int container;      /* index + 1 into scene->containers when it holds media, else 0 */
} sdr_object_t;

typedef struct sdr_camera {
  sdr_vec3_t location;  /* default <0,0,0> */
  sdr_vec3_t look_at;   /* default <0,0,1> */
  sdr_vec3_t right;     /* default <1.33,0,0>, POV-Ray 3.7's (not 4/3) */
  sdr_vec3_t up;        /* default <0,1,0> */
  sdr_vec3_t sky;       /* default <0,1,0> */
  sdr_vec3_t direction; /* default <0,0,1> */
  double angle;         /* horizontal field of view in degrees; 0 = not given (use direction) */
} sdr_camera_t;

typedef enum sdr_light_kind {
  SDR_LIGHT_POINT = 0,   /* point light (parallel when `parallel` is given) */
  SDR_LIGHT_SPOT = 1,    /* spotlight: cone from location toward point_at */
  SDR_LIGHT_CYLINDER = 2 /* cylinder light: a beam of radius `falloff` along location -> point_at */
} sdr_light_kind_t;

typedef struct sdr_light {
  sdr_vec3_t location;
  sdr_rgb_t color;
  sdr_light_kind_t kind;
  int parallel;          /* parallel light; direction location -> point_at */
  sdr_vec3_t point_at;   /* default <0,0,0> */
  int shadowless;        /* no shadow tests */
  int media_interaction; /* lights the smoke (default 1) */
  int media_attenuation; /* POV: atmospheric media dims this light; sdray has no atmosphere,
                          * so it is recorded only (container media always dims light, as in
                          * POV-Ray) */
  /* spotlights: radius and falloff are the cosines of the half angles (POV stores them so),
   * tightness is the exponent of the cosine; cylinder lights: radius and falloff are lengths */
  double radius, falloff, tightness;
  double fade_distance, fade_power; /* 2 / (1 + (d / fade_distance)^fade_power), off when 0 */
  int line;
} sdr_light_t;

typedef enum sdr_integrator {
  SDR_INTEGRATOR_APPNOTE = 0,  /* the paper's shader: RenderMan AppNote #20 smoke */
  SDR_INTEGRATOR_PHYSICAL = 1, /* step-invariant single scattering, Beer-Lambert */
  SDR_INTEGRATOR_POV = 2       /* POV-Ray 3.7's media (scene->containers, scene->pov_media) */
} sdr_integrator_t;

typedef enum sdr_phase {
  SDR_PHASE_ISOTROPIC = 0,
  SDR_PHASE_HG = 1 /* Henyey-Greenstein with eccentricity g */
} sdr_phase_t;

/* The smoke: one media volume in an axis-aligned world-space box (AppNote and physical). With
 * POV-Ray media (integrator pov) present, box_min/box_max is the world bounding box of all the
 * containers: the domain the sd-tree modes interpolate over; the media themselves are in
 * scene->containers. */
typedef struct sdr_media {
  int present;
  sdr_vec3_t box_min, box_max;
  sdr_integrator_t integrator;
  /* AppNote parameters (docs/scene-language.md), the AppNote's defaults unless noted */
  double density;      /* extinction scale, default 60 */
  double stepsize;     /* march step, default 0.1 */
  double lightscale;   /* default 15 */
  double integstart;   /* default 0 */
  double integend;     /* default 1000 */
  sdr_rgb_t scatter;   /* default <1,1,1> */
  int use_noise;       /* default 1 */
  int octaves;         /* default 3 */
  double freq;         /* default 1 */
  double lacunarity;   /* default 2 */
  double gain;         /* default 0.5 */
  double smokevary;    /* default 1 */
  int has_noise_xform; /* world -> noise space extra transform (scale/translate of noise): the
                       * noise is looked up at freq * sdr_xform_point(&noise_xform, p); the
                       * parser stores the inverse of the `density { }` block's transforms, so
                       * `scale 2` there makes the features twice as large, as in POV-Ray */
  sdr_xform_t noise_xform;
  int lit_octaves;    /* 1 (faithful): extra octaves only where lit; 0: everywhere */
  int step_invariant; /* 0 (faithful): dC = lighttau*dO; 1: book rule dC = lighttau */
  int jitter;         /* 0 (default): deterministic; 1: seeded per-ray offset */
  unsigned seed;      /* jitter seed, default 0 */
  /* physical integrator */
  sdr_rgb_t albedo; /* scattering albedo, default <1,1,1> */
  sdr_phase_t phase;
  double hg_g;     /* HG eccentricity in (-1,1), default 0 */
  int self_shadow; /* attenuate light by the smoke toward each light, default 0 */
  int line;
} sdr_media_t;

/* ---- POV-Ray media ---------------------------------------------------------------------- */

typedef enum sdr_pattern_kind {
  SDR_PAT_PLAIN = 0,   /* no pattern: the density is the block's colour (white without one) */
  SDR_PAT_SPHERICAL,   /* 1 - min(1, |p|) */
  SDR_PAT_BOXED,       /* 1 - min(1, max |coordinate|) */
  SDR_PAT_CYLINDRICAL, /* 1 - min(1, sqrt(x^2 + z^2)) */
  SDR_PAT_PLANAR,      /* 1 - min(1, |y|) */
  SDR_PAT_ONION,       /* |p| modulo 1 */
  SDR_PAT_GRADIENT,    /* p . vector, modulo 1 */
  SDR_PAT_BOZO,        /* noise, with POV-Ray's colour-band default map */
  SDR_PAT_SPOTTED,     /* the same noise with a grey default map (`spotted`, `bumps`) */
  SDR_PAT_GRANITE,     /* 6 octaves of |noise| */
  SDR_PAT_WRINKLES,    /* 10 octaves of noise */
  SDR_PAT_DENTS,       /* noise cubed */
  SDR_PAT_SMOKE,       /* sdray: smoothstep(-1, 1, smokevary * fBm) of improved Perlin noise, or
                         * with noise_generator 3 of POV-Ray's (2 f_noise_generator(p, 3) - 1) */
  SDR_PAT_DENSITY_FILE /* a grid from a df3 or OpenVDB file: scene->grids[grid] */
} sdr_pattern_kind_t;

typedef enum sdr_wave {
  SDR_WAVE_RAMP = 0,
  SDR_WAVE_SINE,
  SDR_WAVE_TRIANGLE,
  SDR_WAVE_SCALLOP,
  SDR_WAVE_CUBIC,
  SDR_WAVE_POLY
} sdr_wave_t;

/* One entry of a colour_map / density_map: value -> colour (filter, transmit ignored). */
typedef struct sdr_map_entry {
  double value;
  sdr_rgb_t color;
} sdr_map_entry_t;

#define SDR_MAX_MAP 64

/* A density { } block: a pattern, its map and its warps. */
typedef struct sdr_density {
  sdr_pattern_kind_t kind;
  sdr_rgb_t color;         /* SDR_PAT_PLAIN: the colour (default white) */
  sdr_vec3_t gradient;     /* SDR_PAT_GRADIENT */
  int noise_generator;     /* 0 = the scene's (global_settings noise_generator, default 2) */
  double frequency, phase; /* POV: value = fmod(value * frequency + phase, 1.00001) */
  sdr_wave_t wave;
  double exponent; /* poly_wave */
  int n_map;       /* 0: the pattern's default map (POV-Ray's: bozo has its colour
                             * bands, every other pattern maps its value to grey) */
  sdr_map_entry_t map[SDR_MAX_MAP];
  /* The pattern's placement: pattern -> world, every transform of the block, of the media after
   * the block and of the container after its interior (POV-Ray's order). The pattern is looked
   * up at inverse(xform)(p), then displaced by the classic turbulence, which POV-Ray always
   * applies last, in pattern space. */
  sdr_xform_t xform;
  int has_turb;
  sdr_vec3_t turb;      /* turbulence amount */
  int turb_octaves;     /* default 6 */
  double omega, lambda; /* default 0.5, 2 */
  /* SDR_PAT_SMOKE: the AppNote density (octaves, lacunarity, gain, smokevary; lookup at
   * freq * p after the warps) */
  int octaves;
  double freq, lacunarity, gain, smokevary;
  /* SDR_PAT_DENSITY_FILE */
  size_t grid;     /* index into scene->grids */
  int interpolate; /* df3: 0 none, 1 trilinear, 2 tricubic (POV's `interpolate`) */
  int unit;        /* OpenVDB: 1 = its active voxels fill the unit cube (like df3),
                             * 0 = placed by the grid's own transform (default) */
} sdr_density_t;

typedef enum sdr_scatter_type {
  SDR_SCATTER_NONE = 0,
  SDR_SCATTER_ISOTROPIC = 1,
  SDR_SCATTER_MIE_HAZY = 2,
  SDR_SCATTER_MIE_MURKY = 3,
  SDR_SCATTER_RAYLEIGH = 4,
  SDR_SCATTER_HG = 5
} sdr_scatter_type_t;

/* One POV-Ray media { } block with POV-Ray 3.7's defaults (see docs/scene-language.md). */
typedef struct sdr_pov_media {
  sdr_rgb_t absorption, emission, scattering;
  sdr_scatter_type_t type;            /* default isotropic */
  double eccentricity;                /* Henyey-Greenstein g */
  double extinction;                  /* scattering's `extinction` (sc_ext), default 1 */
  int method;                         /* 1, 2 or 3 (default 3) */
  int intervals;                      /* default 1 */
  int min_samples, max_samples;       /* default 10, 10 */
  int aa_level;                       /* default 3 */
  double aa_threshold;                /* default 0.1 */
  double jitter;                      /* default 0 */
  double confidence, variance, ratio; /* default 0.9, 1/128, 0.9 */
  double stepsize;      /* sdray: > 0 sets intervals = ceil(segment length / stepsize) */
  size_t first_density; /* densities: scene->densities[first_density .. + n_density) */
  size_t n_density;     /* multiplied, as POV-Ray does; none: constant 1 */
  int line;
} sdr_pov_media_t;

/* A media container: an object (any shape) whose interior holds POV-Ray media. Not a surface. */
typedef struct sdr_container {
  size_t object;      /* index into scene->objects (a root, transmit >= 1) */
  size_t first_media; /* scene->pov_media[first_media .. + n_media) */
  size_t n_media;
  int hollow;    /* POV-Ray computes media only in hollow containers */
  int no_shadow; /* shadow rays skip it: its media does not dim the light */
  int line;
} sdr_container_t;

/* A density grid read from a file (df3 or OpenVDB), dense, x fastest. */
typedef struct sdr_grid {
  int nx, ny, nz;
  float *data;     /* VDB: nx * ny * nz values (owned) */
  unsigned *raw;   /* df3: the file's nx * ny * nz integers (owned), value raw / raw_max
                             * as POV-Ray computes it */
  double raw_max;  /* 255, 65535 or 4294967295 */
  float *emission; /* optional second grid of the same size (VDB), or NULL (owned) */
  int vdb;         /* 1: OpenVDB (world placement below), 0: df3 (unit cube) */
  /* VDB: index (i, j, k) of data[0] and the index -> world map of the grid's transform */
  int i0, j0, k0;
  sdr_xform_t index_to_world;
  char *path;  /* the file (owned), for messages */
  char *names; /* VDB: "grid\nemission grid" it was read for (owned); with path,
                             * the key that shares one read between density blocks */
} sdr_grid_t;

typedef enum sdr_mode {
  SDR_MODE_MARCH = 0,      /* every ray marched */
  SDR_MODE_COMPATIBLE = 1, /* compatible two-pass (Table 1) */
  SDR_MODE_ON_DEMAND = 2,  /* on-demand compatible, passes 1..3 */
  SDR_MODE_NONE = 3        /* no compatibility: shows cracks */
} sdr_mode_t;

/* The defaults of rendering by interpolation: its accuracy in 8-bit sRGB steps, its resolution
 * limit in eye rays per leaf and its depth constraint (measured on the scenes of scenes/bench/:
 * docs/results.md, "Scenes nobody tuned for"). */
#define SDR_DEFAULT_TOLERANCE 2.0
#define SDR_DEFAULT_MIN_RAYS 8.0
#define SDR_DEFAULT_MAX_RAYS 512.0
#define SDR_DEFAULT_BUDGET 0.02
#define SDR_DEFAULT_DEPTH 48

/* Render settings: `global_settings`-like block in the file, overridable on the command line. */
typedef struct sdr_settings {
  int width, height;   /* default 800x600 */
  int rays_per_pixel;  /* perfect square, default 9 (3x3 stratified) */
  sdr_mode_t mode;     /* default on_demand (rendering by interpolation) */
  int passes;          /* on-demand passes, default 1 */
  double tolerance;    /* sd-tree error in 8-bit sRGB steps, default SDR_DEFAULT_TOLERANCE;
                            * 0 = use the absolute threshold */
  double threshold;    /* absolute sd-tree distance threshold, default 0.015 (used when
                            * tolerance is 0: setting a threshold sets tolerance 0) */
  double min_rays;     /* resolution limit, eye rays per leaf, default SDR_DEFAULT_MIN_RAYS */
  double max_rays;     /* largest leaf, eye rays, default SDR_DEFAULT_MAX_RAYS (0 = off) */
  double budget;       /* samples per eye ray a region may spend, default SDR_DEFAULT_BUDGET */
  double weight_color; /* weights of the absolute distance, default 1 and 1 */
  double weight_opacity;
  int depth;        /* sd-tree depth constraint, default SDR_DEFAULT_DEPTH */
  double cache_mb;  /* sd-tree cache budget in MiB, 0 = unbounded (default) */
  int cache_mb_set; /* cache_mb was given (scene or command line): without it, mode
                            * compatible gets a default budget (interp.h) */
  int threads;      /* 0 = all cores (default) */
  int output_alpha; /* 1: alpha is coverage (sky pixels see through the smoke), as
                            * POV-Ray's +UA; 0 (default): opaque, as POV-Ray writes by default */
} sdr_settings_t;

typedef struct sdr_scene {
  sdr_camera_t camera;
  int has_camera;
  sdr_light_t *lights;
  size_t n_lights;
  sdr_object_t *objects; /* all objects, CSG children included */
  size_t n_objects;
  size_t *roots; /* indices of the top-level objects */
  size_t n_roots;
  size_t *children; /* CSG child index lists, see sdr_object_t */
  size_t n_children;
  sdr_rgb_t background;    /* colour of rays that hit nothing, default black */
  sdr_rgb_t ambient_light; /* global_settings ambient_light, default <1,1,1> as POV */
  sdr_media_t media;
  /* POV-Ray media (integrator pov): containers, their media blocks, the density blocks, the
   * grids read from files; all owned by the scene */
  sdr_container_t *containers;
  size_t n_containers;
  sdr_pov_media_t *pov_media;
  size_t n_pov_media;
  sdr_density_t *densities;
  size_t n_densities;
  sdr_grid_t *grids;
  size_t n_grids;
  int noise_generator; /* global_settings noise_generator, default 2 (POV-Ray's) */
  int camera_in_solid; /* POV-Ray media: the line of a non-hollow object the camera is
                            * inside, 0 if none; POV-Ray then computes no media at all */
  char *warnings;      /* the parse's warnings, "file:line: warning: ...\n" each (owned), or
                            * NULL: the parser prints nothing, its caller shows them */
  sdr_settings_t settings;
  char *path; /* file the scene came from (owned) */
} sdr_scene_t;

/* Fill *s with every default listed above (no lights, no objects, no media). Allocates nothing. */
void sdr_scene_init(sdr_scene_t *s);

/* POV-Ray 3.7's defaults for a media { } block (method 3, intervals 1, samples 10, aa_level 3,
 * aa_threshold 0.1, isotropic, nothing absorbing, emitting or scattering) and for a density
 * { } block (plain white, no transform, frequency 1). Allocate nothing. */
void sdr_pov_media_init(sdr_pov_media_t *m);
void sdr_density_init(sdr_density_t *d);

/* 1 if the smoke of the scene is grey (equal channels for every ray): the AppNote / physical
 * media with grey scatter and albedo, or POV-Ray media whose coefficients, density colours and
 * media-interacting lights are all grey. O(media + lights). */
int sdr_scene_media_is_grey(const sdr_scene_t *s);

/* Free everything the scene owns and re-initialise it. Safe on an initialised scene. */
void sdr_scene_free(sdr_scene_t *s);

/* Transforms: identity, composition (apply a then b), and application to points, vectors and
 * normals, forward (object -> world) and inverse. All O(1), allocate nothing. */
void sdr_xform_identity(sdr_xform_t *t);
void sdr_xform_then(sdr_xform_t *a, const sdr_xform_t *b); /* a := b after a */
void sdr_xform_translate(sdr_xform_t *t, sdr_vec3_t v);    /* build a pure translation */
void sdr_xform_scale(sdr_xform_t *t, sdr_vec3_t v);        /* build a pure scale (no zero) */
void sdr_xform_rotate(sdr_xform_t *t, sdr_vec3_t degrees); /* POV: about x, then y, then z */
sdr_vec3_t sdr_xform_point(const sdr_xform_t *t, sdr_vec3_t p);
sdr_vec3_t sdr_xform_inv_point(const sdr_xform_t *t, sdr_vec3_t p);
sdr_vec3_t sdr_xform_vector(const sdr_xform_t *t, sdr_vec3_t v);
sdr_vec3_t sdr_xform_inv_vector(const sdr_xform_t *t, sdr_vec3_t v);
sdr_vec3_t sdr_xform_normal(const sdr_xform_t *t, sdr_vec3_t n); /* inverse transpose */

#endif
