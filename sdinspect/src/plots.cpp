/* plots.cpp: histograms of depth and e(S), and error against depth, as PNG (vtkChartXY). */
#include "view.h"

#include <vtkAxis.h>
#include <vtkChartLegend.h>
#include <vtkChartXY.h>
#include <vtkContextScene.h>
#include <vtkContextActor.h>
#include <vtkDoubleArray.h>
#include <vtkPen.h>
#include <vtkPlot.h>
#include <vtkPlotPoints.h>
#include <vtkRenderWindow.h>
#include <vtkRenderer.h>
#include <vtkSmartPointer.h>
#include <vtkTable.h>
#include <vtkTextProperty.h>

#include <cmath>
#include <cstdio>
#include <vector>

namespace sdi {

namespace {

template <class T> using ptr = vtkSmartPointer<T>;
template <class T> ptr<T> make() { return ptr<T>::New(); }

ptr<vtkDoubleArray> column(const char *name, const std::vector<double> &v)
{
  auto a = make<vtkDoubleArray>();
  a->SetName(name);
  for (double x : v)
    a->InsertNextValue(x);
  return a;
}

/* One chart in an offscreen window, written to path. Not a vtkContextView: its interactor
 * initialises on the first Render() and that crashed now and then (XSync) offscreen. */
struct chart_png {
  ptr<vtkRenderWindow> win = make<vtkRenderWindow>();
  ptr<vtkRenderer> ren = make<vtkRenderer>();
  ptr<vtkContextActor> actor = make<vtkContextActor>();
  ptr<vtkChartXY> chart = make<vtkChartXY>();

  chart_png(int w, int h, const char *title, const char *xt, const char *yt)
  {
    win->SetOffScreenRendering(1);
    win->SetMultiSamples(0);
    win->SetSize(w, h);
    win->AddRenderer(ren);
    ren->SetBackground(1.0, 1.0, 1.0);
    ren->AddActor(actor);
    actor->GetScene()->SetRenderer(ren);
    actor->GetScene()->AddItem(chart);
    chart->SetTitle(title);
    chart->GetTitleProperties()->SetFontSize(16);
    chart->GetAxis(vtkAxis::BOTTOM)->SetTitle(xt);
    chart->GetAxis(vtkAxis::LEFT)->SetTitle(yt);
  }
  /* A series (x, y) of the given kind (vtkChart::BAR, POINTS, LINE), named yname. */
  vtkPlot *add(int kind, const std::vector<double> &x, const std::vector<double> &y,
               const char *xname, const char *yname, unsigned char r, unsigned char g,
               unsigned char b)
  {
    auto tab = make<vtkTable>();
    tab->AddColumn(column(xname, x));
    tab->AddColumn(column(yname, y));
    vtkPlot *p = chart->AddPlot(kind);
    p->SetInputData(tab, 0, 1);
    p->SetColor(r, g, b, 255);
    return p;
  }
  bool write(const std::string &path, std::string &err)
  {
    win->Render();
    return window_png(win.Get(), path, err);
  }
};

}  // namespace

bool tree_plots_png(const sd_tree_t *t, const std::string &prefix, int width, int height,
                    std::string &err)
{
  std::vector<double> leaves(SD_MAX_LEVEL + 1, 0.0), cracked(SD_MAX_LEVEL + 1, 0.0);
  std::vector<double> ex, ey, ax, ay, errs;
  int maxl = 0;
  for_each_leaf(t, [&](const sd_node_t *nd, const sd_simplex_t &s) {
    leaves[s.level] += 1.0;
    if ((nd->flags & SD_NODE_FINAL) && sd_tree_has_hanging_vertex(t, &s))
      cracked[s.level] += 1.0;
    maxl = std::max(maxl, (int)s.level);
    if (nd->error >= 0.0f) {
      ex.push_back(s.level);
      ey.push_back(nd->error);
      errs.push_back(nd->error);
    }
    float a = sd_tree_node_aux(t, nd->key);
    if (std::isfinite(a)) {
      ax.push_back(s.level + 0.25); /* beside e(S) at the same depth */
      ay.push_back(a);
    }
  });

  const double thr = sd_tree_params(t)->threshold;
  char thr_name[64];
  std::snprintf(thr_name, sizeof thr_name, "threshold %g", thr);
  /* Depth axes run from 0 (the roots), so that the charts of two trees compare by eye. */
  auto depth_axis = [&](chart_png &c) {
    vtkAxis *a = c.chart->GetAxis(vtkAxis::BOTTOM);
    a->SetBehavior(vtkAxis::FIXED);
    a->SetRange(-0.5, maxl + 0.75);
  };

  /* Leaves per depth, and how many of them are cracked. */
  {
    chart_png c(width, height, "Leaves per depth", "depth (bisection level)", "leaves");
    depth_axis(c);
    std::vector<double> x, l, k;
    for (int i = 0; i <= maxl; i++)
      x.push_back(i), l.push_back(leaves[i]), k.push_back(cracked[i]);
    c.add(vtkChart::BAR, x, l, "depth", "leaves", 60, 110, 200);
    c.add(vtkChart::BAR, x, k, "depth", "cracked leaves", 220, 40, 40);
    c.chart->SetShowLegend(true);
    if (!c.write(prefix + "-depth.png", err))
      return false;
  }

  /* Histogram of e(S): 40 bins from 0 to the largest error (or past the threshold), with the
   * threshold drawn: the leaves left of it are final, those right of it were not split further. */
  {
    chart_png c(width, height, "Histogram of e(S) over the leaves", "e(S)", "leaves");
    double emax = 0.0;
    for (double e : errs)
      emax = std::max(emax, e);
    emax = std::max(emax, 1.05 * thr);
    const int nb = 40;
    double w = emax > 0.0 ? emax / nb : 1.0;
    std::vector<double> x(nb), y(nb, 0.0);
    for (int i = 0; i < nb; i++)
      x[i] = (i + 0.5) * w;
    for (double e : errs)
      y[std::min(nb - 1, (int)(e / w))] += 1.0;
    c.add(vtkChart::BAR, x, y, "e(S)", "leaves", 60, 110, 200);
    double ymax = 1.0;
    for (double v : y)
      ymax = std::max(ymax, v);
    c.add(vtkChart::LINE, {thr, thr}, {0.0, ymax}, "e(S)", thr_name, 220, 40, 40)->SetWidth(2.0f);
    c.chart->SetShowLegend(true);
    if (!c.write(prefix + "-error.png", err))
      return false;
  }

  /* Error against depth: every leaf's e(S), the aux error beside it, and the mean per depth. */
  {
    chart_png c(width, height, "Leaf error against depth", "depth (bisection level)", "error");
    depth_axis(c);
    vtkPlotPoints::SafeDownCast(c.add(vtkChart::POINTS, ex, ey, "depth", "e(S)", 60, 110, 200))
        ->SetMarkerStyle(vtkPlotPoints::CROSS);
    if (!ax.empty())
      vtkPlotPoints::SafeDownCast(
          c.add(vtkChart::POINTS, ax, ay, "depth", "error vs marched truth (aux)", 230, 120, 20))
          ->SetMarkerStyle(vtkPlotPoints::CIRCLE);
    std::vector<double> mx, my;
    for (int l = 0; l <= maxl; l++) {
      double sum = 0.0;
      int n = 0;
      for (size_t i = 0; i < ex.size(); i++)
        if ((int)ex[i] == l)
          sum += ey[i], n++;
      if (n > 0)
        mx.push_back(l), my.push_back(sum / n);
    }
    c.add(vtkChart::LINE, mx, my, "depth", "mean e(S)", 20, 20, 20)->SetWidth(2.0f);
    c.add(vtkChart::LINE, {0.0, maxl + 0.75}, {thr, thr}, "depth", thr_name, 220, 40, 40)
        ->SetWidth(1.5f);
    c.chart->SetShowLegend(true);
    if (!c.write(prefix + "-error-depth.png", err))
      return false;
  }
  return true;
}

}  // namespace sdi
