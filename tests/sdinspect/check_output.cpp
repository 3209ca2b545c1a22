/* check_output.cpp: reads sdinspect's files back with VTK, independently of sdinspect's code.
 *
 *   check_output vtu FILE.vtu TREE.dump A V          3D slice x_A = V
 *   check_output vtp FILE.vtp TREE.dump A V B W      2D slice x_A = V, x_B = W
 *     the cells' measures (recomputed from the file's points) sum to the section of the domain
 *     box to 1e-9 relative; every cell's fields equal its leaf's in the dump (loaded by libsd);
 *     every point, lifted back to 4D, lies in its leaf. Prints "cells N measure M of B ...,
 *     aux known in K" (K: cells whose aux is finite).
 *   check_output png FILE.png W H MINCOLOURS
 *     the picture is W x H, has at least MINCOLOURS distinct colours and is not one colour over
 *     95% of it. Prints the figures.
 *   check_output red FILE.png
 *     prints the number of crack-red pixels (R >= 200, G and B <= 70).
 *   check_output count FILE.png R,G,B [R,G,B...]
 *     prints, on one line, the number of pixels of exactly each colour given.
 * Exit 0 when every check holds.
 */
#include <sd/sd.h>
#include <sd/sd_nodes.h>
#include <sd/sd_verts.h>

#include <vtkCellArray.h>
#include <vtkCellData.h>
#include <vtkDataArray.h>
#include <vtkIdList.h>
#include <vtkImageData.h>
#include <vtkPNGReader.h>
#include <vtkPointData.h>
#include <vtkPolyData.h>
#include <vtkSmartPointer.h>
#include <vtkUnsignedCharArray.h>
#include <vtkUnstructuredGrid.h>
#include <vtkXMLPolyDataReader.h>
#include <vtkXMLUnstructuredGridReader.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>

static int fails = 0;
static void fail(const char *msg, long long a = 0)
{
  if (fails++ < 10)
    std::fprintf(stderr, "check_output: %s (%lld)\n", msg, a);
}

static int sample_none(void *, const double *, float *) { return -1; }

/* The fields of a cell of the file against its leaf. */
static void check_cell(const sd_tree_t *t, vtkCellData *cd, vtkIdType c, const double *const *pts,
                       int npts, const int *fixed_axis, const double *fixed, int nfixed,
                       const int *free_axis, long long *finite_aux)
{
  auto get = [&](const char *name) -> double {
    vtkDataArray *a = cd->GetArray(name);
    if (!a) {
      fail("a cell array is missing");
      return NAN;
    }
    return a->GetTuple1(c);
  };
  vtkDataArray *ka = cd->GetArray("leaf_key");
  if (!ka) {
    fail("no leaf_key array");
    return;
  }
  sd_key_t key = (sd_key_t)ka->GetVariantValue(c).ToTypeInt64();
  const sd_node_t *nd = sd_nodes_find(sd_tree_nodes(t), key);
  sd_simplex_t s;
  if (!nd || (nd->flags & SD_NODE_REFINED) || !sd_simplex_from_key(key, &s)) {
    fail("a cell names no leaf", c);
    return;
  }
  if (get("depth") != s.level)
    fail("depth differs", c);
  double e = get("error");
  if (!((nd->error < 0.0f && std::isnan(e)) || std::fabs(e - nd->error) <= 1e-6 * (1 + nd->error)))
    fail("error differs", c);
  if (get("final") != ((nd->flags & SD_NODE_FINAL) ? 1.0 : 0.0))
    fail("final differs", c);
  int hang = (nd->flags & SD_NODE_FINAL) && sd_tree_has_hanging_vertex(t, &s);
  if (get("cracked") != hang)
    fail("cracked differs", c);
  if (get("queries") != nd->queries)
    fail("queries differ", c);
  float aux = sd_tree_node_aux(t, key);
  double fa = get("aux");
  if (!((std::isnan(aux) && std::isnan(fa)) || std::fabs(fa - aux) <= 1e-6))
    fail("aux differs", c);
  if (std::isfinite(fa))
    (*finite_aux)++;
  for (int k = 0; k < npts; k++) {
    double x[SD_DIM], p[SD_DIM], l[SD_CORNERS];
    for (int i = 0; i < nfixed; i++)
      x[fixed_axis[i]] = fixed[i];
    for (int j = 0; j < SD_DIM - nfixed; j++)
      x[free_axis[j]] = pts[k][j];
    sd_tree_from_domain(t, x, p);
    sd_simplex_barycentric(&s, p, l);
    for (int i = 0; i < SD_CORNERS; i++)
      if (l[i] < -1e-9) {
        fail("a point lies outside its leaf", c);
        break;
      }
  }
}

static int check_slice(int argc, char **argv, bool three)
{
  if (argc != (three ? 6 : 8)) {
    std::fprintf(stderr, "check_output: wrong arguments\n");
    return 2;
  }
  sd_tree_params_t lp;
  sd_tree_params_init(&lp);
  lp.channels = 1;
  lp.sample = sample_none;
  sd_tree_t *t;
  char err[512];
  if (sd_tree_load(argv[3], &lp, &t, err, sizeof err) != SD_OK) {
    std::fprintf(stderr, "check_output: %s\n", err);
    return 1;
  }
  int nfixed = three ? 1 : 2, fixed_axis[2], free_axis[3], nf = 0;
  double fixed[2];
  for (int i = 0; i < nfixed; i++) {
    fixed_axis[i] = std::atoi(argv[4 + 2 * i]);
    fixed[i] = std::strtod(argv[5 + 2 * i], nullptr);
  }
  for (int a = 0; a < SD_DIM; a++)
    if (a != fixed_axis[0] && (nfixed < 2 || a != fixed_axis[1]))
      free_axis[nf++] = a;
  const sd_tree_params_t *p = sd_tree_params(t);
  double box = 1.0;
  for (int j = 0; j < nf; j++)
    box *= p->domain_hi[free_axis[j]] - p->domain_lo[free_axis[j]];
  double sum = 0.0;
  vtkIdType ncells = 0;
  long long naux = 0;
  if (three) {
    auto r = vtkSmartPointer<vtkXMLUnstructuredGridReader>::New();
    r->SetFileName(argv[2]);
    r->Update();
    vtkUnstructuredGrid *g = r->GetOutput();
    ncells = g->GetNumberOfCells();
    auto ids = vtkSmartPointer<vtkIdList>::New();
    for (vtkIdType c = 0; c < ncells; c++) {
      if (g->GetCellType(c) != VTK_TETRA) {
        fail("a cell is not a tetrahedron", c);
        continue;
      }
      g->GetCellPoints(c, ids);
      double q[4][3];
      const double *pp[4];
      for (int k = 0; k < 4; k++)
        g->GetPoint(ids->GetId(k), q[k]), pp[k] = q[k];
      double a[3], b[3], d[3];
      for (int k = 0; k < 3; k++)
        a[k] = q[1][k] - q[0][k], b[k] = q[2][k] - q[0][k], d[k] = q[3][k] - q[0][k];
      double v = (a[0] * (b[1] * d[2] - b[2] * d[1]) - a[1] * (b[0] * d[2] - b[2] * d[0]) +
                  a[2] * (b[0] * d[1] - b[1] * d[0])) / 6.0;
      if (v <= 0.0)
        fail("a tetrahedron has no positive volume", c);
      sum += std::fabs(v);
      check_cell(t, g->GetCellData(), c, pp, 4, fixed_axis, fixed, nfixed, free_axis, &naux);
    }
  } else {
    auto r = vtkSmartPointer<vtkXMLPolyDataReader>::New();
    r->SetFileName(argv[2]);
    r->Update();
    vtkPolyData *g = r->GetOutput();
    ncells = g->GetNumberOfCells();
    auto ids = vtkSmartPointer<vtkIdList>::New();
    for (vtkIdType c = 0; c < ncells; c++) {
      g->GetCellPoints(c, ids);
      vtkIdType n = ids->GetNumberOfIds();
      std::vector<double> q((size_t)(3 * n));
      std::vector<const double *> pp;
      for (vtkIdType k = 0; k < n; k++) {
        g->GetPoint(ids->GetId(k), &q[(size_t)(3 * k)]);
        pp.push_back(&q[(size_t)(3 * k)]);
      }
      double a = 0.0;
      for (vtkIdType k = 0; k < n; k++) {
        const double *u = pp[(size_t)k], *w = pp[(size_t)((k + 1) % n)];
        a += 0.5 * (u[0] * w[1] - u[1] * w[0]);
      }
      if (a <= 0.0)
        fail("a polygon has no positive area", c);
      sum += std::fabs(a);
      check_cell(t, g->GetCellData(), c, pp.data(), (int)n, fixed_axis, fixed, nfixed, free_axis,
                 &naux);
    }
  }
  double rel = std::fabs(sum - box) / box;
  std::printf("cells %lld measure %.17g of %.17g (relative difference %.3g), aux known in %lld\n",
              (long long)ncells, sum, box, rel, naux);
  if (ncells == 0)
    fail("no cells");
  if (!(rel <= 1e-9))
    fail("the measures do not sum to the section of the box");
  sd_tree_destroy(t);
  return fails ? 1 : 0;
}

static vtkSmartPointer<vtkImageData> read_png(const char *path)
{
  auto r = vtkSmartPointer<vtkPNGReader>::New();
  if (!r->CanReadFile(path)) {
    std::fprintf(stderr, "check_output: %s is not a PNG\n", path);
    std::exit(1);
  }
  r->SetFileName(path);
  r->Update();
  vtkSmartPointer<vtkImageData> im = r->GetOutput();
  return im;
}

int main(int argc, char **argv)
{
  if (argc < 3) {
    std::fprintf(stderr, "usage: see the header of check_output.cpp\n");
    return 2;
  }
  std::string cmd = argv[1];
  if (cmd == "vtu" || cmd == "vtp")
    return check_slice(argc, argv, cmd == "vtu");
  vtkSmartPointer<vtkImageData> im = read_png(argv[2]);
  int dims[3];
  im->GetDimensions(dims);
  int nc = im->GetNumberOfScalarComponents();
  auto *px = static_cast<unsigned char *>(im->GetScalarPointer());
  long long n = (long long)dims[0] * dims[1];
  if (cmd == "red") {
    long long red = 0;
    for (long long i = 0; i < n; i++) {
      const unsigned char *q = px + i * nc;
      if (q[0] >= 200 && q[1] <= 70 && q[2] <= 70)
        red++;
    }
    std::printf("%lld\n", red);
    return 0;
  }
  if (cmd == "count" && argc >= 4) {
    for (int a = 3; a < argc; a++) {
      unsigned r, g, b;
      char tail;
      if (std::sscanf(argv[a], "%u,%u,%u%c", &r, &g, &b, &tail) != 3 || r > 255 || g > 255 ||
          b > 255) {
        std::fprintf(stderr, "check_output: bad colour '%s' (want R,G,B)\n", argv[a]);
        return 2;
      }
      long long k = 0;
      for (long long i = 0; i < n; i++) {
        const unsigned char *q = px + i * nc;
        k += q[0] == r && q[1] == g && q[2] == b;
      }
      std::printf("%s%lld", a > 3 ? " " : "", k);
    }
    std::printf("\n");
    return 0;
  }
  if (cmd == "png" && argc == 6) {
    std::map<unsigned, long long> colours;
    for (long long i = 0; i < n; i++) {
      const unsigned char *q = px + i * nc;
      colours[(unsigned)q[0] << 16 | (unsigned)q[1] << 8 | q[2]]++;
    }
    long long most = 0;
    for (auto &e : colours)
      most = std::max(most, e.second);
    std::printf("size %dx%d, %zu colours, commonest %.3f of the pixels\n", dims[0], dims[1],
                colours.size(), (double)most / (double)n);
    if (dims[0] != std::atoi(argv[3]) || dims[1] != std::atoi(argv[4]))
      fail("wrong size");
    if ((long long)colours.size() < std::atoll(argv[5]))
      fail("too few colours", (long long)colours.size());
    if ((double)most > 0.95 * (double)n)
      fail("the picture is nearly one colour");
    return fails ? 1 : 0;
  }
  std::fprintf(stderr, "check_output: unknown command '%s'\n", cmd.c_str());
  return 2;
}
