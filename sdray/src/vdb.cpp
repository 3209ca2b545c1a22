// vdb.cpp: the OpenVDB reader behind vdb.h (C++17; the rest of sdray is C).
#include "vdb.h"

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <fstream>
#include <string>

#include <openvdb/io/Stream.h>
#include <openvdb/openvdb.h>

namespace {

// More voxels than this in the active bounding box is refused (4 GiB of floats).
const double kMaxVoxels = 1024.0 * 1024.0 * 1024.0;

void
fail(char *err, std::size_t errlen, const char *path, const std::string &why)
{
  std::snprintf(err, errlen, "%s: %s", path, why.c_str());
}

// The names of the grids of a file, for "no grid named X (the file has: a, b)".
std::string
grid_names(const openvdb::GridPtrVec &grids)
{
  std::string s;
  for (const auto &g : grids) {
    if (!s.empty())
      s += ", ";
    s += "'" + g->getName() + "'";
  }
  return s.empty() ? "no grids" : s;
}

openvdb::FloatGrid::Ptr
float_grid(const openvdb::GridPtrVec &grids, const char *path, const char *name, char *err,
           std::size_t errlen)
{
  openvdb::GridBase::Ptr base;
  for (const auto &g : grids)
    if (g->getName() == name) {
      base = g;
      break;
    }
  if (!base) {
    fail(err, errlen, path,
         std::string("no grid named '") + name + "' (the file has " + grid_names(grids) + ")");
    return nullptr;
  }
  if (!base->isType<openvdb::FloatGrid>()) {
    fail(err, errlen, path,
         std::string("grid '") + name + "' holds " + base->valueType() +
             " values, not float: a density must be a float grid");
    return nullptr;
  }
  if (!base->transform().isLinear()) {
    fail(err, errlen, path,
         std::string("grid '") + name +
             "' has a non-linear (frustum) transform, which sdray cannot place");
    return nullptr;
  }
  return openvdb::gridPtrCast<openvdb::FloatGrid>(base);
}

} // namespace

extern "C" int
sdr_vdb_read(const char *path, const char *grid, const char *emission, sdr_grid_t *g, char *err,
             std::size_t errlen)
{
  std::memset(g, 0, sizeof *g);
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    fail(err, errlen, path, std::string("cannot open the VDB file: ") + std::strerror(errno));
    return -1;
  }
  // Every read past the end throws at once: OpenVDB would otherwise go on with the sizes it
  // failed to read (of a truncated file) and ask for absurd allocations.
  in.exceptions(std::ios::failbit | std::ios::badbit);
  try {
    openvdb::initialize();
    openvdb::GridPtrVecPtr grids;
    try {
      openvdb::io::Stream st(in, false);
      grids = st.getGrids();
    } catch (const openvdb::IoError &) {
      fail(err, errlen, path, "not a VDB file (or its header is damaged)");
      return -1;
    } catch (const std::ios_base::failure &) {
      fail(err, errlen, path, "corrupt or truncated VDB file (it ends too soon)");
      return -1;
    }
    if (!grids)
      grids = std::make_shared<openvdb::GridPtrVec>();
    openvdb::FloatGrid::Ptr d = float_grid(*grids, path, grid, err, errlen);
    if (!d)
      return -1;
    openvdb::FloatGrid::Ptr e;
    if (emission) {
      e = float_grid(*grids, path, emission, err, errlen);
      if (!e)
        return -1;
      if (e->transform() != d->transform()) {
        fail(err, errlen, path,
             std::string("grids '") + grid + "' and '" + emission + "' have different transforms");
        return -1;
      }
    }
    const openvdb::CoordBBox bb = d->evalActiveVoxelBoundingBox();
    if (bb.empty()) {
      fail(err, errlen, path, std::string("grid '") + grid + "' has no active voxels");
      return -1;
    }
    const openvdb::Coord lo = bb.min(), dim = bb.dim();
    const double n = double(dim.x()) * dim.y() * dim.z();
    if (n > kMaxVoxels) {
      fail(err, errlen, path,
           std::string("grid '") + grid + "' spans " + std::to_string(dim.x()) + "x" +
               std::to_string(dim.y()) + "x" + std::to_string(dim.z()) +
               " voxels: too large (max 2^30)");
      return -1;
    }
    const std::size_t count = std::size_t(n);
    g->data = static_cast<float *>(std::malloc(count * sizeof(float)));
    if (e)
      g->emission = static_cast<float *>(std::malloc(count * sizeof(float)));
    if (!g->data || (e && !g->emission)) {
      std::free(g->data);
      std::free(g->emission);
      std::memset(g, 0, sizeof *g);
      fail(err, errlen, path, "out of memory for the grid");
      return -1;
    }
    g->nx = dim.x(), g->ny = dim.y(), g->nz = dim.z();
    g->i0 = lo.x(), g->j0 = lo.y(), g->k0 = lo.z();
    openvdb::FloatGrid::ConstAccessor da = d->getConstAccessor();
    std::size_t i = 0;
    for (int z = 0; z < g->nz; ++z)
      for (int y = 0; y < g->ny; ++y)
        for (int x = 0; x < g->nx; ++x, ++i) {
          const openvdb::Coord c(lo.x() + x, lo.y() + y, lo.z() + z);
          g->data[i] = da.getValue(c);
        }
    if (e) {
      openvdb::FloatGrid::ConstAccessor ea = e->getConstAccessor();
      i = 0;
      for (int z = 0; z < g->nz; ++z)
        for (int y = 0; y < g->ny; ++y)
          for (int x = 0; x < g->nx; ++x, ++i)
            g->emission[i] = ea.getValue(openvdb::Coord(lo.x() + x, lo.y() + y, lo.z() + z));
    }
    // index -> world: OpenVDB applies its 4x4 matrix to row vectors (translation in row 3)
    const openvdb::math::Mat4d m = d->transform().baseMap()->getAffineMap()->getMat4();
    const openvdb::math::Mat4d w = m.inverse();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        g->index_to_world.m[r][c] = m(c, r);
        g->index_to_world.inv_m[r][c] = w(c, r);
      }
      g->index_to_world.c[r] = m(3, r);
      g->index_to_world.inv_c[r] = w(3, r);
    }
    return 0;
  } catch (const std::exception &x) {
    std::free(g->data);
    std::free(g->emission);
    std::memset(g, 0, sizeof *g);
    fail(err, errlen, path, std::string("corrupt or truncated VDB file (") + x.what() + ")");
    return -1;
  } catch (...) {
    std::free(g->data);
    std::free(g->emission);
    std::memset(g, 0, sizeof *g);
    fail(err, errlen, path, "corrupt or truncated VDB file");
    return -1;
  }
}
