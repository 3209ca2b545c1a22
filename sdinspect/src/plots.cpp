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

  /* Leaves per depth, and how many of them are cracked. */
  {
    chart_png c(width, height, "Leaves per depth", "depth (bisection level)", "leaves");
    std::vector<double> x, l, k;
    for (int i = 0; i <= maxl; i++)
      x.push_back(i), l.push_back(leaves[i]), k.push_back(cracked[i]);
    auto tab = make<vtkTable>();
    tab->AddColumn(column("depth", x));
    tab->AddColumn(column("leaves", l));
    tab->AddColumn(column("cracked leaves", k));
    vtkPlot *p = c.chart->AddPlot(vtkChart::BAR);
    p->SetInputData(tab, 0, 1);
    p->SetColor(60, 110, 200, 255);
    vtkPlot *q = c.chart->AddPlot(vtkChart::BAR);
    q->SetInputData(tab, 0, 2);
    q->SetColor(220, 40, 40, 255);
    c.chart->SetShowLegend(true);
    if (!c.write(prefix + "-depth.png", err))
      return false;
  }

  /* Histogram of e(S): 40 bins from 0 to the largest error. */
  {
    chart_png c(width, height, "Histogram of e(S) over the leaves", "e(S)", "leaves");
    double emax = 0.0;
    for (double e : errs)
      emax = std::max(emax, e);
    const int nb = 40;
    double w = emax > 0.0 ? emax / nb : 1.0;
    std::vector<double> x(nb), y(nb, 0.0);
    for (int i = 0; i < nb; i++)
      x[i] = (i + 0.5) * w;
    for (double e : errs)
      y[std::min(nb - 1, (int)(e / w))] += 1.0;
    auto tab = make<vtkTable>();
    tab->AddColumn(column("e(S)", x));
    tab->AddColumn(column("leaves", y));
    vtkPlot *p = c.chart->AddPlot(vtkChart::BAR);
    p->SetInputData(tab, 0, 1);
    p->SetColor(60, 110, 200, 255);
    if (!c.write(prefix + "-error.png", err))
      return false;
  }

  /* Error against depth: every leaf's e(S), the aux error beside it, and the mean per depth. */
  {
    chart_png c(width, height, "Leaf error against depth", "depth (bisection level)", "error");
    auto tab = make<vtkTable>();
    tab->AddColumn(column("depth", ex));
    tab->AddColumn(column("e(S)", ey));
    auto *p = vtkPlotPoints::SafeDownCast(c.chart->AddPlot(vtkChart::POINTS));
    p->SetInputData(tab, 0, 1);
    p->SetColor(60, 110, 200, 255);
    p->SetMarkerStyle(vtkPlotPoints::CROSS);
    if (!ax.empty()) {
      auto tab2 = make<vtkTable>();
      tab2->AddColumn(column("depth", ax));
      tab2->AddColumn(column("error vs marched truth (aux)", ay));
      auto *q = vtkPlotPoints::SafeDownCast(c.chart->AddPlot(vtkChart::POINTS));
      q->SetInputData(tab2, 0, 1);
      q->SetColor(230, 120, 20, 255);
      q->SetMarkerStyle(vtkPlotPoints::CIRCLE);
    }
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
    auto tab3 = make<vtkTable>();
    tab3->AddColumn(column("depth", mx));
    tab3->AddColumn(column("mean e(S)", my));
    vtkPlot *m = c.chart->AddPlot(vtkChart::LINE);
    m->SetInputData(tab3, 0, 1);
    m->SetColor(20, 20, 20, 255);
    m->SetWidth(2.0f);
    c.chart->SetShowLegend(true);
    if (!c.write(prefix + "-error-depth.png", err))
      return false;
  }
  return true;
}

}  // namespace sdi
