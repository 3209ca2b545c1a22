// gen_grids.cpp: density files of known fields for sdray's tests and scenes (OpenVDB .vdb and
// POV-Ray .df3).
//
//   gen_grids FIELD N OUT [options]
//     FIELD   constant  the value 0.5 everywhere
//             ramp      x across the box (0 at its min x face, 1 at its max)
//             sphere    POV-Ray's spherical pattern about the box centre: 1 - r / (half size)
//             smoke     sdray's `smoke` pattern (smoothstep of fBm; --frequency, --octaves,
//                       --smokevary) at each voxel centre, as the renderer evaluates it
//     N       voxels per axis (1..1024)
//     OUT     NAME.vdb (a float grid "density", placed by its transform in the box) or NAME.df3
//             (16-bit; the box is POV-Ray's unit cube, voxel i at i / N)
//   options:
//     --box X0,Y0,Z0,X1,Y1,Z1   the box the grid fills (default 0,0,0,1,1,1; VDB only)
//     --emission                VDB: a second float grid "temperature" = 1 - density
//     --vec3                    VDB: write "density" as a Vec3f grid (for the wrong-type test)
//     --frequency F --octaves K --smokevary V   the smoke's parameters (0.08, 3, 2)
// Values below 1e-6 are left inactive (the background, 0), so a sparse field stays sparse.
// Exit 0, or 1 with "gen_grids: error: ..." on stderr.
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>

extern "C" {
#include "noise.h"
}

namespace {

struct params {
  std::string field, out;
  int n = 32;
  double box[6] = {0, 0, 0, 1, 1, 1};
  bool emission = false, vec3 = false;
  double frequency = 0.08, smokevary = 2.0;
  int octaves = 3;
};

int usage(const char *why)
{
  std::fprintf(stderr, "gen_grids: error: %s\nusage: gen_grids constant|ramp|sphere|smoke N "
                       "OUT.vdb|OUT.df3 [--box X0,Y0,Z0,X1,Y1,Z1] [--emission] [--vec3] "
                       "[--frequency F] [--octaves K] [--smokevary V]\n",
               why);
  return 1;
}

// The field at the world point p (the unit position u in the box for the analytic fields).
double field(const params &a, const double u[3], const double p[3])
{
  if (a.field == "constant") return 0.5;
  if (a.field == "ramp") return u[0];
  if (a.field == "sphere") {
    double r = std::sqrt((u[0] - 0.5) * (u[0] - 0.5) + (u[1] - 0.5) * (u[1] - 0.5) +
                         (u[2] - 0.5) * (u[2] - 0.5)) / 0.5;
    return r > 1.0 ? 0.0 : 1.0 - r;
  }
  // smoke: sdray's pattern (pattern.c): smoothstep(-1, 1, smokevary * fBm(frequency * p))
  double f = a.frequency;
  double v = sdr_fbm(f * p[0], f * p[1], f * p[2], 0, a.octaves, 2.0, 0.5);
  return sdr_smoothstep(-1.0, 1.0, a.smokevary * v);
}

int write_df3(const params &a)
{
  const int n = a.n;
  std::FILE *f = std::fopen(a.out.c_str(), "wb");
  if (!f) {
    std::fprintf(stderr, "gen_grids: error: %s: %s\n", a.out.c_str(), std::strerror(errno));
    return 1;
  }
  unsigned char h[6] = {(unsigned char)(n >> 8), (unsigned char)n, (unsigned char)(n >> 8),
                        (unsigned char)n,        (unsigned char)(n >> 8), (unsigned char)n};
  std::fwrite(h, 1, 6, f);
  for (int z = 0; z < n; z++)
    for (int y = 0; y < n; y++)
      for (int x = 0; x < n; x++) {
        // POV-Ray's df3: voxel i sits at i / n of the unit cube
        double u[3] = {double(x) / n, double(y) / n, double(z) / n};
        double v = field(a, u, u);
        long q = std::lround(65535.0 * (v < 0 ? 0 : v > 1 ? 1 : v));
        unsigned char b[2] = {(unsigned char)(q >> 8), (unsigned char)q};
        std::fwrite(b, 1, 2, f);
      }
  if (std::fclose(f) != 0) {
    std::fprintf(stderr, "gen_grids: error: %s: write failed\n", a.out.c_str());
    return 1;
  }
  return 0;
}

int write_vdb(const params &a)
{
  openvdb::initialize();
  const int n = a.n;
  const double vs[3] = {(a.box[3] - a.box[0]) / n, (a.box[4] - a.box[1]) / n,
                        (a.box[5] - a.box[2]) / n};
  // index (i, j, k) is the centre of voxel i: world = box min + (i + 1/2) * voxel size
  openvdb::math::Mat4d m = openvdb::math::Mat4d::identity();
  m.setToScale(openvdb::Vec3d(vs[0], vs[1], vs[2]));
  m.setTranslation(openvdb::Vec3d(a.box[0] + 0.5 * vs[0], a.box[1] + 0.5 * vs[1],
                                  a.box[2] + 0.5 * vs[2]));
  openvdb::math::Transform::Ptr xf = openvdb::math::Transform::createLinearTransform(m);
  openvdb::GridPtrVec grids;
  openvdb::FloatGrid::Ptr d = openvdb::FloatGrid::create(0.0f), t;
  openvdb::Vec3SGrid::Ptr dv = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
  if (a.emission) t = openvdb::FloatGrid::create(0.0f);
  openvdb::FloatGrid::Accessor da = d->getAccessor();
  openvdb::Vec3SGrid::Accessor va = dv->getAccessor();
  for (int z = 0; z < n; z++)
    for (int y = 0; y < n; y++)
      for (int x = 0; x < n; x++) {
        double u[3] = {(x + 0.5) / n, (y + 0.5) / n, (z + 0.5) / n};
        double p[3] = {a.box[0] + u[0] * (a.box[3] - a.box[0]),
                       a.box[1] + u[1] * (a.box[4] - a.box[1]),
                       a.box[2] + u[2] * (a.box[5] - a.box[2])};
        double v = field(a, u, p);
        if (!(v > 1e-6)) continue;
        const openvdb::Coord c(x, y, z);
        if (a.vec3)
          va.setValue(c, openvdb::Vec3s(float(v)));
        else
          da.setValue(c, float(v));
        if (t) t->getAccessor().setValue(c, float(1.0 - v));
      }
  if (a.vec3) {
    dv->setName("density");
    dv->setTransform(xf);
    grids.push_back(dv);
  } else {
    d->setName("density");
    d->setTransform(xf);
    grids.push_back(d);
  }
  if (t) {
    t->setName("temperature");
    t->setTransform(xf->copy());
    grids.push_back(t);
  }
  try {
    openvdb::io::File f(a.out);
    f.write(grids);
    f.close();
  } catch (const std::exception &e) {
    std::fprintf(stderr, "gen_grids: error: %s: %s\n", a.out.c_str(), e.what());
    return 1;
  }
  return 0;
}

}  // namespace

int main(int argc, char **argv)
{
  params a;
  if (argc < 4) return usage("missing arguments");
  a.field = argv[1];
  a.n = std::atoi(argv[2]);
  a.out = argv[3];
  if (a.field != "constant" && a.field != "ramp" && a.field != "sphere" && a.field != "smoke")
    return usage("unknown field");
  if (a.n < 1 || a.n > 1024) return usage("N must be in 1..1024");
  for (int i = 4; i < argc; i++) {
    std::string o = argv[i];
    if (o == "--emission") {
      a.emission = true;
    } else if (o == "--vec3") {
      a.vec3 = true;
    } else if (o == "--box" && i + 1 < argc) {
      if (std::sscanf(argv[++i], "%lf,%lf,%lf,%lf,%lf,%lf", &a.box[0], &a.box[1], &a.box[2],
                      &a.box[3], &a.box[4], &a.box[5]) != 6)
        return usage("--box needs 6 numbers");
    } else if (o == "--frequency" && i + 1 < argc) {
      a.frequency = std::atof(argv[++i]);
    } else if (o == "--octaves" && i + 1 < argc) {
      a.octaves = std::atoi(argv[++i]);
    } else if (o == "--smokevary" && i + 1 < argc) {
      a.smokevary = std::atof(argv[++i]);
    } else {
      return usage(("unknown option " + o).c_str());
    }
  }
  const size_t dot = a.out.rfind('.');
  const std::string ext = dot == std::string::npos ? "" : a.out.substr(dot);
  if (ext == ".df3") return write_df3(a);
  if (ext == ".vdb") return write_vdb(a);
  return usage("OUT must end in .vdb or .df3");
}
