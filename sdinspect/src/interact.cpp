/* interact.cpp: the interactive window (slider for the slice position, keys for the rest). */
#include "view.h"

#include <vtkCallbackCommand.h>
#include <vtkCommand.h>
#include <vtkInteractorStyleTrackballCamera.h>
#include <vtkRenderWindow.h>
#include <vtkRenderWindowInteractor.h>
#include <vtkRenderer.h>
#include <vtkSliderRepresentation2D.h>
#include <vtkSliderWidget.h>
#include <vtkSmartPointer.h>
#include <vtkTextProperty.h>

#include <cstdio>

namespace sdi {

namespace {

template <class T> using ptr = vtkSmartPointer<T>;
template <class T> ptr<T> make() { return ptr<T>::New(); }

/* Everything the callbacks change. */
struct state {
  std::vector<const sd_tree_t *> trees;
  std::vector<std::string> names;
  int pair = 0;
  slice_spec spec;
  view_opts opts;
  ptr<vtkRenderer> ren;
  ptr<vtkRenderWindow> win;
  ptr<vtkSliderRepresentation2D> rep;
  int field = 0;
};

void refresh(state &st)
{
  const sd_tree_t *t = st.trees[st.pair];
  const sd_tree_params_t *p = sd_tree_params(t);
  slice s;
  std::string err;
  if (!slice_tree(t, st.spec, s, err)) {
    std::fprintf(stderr, "sdinspect: %s\n", err.c_str());
    return;
  }
  char cap[512], second[80];
  int a = st.spec.axis[0];
  std::snprintf(second, sizeof second, ", x%d = %.5g", st.spec.axis[1], st.spec.at[1]);
  std::snprintf(cap, sizeof cap,
                "%s   x%d = %.5g%s   %s   (%zu leaves cut)\n"
                "slider: position  a: axis  c: colour  k: cracks  x: cutaway  p: plane pair  "
                "d: 3D/2D",
                st.names[st.pair].c_str(), a, st.spec.at[0], st.spec.naxes == 2 ? second : "",
                st.opts.cracks ? "crack view" : ("colour: " + st.opts.field).c_str(),
                s.cells.size());
  st.opts.caption = cap;
  st.rep->SetMinimumValue(p->domain_lo[a]);
  st.rep->SetMaximumValue(p->domain_hi[a]);
  st.rep->SetValue(st.spec.at[0]);
  st.rep->SetTitleText(("x" + std::to_string(a)).c_str());
  scene_fill(st.ren, s, st.opts);
  st.ren->AddViewProp(st.rep); /* scene_fill cleared the renderer, the slider's props too */
  st.win->Render();
}

void on_slider(vtkObject *caller, unsigned long, void *data, void *)
{
  auto *st = static_cast<state *>(data);
  auto *w = static_cast<vtkSliderWidget *>(caller);
  st->spec.at[0] = static_cast<vtkSliderRepresentation2D *>(w->GetRepresentation())->GetValue();
  refresh(*st);
}

void on_key(vtkObject *caller, unsigned long, void *data, void *)
{
  auto *st = static_cast<state *>(data);
  auto *iren = static_cast<vtkRenderWindowInteractor *>(caller);
  const char *k = iren->GetKeySym();
  if (!k)
    return;
  std::string key = k;
  const sd_tree_params_t *p = sd_tree_params(st->trees[st->pair]);
  if (key == "a") {
    int a = (st->spec.axis[0] + 1) % SD_DIM;
    if (st->spec.naxes == 2 && a == st->spec.axis[1])
      a = (a + 1) % SD_DIM;
    st->spec.axis[0] = a;
    st->spec.at[0] = 0.5 * (p->domain_lo[a] + p->domain_hi[a]);
  } else if (key == "c") {
    st->field = (st->field + 1) % field_count;
    st->opts.field = field_names[st->field];
    st->opts.cracks = false;
  } else if (key == "k") {
    st->opts.cracks = !st->opts.cracks;
  } else if (key == "x") {
    st->opts.cutaway = !st->opts.cutaway;
  } else if (key == "p") {
    st->pair = (st->pair + 1) % (int)st->trees.size();
  } else if (key == "d") {
    if (st->spec.naxes == 1) {
      st->spec.naxes = 2;
      st->spec.axis[1] = (st->spec.axis[0] + 3) % SD_DIM;
      int b = st->spec.axis[1];
      st->spec.at[1] = 0.5 * (p->domain_lo[b] + p->domain_hi[b]);
    } else {
      st->spec.naxes = 1;
    }
  } else {
    return;
  }
  refresh(*st);
}

}  // namespace

int interact(const std::vector<const sd_tree_t *> &trees, const std::vector<std::string> &names,
             int pair, const slice_spec &spec, const view_opts &o)
{
  state st;
  st.trees = trees;
  st.names = names;
  st.pair = pair;
  st.spec = spec;
  st.opts = o;
  for (int i = 0; i < field_count; i++)
    if (o.field == field_names[i])
      st.field = i;
  st.ren = make<vtkRenderer>();
  st.win = make<vtkRenderWindow>();
  st.win->SetSize(o.width, o.height);
  st.win->AddRenderer(st.ren);
  st.win->SetWindowName("sdinspect");
  st.ren->SetUseDepthPeeling(1);
  st.win->SetAlphaBitPlanes(1);
  auto iren = make<vtkRenderWindowInteractor>();
  iren->SetRenderWindow(st.win);
  auto style = make<vtkInteractorStyleTrackballCamera>();
  iren->SetInteractorStyle(style);

  st.rep = make<vtkSliderRepresentation2D>();
  st.rep->GetPoint1Coordinate()->SetCoordinateSystemToNormalizedDisplay();
  st.rep->GetPoint1Coordinate()->SetValue(0.12, 0.07);
  st.rep->GetPoint2Coordinate()->SetCoordinateSystemToNormalizedDisplay();
  st.rep->GetPoint2Coordinate()->SetValue(0.62, 0.07);
  st.rep->SetSliderLength(0.02);
  st.rep->SetTubeWidth(0.005);
  st.rep->GetTitleProperty()->SetColor(0.9, 0.9, 0.9);
  st.rep->GetLabelProperty()->SetColor(0.9, 0.9, 0.9);
  auto slider = make<vtkSliderWidget>();
  slider->SetInteractor(iren);
  slider->SetRepresentation(st.rep);
  slider->SetAnimationModeToAnimate();
  slider->EnabledOn();
  auto sc = make<vtkCallbackCommand>();
  sc->SetCallback(on_slider);
  sc->SetClientData(&st);
  slider->AddObserver(vtkCommand::EndInteractionEvent, sc);
  auto kc = make<vtkCallbackCommand>();
  kc->SetCallback(on_key);
  kc->SetClientData(&st);
  iren->AddObserver(vtkCommand::KeyPressEvent, kc);

  iren->Initialize();
  refresh(st);
  iren->Start();
  return 0;
}

}  // namespace sdi
