#include "src/study/report_data.h"

#include <cmath>
#include <cstdio>

namespace trajrobust::study {

Loaded load_evaluations(const StudyLayout& L) {
  Loaded d;
  d.base = load_eval(L.eval_dir("base"));
  d.severity = load_eval(L.eval_dir("severity"));
  std::map<std::string, std::map<std::pair<std::string, int>, double>> base_original;  // per model, read once
  for (const auto& [p, models] : L.retrained_in_order()) {
    d.retrained[p] = load_eval(L.eval_dir(p));
    for (const auto& m : models) {
      auto& base = base_original[m];
      if (base.empty())
        for (const auto& t : load_trajectories(L.eval_dir("base"), m, "original")) base[{t.scenario_id, t.agent_id}] = t.min_ade;
      std::vector<double> deltas;
      for (const auto& t : load_trajectories(L.eval_dir(p), m, "original")) {
        const auto it = base.find({t.scenario_id, t.agent_id});
        if (it != base.end()) deltas.push_back(t.min_ade - it->second);
      }
      d.vs_base[{m, p}] = delta_stats(deltas, ReducerOptions{});
    }
  }
  for (const auto& r : L.ratios)
    if (!d.ratio.count(r.eval) && r.eval != "base" && !L.retrained.count(r.eval)) d.ratio[r.eval] = load_eval(L.eval_dir(r.eval));
  return d;
}

const EvalResult& eval_of(const Loaded& d, const std::string& name) {
  if (name == "base") return d.base;
  if (const auto it = d.retrained.find(name); it != d.retrained.end()) return it->second;
  return d.ratio.at(name);
}

namespace {
StudyCell cell(const EvalResult& e, const std::string& m, const std::string& p) {
  StudyCell c;
  c.min_ade = e.number(m, p, "min_ade");
  c.min_ade_original = e.number(m, p, "min_ade_original");
  c.share_improved = e.number(m, p, "share_improved");
  c.uses = e.at(m, p).value("model_uses_perturbed_input", true);
  return c;
}
}  // namespace

StudyNumbers study_numbers(const StudyLayout& L, const Loaded& d) {
  StudyNumbers n;
  // The findings are the study's statements about its own models.
  for (const auto& m : L.models)
    if (!L.is_external(m)) n.models.push_back(m);
  for (const auto& p : L.plan->study) n.perturbations.push_back(p.label);
  for (const auto& m : n.models)
    for (const auto& p : with_original(n.perturbations)) n.base[{m, p}] = cell(d.base, m, p);
  for (const auto& [p, models] : L.retrained_in_order())
    for (const auto& m : models) {
      for (const auto& q : with_original(L.eval_perturbations())) n.retrained[{m, p, q}] = cell(d.retrained.at(p), m, q);
      n.retrained_share_better[{m, p}] = d.vs_base.at({m, p}).share_improved;
    }
  return n;
}

std::vector<std::string> with_original(std::vector<std::string> v) {
  v.insert(v.begin(), "original");
  return v;
}

std::string format_number(double v, const char* fmt) {
  if (!std::isfinite(v)) return "";
  char t[64];
  std::snprintf(t, sizeof t, fmt, v);
  return t;
}

}  // namespace trajrobust::study
