/* simplex.c: codes of the Maubach/Kuhn hierarchy, following docs/algorithms.md.
 *
 * Indexing: the spec numbers the signed axes a_1..a_d; here they are a[0..d-1], so a_j is
 * a[j-1]. Vertices are x_0..x_d as in the spec.
 */
#include "sd/sd_simplex.h"

#include "internal.h"

static int
iabs8(int v)
{
  return v < 0 ? -v : v;
}

/* sign(a) * e_|a| added s times h to x */
static void
add_axis(sd_coord_t x[SD_DIM], int a, sd_coord_t h)
{
  if (a > 0)
    x[a - 1] += h;
  else
    x[-a - 1] -= h;
}

/* tag and cube size for this file's own calls, inlined (the public calls check NULL too); the
 * cube of a level outside 0..SD_MAX_LEVEL is 0, never a shift by a bad count */
static inline int
tag_of(const sd_simplex_t *s)
{
  return SD_DIM - s->level % SD_DIM;
}

static inline sd_coord_t
cube_of(const sd_simplex_t *s)
{
  return (unsigned)s->level <= SD_MAX_LEVEL ? (sd_coord_t)SD_N >> (s->level / SD_DIM) : 0;
}

int
sd_simplex_tag(const sd_simplex_t *s)
{
  return s ? tag_of(s) : 0;
}

sd_coord_t
sd_simplex_cube_size(const sd_simplex_t *s)
{
  return s ? cube_of(s) : 0;
}

/* Lexicographic rank of a permutation of 1..d (Lehmer code). */
static int
perm_rank(const int p[SD_DIM])
{
  int rank = 0;
  for (int i = 0; i < SD_DIM; i++) {
    int smaller = 0;
    for (int j = i + 1; j < SD_DIM; j++)
      smaller += p[j] < p[i];
    rank = rank * (SD_DIM - i) + smaller;
  }
  return rank;
}

static void
perm_unrank(int rank, int p[SD_DIM])
{
  int digits[SD_DIM];
  for (int i = SD_DIM - 1; i >= 0; i--) {
    digits[i] = rank % (SD_DIM - i);
    rank /= SD_DIM - i;
  }
  int used[SD_DIM + 1] = {0};
  for (int i = 0; i < SD_DIM; i++) {
    int c = digits[i];
    for (int v = 1; v <= SD_DIM; v++) {
      if (used[v])
        continue;
      if (c-- == 0) {
        p[i] = v;
        used[v] = 1;
        break;
      }
    }
  }
}

int
sd_sigperm_rank(const int8_t a[SD_DIM])
{
  int p[SD_DIM], neg = 0;
  for (int j = 0; j < SD_DIM; j++) {
    p[j] = iabs8(a[j]);
    if (a[j] < 0)
      neg |= 1 << j;
  }
  return (perm_rank(p) << SD_DIM) | neg;
}

void
sd_sigperm_unrank(int rank, int8_t a[SD_DIM])
{
  int p[SD_DIM];
  perm_unrank(rank >> SD_DIM, p);
  for (int j = 0; j < SD_DIM; j++)
    a[j] = (int8_t)((rank >> j & 1) ? -p[j] : p[j]);
}

sd_status_t
sd_simplex_root(int id, sd_simplex_t *out)
{
  int p[SD_DIM];
  if (id < 0 || id >= SD_ROOTS || !out)
    return SD_ERR_INVALID_ARGUMENT;
  perm_unrank(id, p);
  out->level = 0;
  for (int j = 0; j < SD_DIM; j++) {
    out->a[j] = (int8_t)p[j];
    out->t[j] = 0;
  }
  return SD_OK;
}

/* Axes in order of decreasing coordinate; stable, so ties keep the lower axis first. */
static void
sort_axes(const double p[SD_DIM], int pi[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    pi[j] = j;
  for (int i = 1; i < SD_DIM; i++) {
    int v = pi[i], j = i;
    while (j > 0 && p[pi[j - 1]] < p[v]) {
      pi[j] = pi[j - 1];
      j--;
    }
    pi[j] = v;
  }
}

int
sd_simplex_root_of_point(const double p[SD_DIM], sd_simplex_t *out)
{
  int pi[SD_DIM], perm[SD_DIM];
  if (!p || !out)
    return -1;
  sort_axes(p, pi);
  out->level = 0;
  for (int j = 0; j < SD_DIM; j++) {
    perm[j] = pi[j] + 1;
    out->a[j] = (int8_t)(pi[j] + 1);
    out->t[j] = 0;
  }
  return perm_rank(perm);
}

int
sd_simplex_equal(const sd_simplex_t *s, const sd_simplex_t *u)
{
  if (!s || !u)
    return s == u;
  if (s->level != u->level)
    return 0;
  for (int j = 0; j < SD_DIM; j++)
    if (s->a[j] != u->a[j] || s->t[j] != u->t[j])
      return 0;
  return 1;
}

void
sd_simplex_vertices(const sd_simplex_t *s, sd_coord_t v[SD_CORNERS][SD_DIM])
{
  if (!s || !v)
    return;
  const int k = tag_of(s);
  const sd_coord_t h = cube_of(s);
  sd_coord_t sum[SD_DIM] = {0}; /* S_i in units of h/2 */
  for (int j = 0; j < SD_DIM; j++)
    v[0][j] = s->t[j];
  for (int i = 1; i <= SD_DIM; i++) {
    add_axis(sum, s->a[i - 1], 1);
    sd_coord_t step = i <= k ? h : h / 2;
    for (int j = 0; j < SD_DIM; j++)
      v[i][j] = s->t[j] + step * sum[j];
  }
}

void
sd_simplex_split_vertex(const sd_simplex_t *s, sd_coord_t z[SD_DIM])
{
  if (!s || !z)
    return;
  const int k = tag_of(s);
  const sd_coord_t h2 = cube_of(s) / 2;
  sd_coord_t t[SD_DIM];
  for (int j = 0; j < SD_DIM; j++)
    t[j] = s->t[j];
  for (int i = 0; i < k; i++)
    add_axis(t, s->a[i], h2);
  for (int j = 0; j < SD_DIM; j++)
    z[j] = t[j];
}

/* Child c of s in place, s at a level below SD_MAX_LEVEL (unchecked: for this file's callers,
 * which have checked). */
static inline void
to_child(sd_simplex_t *s, int c)
{
  const int k = tag_of(s);
  const sd_coord_t h = cube_of(s);
  s->level = (int8_t)(s->level + 1);
  if (c) {
    /* child1 = (l+1, (a_2..a_k, -a_1, a_{k+1}..a_d), t + h e(a_1)) */
    int a1 = s->a[0];
    for (int i = 0; i + 1 < k; i++)
      s->a[i] = s->a[i + 1];
    s->a[k - 1] = (int8_t)-a1;
    add_axis(s->t, a1, h);
  }
}

sd_status_t
sd_simplex_child(const sd_simplex_t *s, int c, sd_simplex_t *out)
{
  if (!s || !out || (c != 0 && c != 1) || s->level < 0)
    return SD_ERR_INVALID_ARGUMENT;
  if (s->level >= SD_MAX_LEVEL)
    return SD_ERR_LIMIT; /* the child would not fit the key */
  sd_simplex_t r = *s;
  to_child(&r, c);
  *out = r;
  return SD_OK;
}

int
sd_simplex_child_index(const sd_simplex_t *s)
{
  if (!s || s->level < 1 || s->level > SD_MAX_LEVEL)
    return -1;
  const int lp = s->level - 1;
  const int qp = lp / SD_DIM;
  const int kp = SD_DIM - lp % SD_DIM;
  /* y = x_d of s, the centre of the parent's cube; only its axis alpha is needed.
   * x_d = t + h S_d when k = d, else t + (h/2) S_d. */
  const int k = tag_of(s);
  const sd_coord_t step = k == SD_DIM ? cube_of(s) : cube_of(s) / 2;
  const int alpha = iabs8(s->a[kp - 1]);
  sd_coord_t y = s->t[alpha - 1];
  for (int i = 0; i < SD_DIM; i++)
    if (iabs8(s->a[i]) == alpha)
      y += s->a[i] > 0 ? step : -step;
  int beta = (y >> (SD_COORD_BITS - qp)) & 1;
  return ((s->a[kp - 1] > 0) == (beta == 0)) ? 0 : 1;
}

sd_status_t
sd_simplex_parent(const sd_simplex_t *s, sd_simplex_t *out)
{
  if (!s || !out || s->level < 1 || s->level > SD_MAX_LEVEL)
    return SD_ERR_INVALID_ARGUMENT;
  const int c = sd_simplex_child_index(s);
  const int lp = s->level - 1;
  const int kp = SD_DIM - lp % SD_DIM;
  const sd_coord_t hp = (sd_coord_t)SD_N >> (lp / SD_DIM);
  sd_simplex_t r = *s;
  r.level = (int8_t)lp;
  if (c) {
    /* (-a_k', a_1..a_{k'-1}, a_{k'+1}..a_d), t + h' e(a_k') */
    int ak = s->a[kp - 1];
    r.a[0] = (int8_t)-ak;
    for (int i = 1; i < kp; i++)
      r.a[i] = s->a[i - 1];
    add_axis(r.t, ak, hp);
  }
  *out = r;
  return SD_OK;
}

static int
inside_cube(const sd_coord_t x[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    if (x[j] < 0 || x[j] > SD_N)
      return 0;
  return 1;
}

/* Vertex i only, from the code (same formula as sd_simplex_vertices). */
static void
vertex_i(const sd_simplex_t *s, int i, sd_coord_t x[SD_DIM])
{
  const int k = tag_of(s);
  const sd_coord_t h = cube_of(s);
  for (int j = 0; j < SD_DIM; j++)
    x[j] = s->t[j];
  for (int m = 1; m <= i; m++)
    add_axis(x, s->a[m - 1], i <= k ? h : h / 2);
}

int
sd_simplex_neighbor(const sd_simplex_t *s, int i, sd_simplex_t *out, int *nonshared)
{
  if (!s || !out || i < 0 || i > SD_DIM || s->level < 0 || s->level > SD_MAX_LEVEL)
    return -1;
  const int k = tag_of(s);
  const sd_coord_t h = cube_of(s);
  sd_simplex_t r = *s;
  int j = i; /* position in r of the vertex r does not share with s */
  if (i == 0 && k == SD_DIM) {
    const int a1 = s->a[0];
    r.a[0] = (int8_t)-a1;
    add_axis(r.t, a1, 2 * h);
  } else if (i == SD_DIM) {
    r.a[SD_DIM - 1] = (int8_t)-s->a[SD_DIM - 1];
  } else if (i == 0 || i == k) {
    /* k < d here; which rule applies depends on which child s is (the rows marked (*)) */
    const int c = sd_simplex_child_index(s);
    const int a1 = s->a[0], ak1 = s->a[k];
    if (i == 0 && c == 1) {
      r.a[0] = (int8_t)-ak1;
      r.a[k] = (int8_t)-a1;
      add_axis(r.t, a1, h);
      add_axis(r.t, ak1, h);
    } else if (i == 0) {
      /* sibling of child 0: (a_2..a_{k+1}, -a_1, a_{k+2}..a_d), t + h e(a_1) */
      for (int m = 0; m < k; m++)
        r.a[m] = s->a[m + 1];
      r.a[k] = (int8_t)-a1;
      add_axis(r.t, a1, h);
      j = k;
    } else if (c == 1) {
      /* sibling of child 1: (-a_{k+1}, a_1..a_k, a_{k+2}..a_d), t + h e(a_{k+1}) */
      r.a[0] = (int8_t)-ak1;
      for (int m = 1; m <= k; m++)
        r.a[m] = s->a[m - 1];
      add_axis(r.t, ak1, h);
      j = 0;
    } else {
      r.a[i - 1] = s->a[i];
      r.a[i] = s->a[i - 1];
    }
  } else {
    r.a[i - 1] = s->a[i];
    r.a[i] = s->a[i - 1];
  }
  /* Only facet d, or facet 0 of a root, can lie on the boundary: then the reflected vertex
   * leaves the cube. Checking the neighbour's non-shared vertex covers every case. */
  if (i == 0 || i == SD_DIM) {
    sd_coord_t x[SD_DIM];
    vertex_i(&r, j, x);
    if (!inside_cube(x))
      return 0;
  }
  if (nonshared)
    *nonshared = j;
  *out = r;
  return 1;
}

/* Cube index m_j = (2 t_j + h S_d,j) div 2h, i.e. which level-q cube the simplex is in. */
sd_key_t
sd_simplex_key(const sd_simplex_t *s)
{
  if (!s || s->level < 0 || s->level > SD_MAX_LEVEL)
    return SD_KEY_NONE; /* no node has it: lookups find nothing */
  const sd_coord_t h = cube_of(s);
  /* (2 t + h sd) / (2 h), the cube's index, as a shift: h is a power of 2 and the numerator is
   * positive (t >= h where the path walks down an axis) */
  const int shift = SD_COORD_BITS - s->level / SD_DIM + 1;
  sd_key_t m = 0;
  for (int j = 0; j < SD_DIM; j++) {
    int ax = iabs8(s->a[j]) - 1;
    if (ax < 0 || ax >= SD_DIM)
      return SD_KEY_NONE; /* not a signed permutation */
    sd_key_t mj = (sd_key_t)((2 * s->t[ax] + (s->a[j] > 0 ? h : -h)) >> shift);
    m |= mj << (ax * SD_KEY_QBITS_RAW);
  }
  return ((sd_key_t)s->level << (SD_SIG_BITS + SD_DIM * SD_KEY_QBITS_RAW)) |
         ((sd_key_t)sd_sigperm_rank(s->a) << (SD_DIM * SD_KEY_QBITS_RAW)) | m;
}

/* The parity invariant of §4.4: for j <= k, sign(a_j) * (-1)^{m_|a_j|} = +1. It holds for
 * exactly the codes bisection reaches (d! 2^l of them at level l). */
static int
parity_ok(const sd_simplex_t *s, const sd_key_t m[SD_DIM])
{
  const int k = tag_of(s);
  for (int j = 0; j < k; j++) {
    int ax = iabs8(s->a[j]) - 1;
    int odd = (int)(m[ax] & 1);
    if ((s->a[j] > 0) == odd)
      return 0;
  }
  return 1;
}

int
sd_simplex_from_key(sd_key_t key, sd_simplex_t *out)
{
  const sd_key_t qmask = ((sd_key_t)1 << SD_KEY_QBITS_RAW) - 1;
  const int level = (int)(key >> (SD_SIG_BITS + SD_DIM * SD_KEY_QBITS_RAW));
  const int sig = (int)((key >> (SD_DIM * SD_KEY_QBITS_RAW)) & ((1u << SD_SIG_BITS) - 1));
  if (!out || key == SD_KEY_NONE || level > SD_MAX_LEVEL || sig >= SD_SIGNED_PERMS)
    return 0;
  sd_simplex_t r;
  r.level = (int8_t)level;
  sd_sigperm_unrank(sig, r.a);
  const int q = level / SD_DIM;
  const sd_coord_t h = cube_of(&r);
  sd_key_t m[SD_DIM];
  for (int ax = 0; ax < SD_DIM; ax++) {
    m[ax] = (key >> (ax * SD_KEY_QBITS_RAW)) & qmask;
    if (m[ax] >> q)
      return 0;
  }
  for (int j = 0; j < SD_DIM; j++) {
    int ax = iabs8(r.a[j]) - 1;
    /* t = h m + (h/2)(1 - S_d): the lower or upper corner along each axis */
    r.t[ax] = h * (sd_coord_t)m[ax] + (r.a[j] > 0 ? 0 : h);
  }
  if (!parity_ok(&r, m))
    return 0;
  *out = r;
  return 1;
}

int
sd_simplex_is_valid(const sd_simplex_t *s)
{
  if (!s || s->level < 0 || s->level > SD_MAX_LEVEL)
    return 0;
  int seen = 0;
  for (int j = 0; j < SD_DIM; j++) {
    int v = iabs8(s->a[j]);
    if (v < 1 || v > SD_DIM || (seen >> v & 1))
      return 0;
    seen |= 1 << v;
  }
  const sd_coord_t h = cube_of(s);
  sd_key_t m[SD_DIM];
  for (int j = 0; j < SD_DIM; j++) {
    int ax = iabs8(s->a[j]) - 1;
    sd_coord_t t = s->t[ax];
    if (t < 0 || t > SD_N || t % h != 0)
      return 0;
    /* x_0 is the lower corner along axes stepped forward, the upper one along the others */
    sd_coord_t lo = s->a[j] > 0 ? t : t - h;
    if (lo < 0 || lo + h > SD_N)
      return 0;
    m[ax] = (sd_key_t)(lo / h);
  }
  return parity_ok(s, m);
}

void
sd_simplex_barycentric(const sd_simplex_t *s, const double p[SD_DIM], double lambda[SD_CORNERS])
{
  if (!s || !p || !lambda)
    return;
  const int k = tag_of(s);
  const double inv_h = 1.0 / (double)cube_of(s);
  double w[SD_DIM + 2], L[SD_DIM + 2];
  for (int j = 1; j <= SD_DIM; j++) {
    int a = s->a[j - 1], ax = iabs8(a) - 1;
    double d = (p[ax] - (double)s->t[ax]) * inv_h;
    w[j] = a > 0 ? d : -d;
  }
  w[SD_DIM + 1] = 0.0;
  L[0] = 1.0;
  for (int j = 1; j <= SD_DIM; j++)
    L[j] = j <= k ? w[j] + w[k + 1] : 2.0 * w[j];
  L[SD_DIM + 1] = 0.0;
  for (int j = 0; j <= SD_DIM; j++)
    lambda[j] = L[j] - L[j + 1];
}

int
sd_simplex_descend(sd_simplex_t *s, double lambda[SD_CORNERS])
{
  if (!s || !lambda || s->level < 0 || s->level >= SD_MAX_LEVEL)
    return -1; /* no child fits the key: s and lambda stay as they are */
  const int k = tag_of(s);
  if (lambda[0] >= lambda[k]) {
    to_child(s, 0);
    lambda[0] -= lambda[k];
    lambda[k] *= 2.0;
    return 0;
  }
  to_child(s, 1);
  const double l0 = lambda[0], lk = lambda[k];
  for (int i = 0; i + 1 < k; i++)
    lambda[i] = lambda[i + 1];
  lambda[k - 1] = lk - l0;
  lambda[k] = 2.0 * l0;
  return 1;
}

void
sd_simplex_locate_root(const double p[SD_DIM], sd_simplex_t *root, double lambda[SD_CORNERS])
{
  if (!p || !root || !lambda)
    return;
  int pi[SD_DIM];
  sort_axes(p, pi);
  root->level = 0;
  for (int j = 0; j < SD_DIM; j++) {
    root->a[j] = (int8_t)(pi[j] + 1);
    root->t[j] = 0;
  }
  const double inv_n = 1.0 / (double)SD_N;
  lambda[0] = 1.0 - p[pi[0]] * inv_n;
  for (int i = 1; i < SD_DIM; i++)
    lambda[i] = (p[pi[i - 1]] - p[pi[i]]) * inv_n;
  lambda[SD_DIM] = p[pi[SD_DIM - 1]] * inv_n;
}

void
sd_point_from_unit(const double x[SD_DIM], double p[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    p[j] = (x[j] + 1.0) * (0.5 * (double)SD_N);
}

void
sd_point_to_unit(const double p[SD_DIM], double x[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    x[j] = p[j] * (2.0 / (double)SD_N) - 1.0;
}
