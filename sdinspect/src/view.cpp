/* view.cpp: datasets, files and offscreen pictures of a slice (see view.h). */
#include "view.h"

#include "fileio.h"

#include <vtkActor.h>
#include <vtkAutoInit.h>
#include <vtkCamera.h>
#include <vtkCellArray.h>
#include <vtkCellData.h>
#include <vtkCubeAxesActor.h>
#include <vtkDataSetMapper.h>
#include <vtkDoubleArray.h>
#include <vtkFloatArray.h>
#include <vtkIntArray.h>
#include <vtkLookupTable.h>
#include <vtkPNGWriter.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkPolyDataMapper.h>
#include <vtkProperty.h>
#include <vtkRenderWindow.h>
#include <vtkRenderer.h>
#include <vtkScalarBarActor.h>
#include <vtkSmartPointer.h>
#include <vtkTextActor.h>
#include <vtkTextProperty.h>
#include <vtkTypeInt64Array.h>
#include <vtkUnsignedCharArray.h>
#include <vtkUnstructuredGrid.h>
#include <vtkWindowToImageFilter.h>
#include <vtkXMLPolyDataWriter.h>
#include <vtkXMLUnstructuredGridWriter.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <cstdio>
#include <functional>
#include <unistd.h>

/* The object factories a plain Makefile build must register itself (docs/building.md, "VTK"). */
VTK_MODULE_INIT(vtkRenderingOpenGL2);
VTK_MODULE_INIT(vtkInteractionStyle);
VTK_MODULE_INIT(vtkRenderingFreeType);
VTK_MODULE_INIT(vtkRenderingContextOpenGL2);

namespace sdi {

const char *const field_names[] = {"depth",   "error", "final",   "cracked",
                                   "queries", "color", "opacity", "aux"};
const int field_count = 8;

bool field_known(const std::string &name)
{
  for (int i = 0; i < field_count; i++)
    if (name == field_names[i])
      return true;
  return false;
}

namespace {

template <class T> using ptr = vtkSmartPointer<T>;
template <class T> ptr<T> make() { return ptr<T>::New(); }

/* The value of field f for a leaf; NaN where the leaf has none (e(S) not evaluated, no aux). */
double field_value(const leaf_section &c, int f)
{
  switch (f) {
  case 0: return c.level;
  case 1: return c.error < 0.0f ? NAN : c.error;
  case 2: return (c.flags & SD_NODE_FINAL) ? 1.0 : 0.0;
  case 3: return c.cracked;
  case 4: return c.queries;
  case 5: return c.color;
  case 6: return c.opacity;
  default: return c.aux;
  }
}

/* The cells of s that pass keep, as an unstructured grid (3D slices: tetrahedra) or polygons
 * (2D slices), with one cell array per field and the leaf key. */
ptr<vtkDataSet> make_dataset(const slice &s, const std::function<bool(const leaf_section &)> &keep)
{
  auto pts = make<vtkPoints>();
  pts->SetDataTypeToDouble(); /* exact coordinates in the files */
  auto key = make<vtkTypeInt64Array>();
  key->SetName("leaf_key");
  auto depth = make<vtkIntArray>();
  depth->SetName("depth");
  auto fin = make<vtkIntArray>();
  fin->SetName("final");
  auto cr = make<vtkIntArray>();
  cr->SetName("cracked");
  auto q = make<vtkIntArray>();
  q->SetName("queries");
  auto err = make<vtkDoubleArray>();
  err->SetName("error");
  auto col = make<vtkDoubleArray>();
  col->SetName("color");
  auto opa = make<vtkDoubleArray>();
  opa->SetName("opacity");
  auto aux = make<vtkDoubleArray>();
  aux->SetName("aux");
  auto cells = make<vtkCellArray>();
  auto add_fields = [&](const leaf_section &c) {
    key->InsertNextValue((vtkTypeInt64)c.key);
    depth->InsertNextValue(c.level);
    fin->InsertNextValue((c.flags & SD_NODE_FINAL) ? 1 : 0);
    cr->InsertNextValue(c.cracked);
    q->InsertNextValue((int)std::min(c.queries, 2147483647u));
    err->InsertNextValue(field_value(c, 1));
    col->InsertNextValue(c.color);
    opa->InsertNextValue(c.opacity);
    aux->InsertNextValue(c.aux);
  };
  for (const leaf_section &c : s.cells) {
    if (!keep(c))
      continue;
    if (s.dim == 3) {
      for (size_t k = 0; k + 3 < c.pts.size(); k += 4) {
        vtkIdType ids[4];
        for (int i = 0; i < 4; i++)
          ids[i] = pts->InsertNextPoint(c.pts[k + i].data());
        cells->InsertNextCell(4, ids);
        add_fields(c);
      }
    } else {
      std::vector<vtkIdType> ids;
      for (const point3 &p : c.pts)
        ids.push_back(pts->InsertNextPoint(p.data()));
      cells->InsertNextCell((vtkIdType)ids.size(), ids.data());
      add_fields(c);
    }
  }
  ptr<vtkDataSet> ds;
  if (s.dim == 3) {
    auto ug = make<vtkUnstructuredGrid>();
    ug->SetPoints(pts);
    ug->SetCells(VTK_TETRA, cells);
    ds = ug;
  } else {
    auto pd = make<vtkPolyData>();
    pd->SetPoints(pts);
    pd->SetPolys(cells);
    ds = pd;
  }
  vtkCellData *cd = ds->GetCellData();
  for (vtkDataArray *a :
       std::initializer_list<vtkDataArray *>{key, depth, err, fin, cr, q, col, opa, aux})
    cd->AddArray(a);
  return ds;
}

/* The finite range of field f over the slice (a tiny span around a constant). */
void field_range(const slice &s, int f, double r[2])
{
  r[0] = HUGE_VAL, r[1] = -HUGE_VAL;
  for (const leaf_section &c : s.cells) {
    double v = field_value(c, f);
    if (std::isfinite(v))
      r[0] = std::min(r[0], v), r[1] = std::max(r[1], v);
  }
  if (r[0] > r[1])
    r[0] = 0.0, r[1] = 1.0;
  if (r[1] - r[0] < 1e-12) /* one value: a range above it (never below 0 for an error) */
    r[1] = r[0] + (r[0] != 0.0 ? std::fabs(r[0]) : 1.0);
}

int field_index(const std::string &name)
{
  for (int i = 0; i < field_count; i++)
    if (name == field_names[i])
      return i;
  return 0;
}

/* Write bytes a VTK writer made in memory with sdray's atomic writer (fileio.h): a temporary
 * beside the target, renamed into place only when complete, and never a device, FIFO or a link
 * to one. A file written by VTK itself is neither: its writer opens the name, truncates it and
 * leaves half a file when the disk fills or the size limit is reached. */
bool write_bytes(const std::string &path, const void *data, size_t n, std::string &err)
{
  char msg[1024];
  if (sdr_file_write_atomic(path.c_str(), data, n, msg, sizeof msg) != 0) {
    err = msg;
    return false;
  }
  return true;
}

/* Refuse an output that cannot be written before the (possibly slow) work that makes it. */
bool probe(const std::string &path, std::string &err)
{
  char msg[1024];
  if (sdr_file_check_writable(path.c_str(), msg, sizeof msg) != 0) {
    err = msg;
    return false;
  }
  return true;
}

}  // namespace

/* ASCII, or binary appended raw data compressed with zlib. */
static void set_format(vtkXMLWriter *w, bool ascii)
{
  if (ascii) {
    w->SetDataModeToAscii();
    return;
  }
  w->SetDataModeToAppended();
  w->EncodeAppendedDataOff();
  w->SetCompressorTypeToZLib();
}

bool slice_write(const slice &s, const std::string &path, bool ascii, std::string &err)
{
  if (!probe(path, err))
    return false;
  auto ds = make_dataset(s, [](const leaf_section &) { return true; });
  int ok;
  std::string text;
  if (s.dim == 3) {
    auto w = make<vtkXMLUnstructuredGridWriter>();
    w->SetInputData(ds);
    set_format(w, ascii);
    w->WriteToOutputStringOn();
    ok = w->Write();
    if (ok == 1)
      text = w->GetOutputString();
  } else {
    auto w = make<vtkXMLPolyDataWriter>();
    w->SetInputData(ds);
    set_format(w, ascii);
    w->WriteToOutputStringOn();
    ok = w->Write();
    if (ok == 1)
      text = w->GetOutputString();
  }
  if (ok != 1 || text.empty()) {
    err = "cannot write " + path + ": the VTK writer failed (out of memory?)";
    return false;
  }
  return write_bytes(path, text.data(), text.size(), err);
}

void scene_fill(vtkRenderer *r, const slice &all, const view_opts &o)
{
  r->RemoveAllViewProps();
  r->SetBackground(0.11, 0.12, 0.16);
  slice filtered;
  const bool cut = o.cutaway && all.dim == 3, filter = o.queried_only || cut;
  if (filter) {
    filtered.dim = all.dim;
    std::copy(all.free_axis, all.free_axis + 3, filtered.free_axis);
    filtered.box_measure = all.box_measure;
    auto wanted = [&](const leaf_section &c) { return !o.queried_only || c.queries > 0; };
    /* the cutaway removes the cells whose centroid lies in the octant nearest the camera
     * (above the middle in all three axes), so that the inside shows */
    double lo[3] = {HUGE_VAL, HUGE_VAL, HUGE_VAL}, hi[3] = {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL};
    for (const leaf_section &c : all.cells)
      if (wanted(c))
        for (const point3 &p : c.pts)
          for (int k = 0; k < 3; k++)
            lo[k] = std::min(lo[k], p[k]), hi[k] = std::max(hi[k], p[k]);
    for (const leaf_section &c : all.cells) {
      if (!wanted(c) || c.pts.empty())
        continue;
      int above = 0;
      for (int k = 0; k < 3; k++) {
        double m = 0.0;
        for (const point3 &p : c.pts)
          m += p[k] / (double)c.pts.size();
        above += m > 0.5 * (lo[k] + hi[k]);
      }
      if (!cut || above < 3)
        filtered.cells.push_back(c);
    }
  }
  const slice &s = filter ? filtered : all;
  double bounds[6] = {HUGE_VAL, -HUGE_VAL, HUGE_VAL, -HUGE_VAL, 0, 0};
  for (const leaf_section &c : s.cells)
    for (const point3 &p : c.pts)
      for (int k = 0; k < 3; k++)
        bounds[2 * k] = std::min(bounds[2 * k], p[k]),
                   bounds[2 * k + 1] = std::max(bounds[2 * k + 1], p[k]);
  if (filter && !o.queried_only)
    filtered.hanging = all.hanging;
  else if (o.queried_only) /* the hanging vertices within what is drawn */
    for (const point3 &p : all.hanging) {
      bool in = true;
      for (int k = 0; k < s.dim; k++)
        in = in && p[k] >= bounds[2 * k] && p[k] <= bounds[2 * k + 1];
      if (in)
        filtered.hanging.push_back(p);
    }
  if (s.cells.empty())
    for (int k = 0; k < 6; k++)
      bounds[k] = (k & 1) ? 1.0 : 0.0;
  /* Leaves deep in the tree are slivers thousands of times longer than wide: when the drawn
   * extents differ by more than 10x, each axis is scaled to the same length (the axes' labels
   * keep the true coordinates) and the caption says so. */
  double scale[3] = {1.0, 1.0, 1.0}, longest = 0.0, shortest = HUGE_VAL;
  for (int k = 0; k < s.dim; k++) {
    double e = bounds[2 * k + 1] - bounds[2 * k];
    longest = std::max(longest, e), shortest = std::min(shortest, e);
  }
  const bool stretch = o.stretch || (shortest > 0.0 && longest > 10.0 * shortest);
  if (stretch)
    for (int k = 0; k < s.dim; k++)
      scale[k] =
          bounds[2 * k + 1] > bounds[2 * k] ? longest / (bounds[2 * k + 1] - bounds[2 * k]) : 1.0;
  double shown[6];
  for (int k = 0; k < 6; k++)
    shown[k] = bounds[k] * scale[k / 2];
  auto add = [&](vtkActor *a) {
    a->SetScale(scale);
    r->AddActor(a);
  };

  /* A note under the caption: what the colours that the scalar bar does not show mean (grey). */
  std::string legend;
  if (!o.cracks) {
    int f = field_index(o.field);
    double range[2];
    field_range(s, f, range);
    size_t unknown = 0;
    for (const leaf_section &c : s.cells)
      unknown += !std::isfinite(field_value(c, f));
    auto lut = make<vtkLookupTable>();
    lut->SetHueRange(0.667, 0.0); /* blue (low) to red (high) */
    lut->SetNumberOfTableValues(256);
    lut->SetTableRange(range);
    lut->SetNanColor(0.45, 0.45, 0.45, 1.0);
    lut->Build();
    auto mapper = make<vtkDataSetMapper>();
    mapper->SetInputData(make_dataset(s, [](const leaf_section &) { return true; }));
    mapper->SetScalarModeToUseCellFieldData();
    mapper->SelectColorArray(field_names[f]);
    mapper->SetLookupTable(lut);
    mapper->SetScalarRange(range);
    mapper->ScalarVisibilityOn();
    mapper->InterpolateScalarsBeforeMappingOff();
    auto actor = make<vtkActor>();
    actor->SetMapper(mapper);
    actor->GetProperty()->SetEdgeVisibility(s.dim == 2 || s.cells.size() < 3000);
    actor->GetProperty()->SetEdgeColor(0.1, 0.1, 0.1);
    add(actor);
    auto bar = make<vtkScalarBarActor>();
    bar->SetLookupTable(lut);
    bar->SetTitle(field_names[f]);
    bar->SetNumberOfLabels(5);
    bar->SetMaximumWidthInPixels(90);
    bar->GetPositionCoordinate()->SetValue(0.88, 0.1);
    bar->SetWidth(0.1);
    bar->SetHeight(0.8);
    if (unknown < s.cells.size()) /* a bar over nothing would suggest values that are not there */
      r->AddActor2D(bar);
    if (unknown > 0) {
      const char *why = f == 1   ? "e(S) not evaluated (no query reached the leaf)"
                        : f == 7 ? "no error measured (no compared ray)"
                                 : "no value";
      legend = "grey: " + std::string(why) + "\n" + std::to_string(unknown) + " of " +
               std::to_string(s.cells.size()) + " leaves in this slice";
      if (unknown == s.cells.size())
        legend += ": all of them";
    }
  } else {
    legend = "red: cracked final leaf (a hanging vertex)\n"
             "grey: the other leaves\nyellow dots: hanging vertices";
    /* The crack view: sound leaves grey (translucent in 3D, so that cracked ones inside show),
     * cracked leaves in unlit red, hanging vertices as yellow spheres. */
    auto rest = make<vtkDataSetMapper>();
    rest->SetInputData(make_dataset(s, [](const leaf_section &c) { return !c.cracked; }));
    rest->ScalarVisibilityOff();
    auto ra = make<vtkActor>();
    ra->SetMapper(rest);
    ra->GetProperty()->SetColor(0.62, 0.64, 0.68);
    ra->GetProperty()->SetOpacity(s.dim == 3 ? 0.12 : 1.0);
    ra->GetProperty()->SetEdgeVisibility(s.dim == 2);
    ra->GetProperty()->SetEdgeColor(0.3, 0.3, 0.32);
    add(ra);
    auto bad = make<vtkDataSetMapper>();
    bad->SetInputData(make_dataset(s, [](const leaf_section &c) { return c.cracked != 0; }));
    bad->ScalarVisibilityOff();
    auto ba = make<vtkActor>();
    ba->SetMapper(bad);
    ba->GetProperty()->SetColor(1.0, 0.0, 0.0);
    ba->GetProperty()->SetAmbient(1.0);
    ba->GetProperty()->SetDiffuse(0.0);
    ba->GetProperty()->SetSpecular(0.0);
    ba->GetProperty()->SetEdgeVisibility(s.dim == 2);
    ba->GetProperty()->SetEdgeColor(0.45, 0.0, 0.0);
    add(ba);
    auto gp = make<vtkPoints>();
    auto gv = make<vtkCellArray>();
    for (const point3 &p : s.hanging) {
      vtkIdType id = gp->InsertNextPoint(p.data());
      gv->InsertNextCell(1, &id);
    }
    auto gpd = make<vtkPolyData>();
    gpd->SetPoints(gp);
    gpd->SetVerts(gv);
    auto gm = make<vtkPolyDataMapper>();
    gm->SetInputData(gpd);
    auto ga = make<vtkActor>();
    ga->SetMapper(gm);
    ga->GetProperty()->SetColor(1.0, 0.9, 0.1);
    ga->GetProperty()->SetPointSize(7.0f);
    ga->GetProperty()->SetRenderPointsAsSpheres(true);
    ga->GetProperty()->SetAmbient(1.0);
    ga->GetProperty()->SetDiffuse(0.0);
    add(ga);
  }

  auto axes = make<vtkCubeAxesActor>();
  axes->SetBounds(shown);
  axes->SetXAxisRange(bounds[0], bounds[1]);
  axes->SetYAxisRange(bounds[2], bounds[3]);
  axes->SetZAxisRange(bounds[4], bounds[5]);
  axes->SetCamera(r->GetActiveCamera());
  const char *titles[3] = {"", "", ""};
  std::string t[3];
  for (int k = 0; k < s.dim; k++) {
    t[k] = "x" + std::to_string(s.free_axis[k]);
    titles[k] = t[k].c_str();
  }
  axes->SetXTitle(titles[0]);
  axes->SetYTitle(titles[1]);
  axes->SetZTitle(titles[2]);
  if (s.dim == 2)
    axes->ZAxisVisibilityOff();
  axes->SetFlyModeToOuterEdges();
  axes->SetXLabelFormat("%.4g");
  axes->SetYLabelFormat("%.4g");
  axes->SetZLabelFormat("%.4g");
  for (int k = 0; k < 3; k++) {
    axes->GetTitleTextProperty(k)->SetColor(0.9, 0.9, 0.9);
    axes->GetLabelTextProperty(k)->SetColor(0.9, 0.9, 0.9);
  }
  r->AddActor(axes);

  if (!legend.empty()) {
    auto note = make<vtkTextActor>();
    note->SetInput(legend.c_str());
    note->GetTextProperty()->SetFontSize(13);
    note->GetTextProperty()->SetColor(0.8, 0.8, 0.8);
    note->GetTextProperty()->SetVerticalJustificationToTop();
    note->GetPositionCoordinate()->SetCoordinateSystemToNormalizedViewport();
    note->GetPositionCoordinate()->SetValue(0.01, 0.94);
    r->AddActor2D(note);
  }

  auto text = make<vtkTextActor>();
  text->SetInput((o.caption + (stretch ? "   (axes stretched)" : "")).c_str());
  text->GetTextProperty()->SetFontSize(15);
  text->GetTextProperty()->SetColor(0.95, 0.95, 0.95);
  text->GetTextProperty()->SetVerticalJustificationToTop();
  text->GetPositionCoordinate()->SetCoordinateSystemToNormalizedViewport();
  text->GetPositionCoordinate()->SetValue(0.01, 0.985);
  r->AddActor2D(text);

  vtkCamera *cam = r->GetActiveCamera();
  double c[3] = {(shown[0] + shown[1]) / 2, (shown[2] + shown[3]) / 2, (shown[4] + shown[5]) / 2};
  if (o.zoom != 1.0) {
    /* zoom towards where the queries went: the query-weighted mean of the cells' corners */
    double w = 0.0, m[3] = {0, 0, 0};
    for (const leaf_section &cell : s.cells)
      for (const point3 &p : cell.pts)
        for (int k = 0; k < 3; k++)
          m[k] += cell.queries * p[k] * scale[k] / (double)cell.pts.size();
    for (const leaf_section &cell : s.cells)
      w += cell.queries;
    if (w > 0.0)
      for (int k = 0; k < 3; k++)
        c[k] = m[k] / w;
  }
  cam->SetFocalPoint(c);
  cam->SetViewUp(0, 1, 0);
  cam->SetPosition(c[0], c[1], c[2] + 10.0);
  if (s.dim == 3) {
    cam->Azimuth(35.0);
    cam->Elevation(25.0);
    cam->OrthogonalizeViewUp();
  }
  r->ResetCamera(shown);
  if (o.zoom != 1.0) {
    double pos[3], fp[3];
    cam->GetPosition(pos);
    cam->GetFocalPoint(fp);
    cam->SetFocalPoint(c);
    cam->SetPosition(c[0] + pos[0] - fp[0], c[1] + pos[1] - fp[1], c[2] + pos[2] - fp[2]);
  }
  cam->Zoom((s.dim == 3 ? 0.9 : 0.95) * o.zoom);
  r->ResetCameraClippingRange();
}

bool window_png(void *vtk_render_window, const std::string &path, std::string &err)
{
  auto *win = static_cast<vtkRenderWindow *>(vtk_render_window);
  auto grab = make<vtkWindowToImageFilter>();
  grab->SetInput(win);
  grab->SetInputBufferTypeToRGB();
  grab->ReadFrontBufferOff();
  grab->Update();
  if (!probe(path, err))
    return false;
  auto w = make<vtkPNGWriter>();
  w->SetInputConnection(grab->GetOutputPort());
  w->WriteToMemoryOn();
  w->Write();
  vtkUnsignedCharArray *png = w->GetResult();
  if (w->GetErrorCode() != 0 || png == nullptr || png->GetNumberOfValues() == 0) {
    err = "cannot write " + path + ": the PNG encoder failed";
    return false;
  }
  return write_bytes(path, png->GetPointer(0), (size_t)png->GetNumberOfValues(), err);
}

bool slice_render_png(const slice &s, const view_opts &o, const std::string &path, std::string &err)
{
  auto r = make<vtkRenderer>();
  auto win = make<vtkRenderWindow>();
  win->SetOffScreenRendering(1);
  win->SetMultiSamples(0);
  win->SetSize(o.width, o.height);
  win->AddRenderer(r);
  if (o.cracks && s.dim == 3) {
    r->SetUseDepthPeeling(1); /* the translucent sound leaves over the red cracked ones */
    win->SetAlphaBitPlanes(1);
  }
  scene_fill(r, s, o);
  win->Render();
  return window_png(win.Get(), path, err);
}

}  // namespace sdi
