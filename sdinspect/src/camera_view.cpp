/* camera_view.cpp: the view from the camera drawn with VTK (see camera.h): the pixel map as a
 * vtkImageData of per-pixel colours in a vtkImageActor (nearest neighbour, unlit, so each map
 * pixel keeps its exact colour), a scalar bar or a legend in a side panel, a caption. */
#include "camera.h"
#include "view.h"

#include <vtkActor2D.h>
#include <vtkCallbackCommand.h>
#include <vtkCamera.h>
#include <vtkCellArray.h>
#include <vtkCellData.h>
#include <vtkCommand.h>
#include <vtkImageActor.h>
#include <vtkImageData.h>
#include <vtkImageMapper3D.h>
#include <vtkImageProperty.h>
#include <vtkInteractorStyleRubberBand2D.h>
#include <vtkLookupTable.h>
#include <vtkPointData.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkPolyDataMapper2D.h>
#include <vtkProperty2D.h>
#include <vtkRenderWindow.h>
#include <vtkRenderWindowInteractor.h>
#include <vtkRenderer.h>
#include <vtkScalarBarActor.h>
#include <vtkSmartPointer.h>
#include <vtkTextActor.h>
#include <vtkTextProperty.h>
#include <vtkUnsignedCharArray.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace sdi {

namespace {

template <class T> using ptr = vtkSmartPointer<T>;
template <class T> ptr<T> make() { return ptr<T>::New(); }

struct rgb {
  unsigned char r, g, b;
};

/* The fixed colours. The overlay is pure magenta: no colouring produces it (the leaf hues
 * have saturation <= 0.75, the scalar maps run from blue over green to red). */
const rgb overlay_rgb = {255, 0, 255};
const rgb other_tree_rgb = {128, 128, 128};       /* answered by another plane pair's tree */
const rgb no_value_rgb = {48, 50, 58};            /* no leaf (marched, no media) or error unknown */
const rgb kind_rgb[CAM_KINDS] = {no_value_rgb,    /* no media */
                                 {70, 150, 230},  /* interpolated */
                                 {240, 160, 40},  /* depth stop */
                                 {230, 220, 60},  /* not final */
                                 {60, 190, 90},   /* eye inside */
                                 {170, 110, 70},  /* clipped */
                                 {200, 60, 60},   /* resolution limit */
                                 other_tree_rgb}; /* other tree */
const int panel_px = 180, caption_px = 46;

/* A distinct, stable colour per leaf key: a 64-bit mix of the key to hue, saturation 0.45..0.75
 * and value 0.7..0.95, so neighbouring leaves (keys differing in a few bits) differ visibly. */
rgb leaf_rgb(uint64_t key)
{
  uint64_t x = key + 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  x ^= x >> 31;
  double h = (double)(x & 0xffff) / 65536.0 * 6.0;
  double s = 0.45 + 0.30 * (double)((x >> 16) & 0xff) / 255.0;
  double v = 0.70 + 0.25 * (double)((x >> 24) & 0xff) / 255.0;
  int i = (int)h;
  double f = h - i, p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
  double c[6][3] = {{v, t, p}, {q, v, p}, {p, v, t}, {p, q, v}, {t, p, v}, {v, p, q}};
  const double *o = c[i % 6];
  return {(unsigned char)std::lround(255 * o[0]), (unsigned char)std::lround(255 * o[1]),
          (unsigned char)std::lround(255 * o[2])};
}

rgb lut_rgb(vtkLookupTable *lut, double v)
{
  double c[3];
  lut->GetColor(v, c);
  return {(unsigned char)std::lround(255 * c[0]), (unsigned char)std::lround(255 * c[1]),
          (unsigned char)std::lround(255 * c[2])};
}

/* The scalar range of a colouring: depth over the leaves' levels, error from 0 to the 99th
 * percentile of the measured errors (a few large ones would leave everything else blue; the
 * bar's title says when the top is clamped). */
void coloring_range(const camera_map &m, bool depth, double r[2], bool &clamped)
{
  clamped = false;
  if (depth) {
    r[0] = m.counts.level_min, r[1] = m.counts.level_max;
  } else {
    std::vector<float> e;
    for (const camera_pixel &p : m.px)
      if (p.kind != CAM_OTHER_TREE && std::isfinite(p.err))
        e.push_back(p.err);
    r[0] = 0.0, r[1] = 0.0;
    if (!e.empty()) {
      size_t k = (size_t)std::floor(0.99 * (double)(e.size() - 1));
      std::nth_element(e.begin(), e.begin() + (long)k, e.end());
      r[1] = e[k];
      clamped = r[1] < m.counts.err_max;
    }
  }
  if (r[1] - r[0] < 1e-12)
    r[1] = r[0] + (r[0] != 0.0 ? std::fabs(r[0]) : depth ? 1.0 : 1e-6);
}

/* One pixel's colour under a colouring (no overlay). */
rgb pixel_rgb(const camera_pixel &p, const std::string &coloring, vtkLookupTable *lut)
{
  if (coloring == "kind")
    return kind_rgb[p.kind];
  if (p.kind == CAM_OTHER_TREE)
    return other_tree_rgb;
  if (coloring == "error")
    return std::isfinite(p.err) ? lut_rgb(lut, p.err) : no_value_rgb;
  if (p.key == UINT64_MAX)
    return no_value_rgb;
  return coloring == "leaf" ? leaf_rgb(p.key) : lut_rgb(lut, p.level);
}

/* A legend: coloured squares with labels, from display point (x, y) upwards. */
void add_legend(vtkRenderer *r, const std::vector<std::pair<rgb, std::string>> &entries, int x,
                int y)
{
  auto pts = make<vtkPoints>();
  auto quads = make<vtkCellArray>();
  auto col = make<vtkUnsignedCharArray>();
  col->SetNumberOfComponents(3);
  for (size_t i = 0; i < entries.size(); i++) {
    double y0 = y + 20.0 * (double)(entries.size() - 1 - i);
    vtkIdType ids[4];
    double c[4][2] = {{0, 0}, {14, 0}, {14, 14}, {0, 14}};
    for (int k = 0; k < 4; k++)
      ids[k] = pts->InsertNextPoint(x + c[k][0], y0 + c[k][1], 0.0);
    quads->InsertNextCell(4, ids);
    const rgb &e = entries[i].first;
    col->InsertNextTuple3(e.r, e.g, e.b);
    auto t = make<vtkTextActor>();
    t->SetInput(entries[i].second.c_str());
    t->GetTextProperty()->SetFontSize(13);
    t->GetTextProperty()->SetColor(0.92, 0.92, 0.92);
    t->SetDisplayPosition(x + 20, (int)y0);
    r->AddActor2D(t);
  }
  auto pd = make<vtkPolyData>();
  pd->SetPoints(pts);
  pd->SetPolys(quads);
  pd->GetCellData()->SetScalars(col);
  auto mapper = make<vtkPolyDataMapper2D>();
  mapper->SetInputData(pd);
  mapper->SetColorModeToDirectScalars();
  mapper->SetScalarModeToUseCellData();
  auto a = make<vtkActor2D>();
  a->SetMapper(mapper);
  r->AddActor2D(a);
}

/* Fill r with the camera view for a window of W x H pixels. */
void camera_fill(vtkRenderer *r, const camera_map &m, const camera_opts &o, int W, int H)
{
  r->RemoveAllViewProps();
  r->SetBackground(0.11, 0.12, 0.16);
  const std::string &co = o.coloring;
  const bool scalar = co == "depth" || co == "error";
  double range[2] = {0.0, 1.0};
  bool clamped = false;
  auto lut = make<vtkLookupTable>();
  if (scalar) {
    coloring_range(m, co == "depth", range, clamped);
    lut->SetHueRange(0.667, 0.0); /* blue (low) to red (high), as the slices */
    lut->SetNumberOfTableValues(256);
    lut->SetTableRange(range);
    lut->Build();
  }

  auto img = make<vtkImageData>();
  img->SetDimensions((int)m.width, (int)m.height, 1);
  auto px = make<vtkUnsignedCharArray>();
  px->SetNumberOfComponents(3);
  px->SetNumberOfTuples((vtkIdType)m.px.size());
  px->SetName("camera");
  for (uint32_t y = 0; y < m.height; y++)
    for (uint32_t x = 0; x < m.width; x++) {
      const camera_pixel &p = m.px[(size_t)y * m.width + x];
      rgb c = o.overlay && p.crack ? overlay_rgb : pixel_rgb(p, co, lut);
      /* the map's rows run from the top, the image's from the bottom */
      vtkIdType id = (vtkIdType)(m.height - 1 - y) * m.width + x;
      px->SetTuple3(id, c.r, c.g, c.b);
    }
  img->GetPointData()->SetScalars(px);
  auto actor = make<vtkImageActor>();
  actor->GetMapper()->SetInputData(img);
  actor->GetMapper()->BorderOn(); /* the edge pixels whole, not cut at their centres */
  actor->InterpolateOff();
  actor->GetProperty()->SetInterpolationTypeToNearest();
  r->AddActor(actor);

  /* Parallel projection, one world unit per map pixel: the image fills the area left of the
   * panel and below the caption at the largest scale that fits, centred. */
  const int aw = std::max(W - panel_px, 16), ah = std::max(H - caption_px, 16);
  const double k = std::min((double)aw / m.width, (double)ah / m.height);
  const double x0 = 0.5 * (aw - k * m.width), y0 = 0.5 * (ah - k * m.height);
  const double cx = 0.5 * (m.width - 1) + (0.5 * W - (x0 + 0.5 * k * m.width)) / k;
  const double cy = 0.5 * (m.height - 1) + (0.5 * H - (y0 + 0.5 * k * m.height)) / k;
  vtkCamera *cam = r->GetActiveCamera();
  cam->ParallelProjectionOn();
  cam->SetFocalPoint(cx, cy, 0.0);
  cam->SetPosition(cx, cy, 100.0);
  cam->SetViewUp(0.0, 1.0, 0.0);
  cam->SetParallelScale(0.5 * H / k);
  cam->SetClippingRange(1.0, 1000.0);

  std::vector<std::pair<rgb, std::string>> legend;
  if (co == "kind")
    for (int kk : {CAM_INTERPOLATED, CAM_RES_STOP, CAM_DEPTH_STOP, CAM_NOT_FINAL, CAM_EYE_INSIDE,
                   CAM_CLIPPED, CAM_NO_MEDIA, CAM_OTHER_TREE})
      legend.push_back({kind_rgb[kk], camera_kind_name(kk)});
  else
    legend = {{other_tree_rgb, "other tree"},
              {no_value_rgb, co == "error" ? "no error known" : "no leaf"}};
  if (o.overlay)
    legend.push_back({overlay_rgb, "cracked"});
  const int lx = aw + 12, ly = 14;
  add_legend(r, legend, lx, ly);
  if (co == "error" && !m.errors) {
    /* nothing to scale: say why the picture is dark instead of a bar over nothing */
    auto t = make<vtkTextActor>();
    t->SetInput("no errors in this map:\nrender with\nsdray --compare");
    t->GetTextProperty()->SetFontSize(13);
    t->GetTextProperty()->SetColor(0.92, 0.92, 0.92);
    t->GetTextProperty()->SetVerticalJustificationToTop();
    t->SetDisplayPosition(lx, ah - 10);
    r->AddActor2D(t);
  } else if (scalar) {
    int bottom = ly + 20 * (int)legend.size() + 16;
    auto bar = make<vtkScalarBarActor>();
    bar->SetLookupTable(lut);
    std::string title = co == "depth" ? "leaf depth"
                        : clamped     ? "colour error\n(top 1% clamped)"
                                      : "colour error";
    bar->SetTitle(title.c_str());
    bar->SetNumberOfLabels(5);
    bar->SetLabelFormat(co == "depth" ? "%.0f" : "%.3g");
    bar->SetMaximumWidthInPixels(110);
    bar->GetPositionCoordinate()->SetCoordinateSystemToDisplay();
    bar->GetPositionCoordinate()->SetValue(lx, bottom);
    bar->GetPosition2Coordinate()->SetCoordinateSystemToDisplay();
    bar->GetPosition2Coordinate()->SetValue(panel_px - 24, std::max(ah - bottom - 10, 40));
    bar->UnconstrainedFontSizeOn(); /* the sizes below, not scaled to the bar */
    bar->GetTitleTextProperty()->SetFontSize(14);
    bar->GetTitleTextProperty()->ItalicOff();
    bar->GetLabelTextProperty()->ItalicOff();
    bar->GetLabelTextProperty()->SetFontSize(12);
    r->AddActor2D(bar);
  }

  const camera_counts &c = m.counts;
  const double n = (double)m.px.size();
  char line[512];
  std::snprintf(line, sizeof line,
                "%s\ninterpolated %.1f%%, other tree %.1f%%, marched %.1f%%; %llu leaves; "
                "cracked %.1f%%",
                o.caption.c_str(), 100.0 * (double)c.kind[CAM_INTERPOLATED] / n,
                100.0 * (double)c.kind[CAM_OTHER_TREE] / n,
                100.0 *
                    (double)(c.kind[CAM_DEPTH_STOP] + c.kind[CAM_NOT_FINAL] +
                             c.kind[CAM_EYE_INSIDE] + c.kind[CAM_CLIPPED] + c.kind[CAM_RES_STOP]) /
                    n,
                (unsigned long long)c.leaves, 100.0 * (double)c.cracked / n);
  auto text = make<vtkTextActor>();
  text->SetInput(line);
  text->GetTextProperty()->SetFontSize(13);
  text->GetTextProperty()->SetColor(0.95, 0.95, 0.95);
  text->GetTextProperty()->SetVerticalJustificationToTop();
  text->SetDisplayPosition(6, H - 4);
  r->AddActor2D(text);
}

/* What the window's callbacks change. */
struct state {
  const camera_map *m = nullptr;
  camera_opts opts;
  ptr<vtkRenderer> ren;
  ptr<vtkRenderWindow> win;
  int coloring = 0;
  int w = 0, h = 0;
};

void refresh(state &st)
{
  int *sz = st.win->GetSize();
  st.w = sz[0], st.h = sz[1];
  st.opts.caption = st.m->path + "   colour: " + st.opts.coloring +
                    (st.opts.overlay ? "" : " (no crack overlay)") + "   keys: c colour, k cracks";
  camera_fill(st.ren, *st.m, st.opts, st.w, st.h);
  st.win->Render();
}

void on_key(vtkObject *caller, unsigned long, void *data, void *)
{
  auto *st = static_cast<state *>(data);
  const char *k = static_cast<vtkRenderWindowInteractor *>(caller)->GetKeySym();
  std::string key = k ? k : "";
  if (key == "c") {
    st->coloring = (st->coloring + 1) % camera_coloring_count;
    st->opts.coloring = camera_colorings[st->coloring];
  } else if (key == "k") {
    st->opts.overlay = !st->opts.overlay;
  } else {
    return;
  }
  refresh(*st);
}

void on_resize(vtkObject *, unsigned long, void *data, void *)
{
  auto *st = static_cast<state *>(data);
  int *sz = st->win->GetSize();
  if (sz[0] != st->w || sz[1] != st->h)
    refresh(*st);
}

}  // namespace

bool camera_render_png(const camera_map &m, const camera_opts &o, const std::string &path,
                       std::string &err)
{
  int W = o.width, H = o.height;
  if (W <= 0 || H <= 0)
    camera_picture_size(m, W, H);
  auto r = make<vtkRenderer>();
  auto win = make<vtkRenderWindow>();
  win->SetOffScreenRendering(1);
  win->SetMultiSamples(0);
  win->SetSize(W, H);
  win->AddRenderer(r);
  camera_fill(r, m, o, W, H);
  win->Render();
  return window_png(win.Get(), path, err);
}

int camera_interact(const camera_map &m, const camera_opts &o)
{
  state st;
  st.m = &m;
  st.opts = o;
  for (int i = 0; i < camera_coloring_count; i++)
    if (o.coloring == camera_colorings[i])
      st.coloring = i;
  int W = o.width, H = o.height;
  if (W <= 0 || H <= 0)
    camera_picture_size(m, W, H);
  st.ren = make<vtkRenderer>();
  st.win = make<vtkRenderWindow>();
  st.win->SetSize(W, H);
  st.win->AddRenderer(st.ren);
  st.win->SetWindowName("sdinspect: the view from the camera");
  auto iren = make<vtkRenderWindowInteractor>();
  iren->SetRenderWindow(st.win);
  /* a 2D style: drag a rectangle to zoom, middle button pans, wheel zooms; no rotation and no
   * window/level (which would change the colours) */
  auto style = make<vtkInteractorStyleRubberBand2D>();
  iren->SetInteractorStyle(style);
  auto kc = make<vtkCallbackCommand>();
  kc->SetCallback(on_key);
  kc->SetClientData(&st);
  iren->AddObserver(vtkCommand::KeyPressEvent, kc);
  auto rc = make<vtkCallbackCommand>();
  rc->SetCallback(on_resize);
  rc->SetClientData(&st);
  st.win->AddObserver(vtkCommand::WindowResizeEvent, rc);
  iren->Initialize();
  refresh(st);
  iren->Start();
  return 0;
}

}  // namespace sdi
