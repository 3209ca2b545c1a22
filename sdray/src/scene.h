/* scene.h: sdray's scene model, the contract between the parser and the renderer.
 *
 * The parser (parser.c) fills an sdr_scene_t from a .sds file; the renderer only reads it.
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
  SDR_SHAPE_INTERSECTION = 5  /* all children */
} sdr_shape_kind_t;

/* POV-Ray pigment and finish, reduced to what the smoke scenes need. */
typedef struct sdr_material {
  sdr_rgb_t color;   /* pigment colour */
  double transmit;   /* rgbt's t: 1 = fully transparent (the media container) */
  double ambient;    /* finish ambient (default 0.1 like POV 3.7) */
  double diffuse;    /* finish diffuse (default 0.6 like POV) */
} sdr_material_t;

typedef struct sdr_object {
  sdr_shape_kind_t kind;
  sdr_vec3_t a, b;   /* shape parameters, see sdr_shape_kind_t */
  double r;
  size_t first_child; /* CSG: children are scene->children[first_child .. +n_children) */
  size_t n_children;  /*   (indices into scene->objects) */
  int has_xform;      /* object -> world transform present; for a CSG child this is the whole
                       * map to world (the enclosing CSGs' transforms are folded in by the
                       * parser), so a CSG's own xform is never applied again to its children */
  sdr_xform_t xform;
  sdr_material_t mat; /* resolved: inherited from the enclosing CSG when not given */
  int no_shadow;      /* casts no shadow */
  int line;           /* source line that opened it, for messages */
  int hollow;         /* POV `hollow` given (recorded only: sdray has no atmospheric media) */
} sdr_object_t;

typedef struct sdr_camera {
  sdr_vec3_t location;  /* default <0,0,0> */
  sdr_vec3_t look_at;   /* default <0,0,1> */
  sdr_vec3_t right;     /* default <1.33333,0,0> (POV: 4/3 x) */
  sdr_vec3_t up;        /* default <0,1,0> */
  sdr_vec3_t sky;       /* default <0,1,0> */
  sdr_vec3_t direction; /* default <0,0,1> */
  double angle;         /* horizontal field of view in degrees; 0 = not given (use direction) */
} sdr_camera_t;

typedef struct sdr_light {
  sdr_vec3_t location;
  sdr_rgb_t color;
  int parallel;          /* parallel light; direction location -> point_at */
  sdr_vec3_t point_at;   /* default <0,0,0> */
  int shadowless;        /* no shadow tests */
  int media_interaction; /* lights the smoke (default 1) */
  int line;
} sdr_light_t;

typedef enum sdr_integrator {
  SDR_INTEGRATOR_APPNOTE = 0,  /* the paper's shader: RenderMan AppNote #20 smoke */
  SDR_INTEGRATOR_PHYSICAL = 1  /* step-invariant single scattering, Beer-Lambert */
} sdr_integrator_t;

typedef enum sdr_phase {
  SDR_PHASE_ISOTROPIC = 0,
  SDR_PHASE_HG = 1              /* Henyey-Greenstein with eccentricity g */
} sdr_phase_t;

/* The smoke: one media volume in an axis-aligned world-space box. */
typedef struct sdr_media {
  int present;
  sdr_vec3_t box_min, box_max;
  sdr_integrator_t integrator;
  /* AppNote parameters (docs/scene-language.md), the AppNote's defaults unless noted */
  double density;     /* extinction scale, default 60 */
  double stepsize;    /* march step, default 0.1 */
  double lightscale;  /* default 15 */
  double integstart;  /* default 0 */
  double integend;    /* default 1000 */
  sdr_rgb_t scatter;  /* default <1,1,1> */
  int use_noise;      /* default 1 */
  int octaves;        /* default 3 */
  double freq;        /* default 1 */
  double lacunarity;  /* default 2 */
  double gain;        /* default 0.5 */
  double smokevary;   /* default 1 */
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
  sdr_rgb_t albedo;   /* scattering albedo, default <1,1,1> */
  sdr_phase_t phase;
  double hg_g;        /* HG eccentricity in (-1,1), default 0 */
  int self_shadow;    /* attenuate light by the smoke toward each light, default 0 */
  int line;
} sdr_media_t;

typedef enum sdr_mode {
  SDR_MODE_MARCH = 0,       /* every ray marched */
  SDR_MODE_COMPATIBLE = 1,  /* compatible two-pass (Table 1) */
  SDR_MODE_ON_DEMAND = 2,   /* on-demand compatible, passes 1..3 */
  SDR_MODE_NONE = 3         /* no compatibility: shows cracks */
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
  int width, height;       /* default 800x600 */
  int rays_per_pixel;      /* perfect square, default 9 (3x3 stratified) */
  sdr_mode_t mode;         /* default on_demand (rendering by interpolation) */
  int passes;              /* on-demand passes, default 1 */
  double tolerance;        /* sd-tree error in 8-bit sRGB steps, default SDR_DEFAULT_TOLERANCE;
                            * 0 = use the absolute threshold */
  double threshold;        /* absolute sd-tree distance threshold, default 0.015 (used when
                            * tolerance is 0: setting a threshold sets tolerance 0) */
  double min_rays;         /* resolution limit, eye rays per leaf, default SDR_DEFAULT_MIN_RAYS */
  double max_rays;         /* largest leaf, eye rays, default SDR_DEFAULT_MAX_RAYS (0 = off) */
  double budget;           /* samples per eye ray a region may spend, default SDR_DEFAULT_BUDGET */
  double weight_color;     /* weights of the absolute distance, default 1 and 1 */
  double weight_opacity;
  int depth;               /* sd-tree depth constraint, default SDR_DEFAULT_DEPTH */
  double cache_mb;         /* sd-tree cache budget in MiB, 0 = unbounded (default) */
  int cache_mb_set;        /* cache_mb was given (scene or command line): without it, mode
                            * compatible gets a default budget (interp.h) */
  int threads;             /* 0 = all cores (default) */
} sdr_settings_t;

typedef struct sdr_scene {
  sdr_camera_t camera;
  int has_camera;
  sdr_light_t *lights;
  size_t n_lights;
  sdr_object_t *objects;   /* all objects, CSG children included */
  size_t n_objects;
  size_t *roots;           /* indices of the top-level objects */
  size_t n_roots;
  size_t *children;        /* CSG child index lists, see sdr_object_t */
  size_t n_children;
  sdr_rgb_t background;    /* colour of rays that hit nothing, default black */
  sdr_rgb_t ambient_light; /* global_settings ambient_light, default <1,1,1> as POV */
  sdr_media_t media;
  sdr_settings_t settings;
  char *path;              /* file the scene came from (owned) */
} sdr_scene_t;

/* Fill *s with every default listed above (no lights, no objects, no media). Allocates nothing. */
void sdr_scene_init(sdr_scene_t *s);

/* Free everything the scene owns and re-initialise it. Safe on an initialised scene. */
void sdr_scene_free(sdr_scene_t *s);

/* Transforms: identity, composition (apply a then b), and application to points, vectors and
 * normals, forward (object -> world) and inverse. All O(1), allocate nothing. */
void sdr_xform_identity(sdr_xform_t *t);
void sdr_xform_then(sdr_xform_t *a, const sdr_xform_t *b);  /* a := b after a */
void sdr_xform_translate(sdr_xform_t *t, sdr_vec3_t v);     /* build a pure translation */
void sdr_xform_scale(sdr_xform_t *t, sdr_vec3_t v);         /* build a pure scale (no zero) */
void sdr_xform_rotate(sdr_xform_t *t, sdr_vec3_t degrees);  /* POV: about x, then y, then z */
sdr_vec3_t sdr_xform_point(const sdr_xform_t *t, sdr_vec3_t p);
sdr_vec3_t sdr_xform_inv_point(const sdr_xform_t *t, sdr_vec3_t p);
sdr_vec3_t sdr_xform_vector(const sdr_xform_t *t, sdr_vec3_t v);
sdr_vec3_t sdr_xform_inv_vector(const sdr_xform_t *t, sdr_vec3_t v);
sdr_vec3_t sdr_xform_normal(const sdr_xform_t *t, sdr_vec3_t n); /* inverse transpose */

#endif
