#include "src/study/report_data.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "trajrobust/error.h"

namespace trajrobust::study {

namespace {
using Trajectories = std::map<std::pair<std::string, std::string>, std::vector<TrajectoryValue>>;

// Every cell's per-trajectory values in the canonical order of the base evaluation's first cell.
class Aligner {
 public:
  explicit Aligner(const std::vector<TrajectoryValue>& canonical, TrajectorySet& set) : set_(set) {
    for (const auto& t : canonical) {
      index_[{t.scenario_id, t.agent_id}] = set.keys.size();
      set.keys.emplace_back(t.scenario_id, t.agent_id);
    }
  }
  // The minADE of `cell` (perturbed, or original when `original_column`) in canonical order.
  std::vector<double> column(const std::vector<TrajectoryValue>& cell, bool original_column, const std::string& what) const {
    std::vector<double> out(set_.keys.size(), std::nan(""));
    std::size_t filled = 0;
    for (const auto& t : cell) {
      const auto it = index_.find({t.scenario_id, t.agent_id});
      if (it == index_.end()) throw Error("internal: " + what + " scores " + t.scenario_id + ":" + std::to_string(t.agent_id) +
                                          ", which the base evaluation does not");
      out[it->second] = original_column ? t.min_ade_original : t.min_ade;
      ++filled;
    }
    if (filled != out.size())
      throw Error("internal: " + what + " scores " + std::to_string(filled) + " of the test split's " + std::to_string(out.size()) +
                  " trajectories");
    return out;
  }
  CellValues cell(const std::vector<TrajectoryValue>& cell, const std::string& what) const {
    return {column(cell, false, what), column(cell, true, what)};
  }

 private:
  TrajectorySet& set_;
  std::map<std::pair<std::string, int>, std::size_t> index_;
};

// The mean of the seeds' per-trajectory values.
CellValues mean_of(const std::vector<CellValues>& seeds) {
  CellValues m = seeds.front();
  for (std::size_t j = 1; j < seeds.size(); ++j)
    for (std::size_t i = 0; i < m.perturbed.size(); ++i) {
      m.perturbed[i] += seeds[j].perturbed[i];
      m.original[i] += seeds[j].original[i];
    }
  const auto n = static_cast<double>(seeds.size());
  for (std::size_t i = 0; i < m.perturbed.size(); ++i) {
    m.perturbed[i] /= n;
    m.original[i] /= n;
  }
  return m;
}

// Replaces the cell (m, p) of `first` by its mean over `first` and `more`, and returns the seeds' range.
SeedSpread average_cell(EvalResult& first, const std::vector<EvalResult>& more, const std::string& m, const std::string& p) {
  std::vector<const EvalResult*> all = {&first};
  for (const auto& e : more) all.push_back(&e);
  SeedSpread s;
  s.seeds = static_cast<int>(all.size());
  double ade = 0, orig = 0, share = 0;
  s.min_ade_lo = s.delta_lo = s.pct_delta_lo = INFINITY;
  s.min_ade_hi = s.delta_hi = s.pct_delta_hi = -INFINITY;
  for (const EvalResult* e : all) {
    const double a = e->number(m, p, "min_ade"), o = e->number(m, p, "min_ade_original"), pct = e->number(m, p, "pct_delta");
    ade += a;
    orig += o;
    share += e->number(m, p, "share_improved");
    s.min_ade_lo = std::min(s.min_ade_lo, a);
    s.min_ade_hi = std::max(s.min_ade_hi, a);
    s.delta_lo = std::min(s.delta_lo, a - o);
    s.delta_hi = std::max(s.delta_hi, a - o);
    s.pct_delta_lo = std::min(s.pct_delta_lo, pct);
    s.pct_delta_hi = std::max(s.pct_delta_hi, pct);
  }
  if (more.empty()) return s;  // one seed: the cell as the sweep wrote it
  const auto n = static_cast<double>(all.size());
  auto& cell = first.cells.at({m, p});
  cell["min_ade"] = ade / n;
  cell["min_ade_original"] = orig / n;
  cell["delta"] = (ade - orig) / n;
  cell["pct_delta"] = orig > 0 ? 100 * (ade - orig) / orig : std::nan("");
  cell["share_improved"] = share / n;
  return s;
}

const std::vector<TrajectoryValue>& trajectories_of(const Trajectories& t, const std::string& dir, const std::string& m,
                                                    const std::string& p) {
  const auto it = t.find({m, p});
  if (it == t.end()) throw Error(dir + "/per_trajectory.csv: no rows for " + m + " under " + p);
  return it->second;
}
// Whether the study trains model m (so it has one evaluation per seed); CV,
// lane following and external models are evaluated once.
bool trained_by_plan(const StudyLayout& L, const std::string& m) {
  const auto& learned = L.plan->learned;
  return std::find(learned.begin(), learned.end(), m) != learned.end();
}
// The per-trajectory change a - b, summarised.
DeltaStats stats_of_difference(const std::vector<double>& a, const std::vector<double>& b) {
  std::vector<double> deltas(a.size());
  for (std::size_t i = 0; i < a.size(); ++i) deltas[i] = a[i] - b[i];
  return delta_stats(deltas, ReducerOptions{});
}
// What the findings read, from one set of evaluations (a seed's, or the seeds' means);
// the models that are not trained (CV, lane following) from `untrained`.
StudyNumbers numbers_of(const StudyLayout& L, const EvalResult& base, const EvalResult& untrained,
                        const std::map<std::string, const EvalResult*>& retrained,
                        const std::map<std::pair<std::string, std::string>, double>& share_better);
}  // namespace

Loaded load_evaluations(const StudyLayout& L) {
  Loaded d;
  // One variant's evaluations over the training seeds: the first's, then the others'.
  const auto seeds_of = [&](const std::string& variant, EvalResult& first, std::vector<Trajectories>& trajectories) {
    first = load_eval(L.eval_dir(variant));
    std::vector<EvalResult> more;
    trajectories = {load_all_trajectories(L.eval_dir(variant))};
    for (int j = 1; j < L.seeds(); ++j) {
      const std::string v = StudyLayout::seeded(variant, j);
      more.push_back(load_eval(L.eval_dir(v)));
      trajectories.push_back(load_all_trajectories(L.eval_dir(v)));
    }
    return more;
  };
  std::vector<Trajectories> base;
  const std::vector<EvalResult> base_more = seeds_of("base", d.base, base);
  d.first_base = d.base;
  d.severity = load_eval(L.eval_dir("severity"));
  const auto base_cell = [&](const std::string& m, const std::string& p) -> const std::vector<TrajectoryValue>& {
    return trajectories_of(base.front(), L.eval_dir("base"), m, p);
  };
  const Aligner align(base_cell(L.models.front(), "original"), d.trajectories);
  // A cell per trajectory: a learned model's mean over the seeds, any other model's one evaluation.
  const auto aligned = [&](const std::vector<Trajectories>& seeds, const std::string& variant, const std::string& m,
                           const std::string& p, const std::string& what) {
    std::vector<CellValues> values;
    for (std::size_t j = 0; j < (trained_by_plan(L, m) ? seeds.size() : 1); ++j)
      values.push_back(align.cell(trajectories_of(seeds[j], L.eval_dir(StudyLayout::seeded(variant, static_cast<int>(j))), m, p),
                                  what));
    return mean_of(values);
  };
  for (const auto& m : L.models)
    for (const auto& p : with_original(L.eval_perturbations())) {
      d.trajectories.base[{m, p}] = aligned(base, "base", m, p, m + " under " + p);
      d.base_spread[{m, p}] = average_cell(d.base, trained_by_plan(L, m) ? base_more : std::vector<EvalResult>{}, m, p);
    }
  // Each seed's own numbers for the findings (seed_numbers below).
  std::map<std::string, std::vector<EvalResult>> retrained_more;
  std::vector<std::map<std::pair<std::string, std::string>, double>> share_better(L.seeds());
  for (const auto& [p, models] : L.retrained_in_order()) {
    std::vector<Trajectories> retrained;
    const std::vector<EvalResult> more = seeds_of(p, d.retrained[p], retrained);
    d.first_retrained[p] = d.retrained[p];
    retrained_more[p] = more;
    for (const auto& m : models) {
      const std::string what = m + " retrained on " + p;
      for (const auto& q : with_original(L.eval_perturbations())) {
        d.trajectories.retrained[{m, p, q}] = aligned(retrained, p, m, q, what + " under " + q);
        d.retrained_spread[{m, p, q}] = average_cell(d.retrained[p], more, m, q);
      }
      // Comparison 3: retrained vs base on original input, per trajectory.
      const auto& mine = d.trajectories.retrained.at({m, p, "original"}).perturbed;
      const auto& theirs = d.trajectories.base.at({m, "original"}).perturbed;
      d.trajectories.vs_base[{m, p}] = {mine, theirs};
      d.vs_base[{m, p}] = stats_of_difference(mine, theirs);
      if (L.seeds() < 2) continue;
      for (int j = 0; j < L.seeds(); ++j) {
        const std::string v = StudyLayout::seeded(p, j), b = StudyLayout::seeded("base", j);
        const auto one = align.cell(trajectories_of(retrained[j], L.eval_dir(v), m, "original"), what + " under original");
        const auto base_one = align.cell(trajectories_of(base[j], L.eval_dir(b), m, "original"), m + " under original");
        share_better[j][{m, p}] = stats_of_difference(one.perturbed, base_one.perturbed).share_improved;
      }
    }
  }
  for (const auto& r : L.ratios)
    if (!d.ratio.count(r.eval) && r.eval != "base" && !L.retrained.count(r.eval)) d.ratio[r.eval] = load_eval(L.eval_dir(r.eval));
  d.uncertainty = bootstrap(study_numbers(L, d), d.trajectories, L.config->seed);
  for (int j = 0; L.seeds() > 1 && j < L.seeds(); ++j) {
    std::map<std::string, const EvalResult*> retrained_j;
    for (const auto& [p, e] : d.first_retrained) retrained_j[p] = j == 0 ? &e : &retrained_more.at(p).at(j - 1);
    d.seed_numbers.push_back(numbers_of(L, j == 0 ? d.first_base : base_more.at(j - 1), d.first_base, retrained_j, share_better[j]));
  }
  return d;
}

const EvalResult& eval_of(const Loaded& d, const std::string& name) {
  if (name == "base") return d.first_base;
  if (const auto it = d.first_retrained.find(name); it != d.first_retrained.end()) return it->second;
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

StudyNumbers numbers_of(const StudyLayout& L, const EvalResult& base, const EvalResult& untrained,
                        const std::map<std::string, const EvalResult*>& retrained,
                        const std::map<std::pair<std::string, std::string>, double>& share_better) {
  StudyNumbers n;
  // The findings are the study's statements about its own models.
  for (const auto& m : L.models)
    if (!L.is_external(m)) n.models.push_back(m);
  for (const auto& p : L.plan->study) n.perturbations.push_back(p.label);
  for (const auto& m : n.models)
    for (const auto& p : with_original(n.perturbations))
      n.base[{m, p}] = cell(trained_by_plan(L, m) ? base : untrained, m, p);
  for (const auto& [p, models] : L.retrained_in_order())
    for (const auto& m : models) {
      for (const auto& q : with_original(L.eval_perturbations())) n.retrained[{m, p, q}] = cell(*retrained.at(p), m, q);
      n.retrained_share_better[{m, p}] = share_better.at({m, p});
    }
  return n;
}
}  // namespace

StudyNumbers study_numbers(const StudyLayout& L, const Loaded& d) {
  std::map<std::string, const EvalResult*> retrained;
  for (const auto& [p, e] : d.retrained) retrained[p] = &e;
  std::map<std::pair<std::string, std::string>, double> share_better;
  for (const auto& [k, s] : d.vs_base) share_better[k] = s.share_improved;
  return numbers_of(L, d.base, d.base, retrained, share_better);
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
