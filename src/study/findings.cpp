// The study's findings, each decided from the numbers of this run. The rules
// (thresholds included) are stated in every evidence line and in docs/study.md.
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "trajrobust/study.h"

namespace trajrobust {

double StudyCell::pct_delta() const {
  return min_ade_original > 0 ? 100.0 * (min_ade - min_ade_original) / min_ade_original : std::nan("");
}

namespace {

// A change of the mean below this share is "unaffected" (float rounding of the frame transforms).
constexpr double kUnaffectedPct = 0.5;
// "Some trajectories": at least this share of them.
constexpr double kSomeShare = 0.01;
// Retraining "nearly removes" a degradation when it is cut at least this many times.
constexpr double kNearlyRemovedFactor = 10.0;
// Retraining "keeps" the original accuracy within this many percent.
constexpr double kKeepsAccuracyPct = 5.0;

std::string pct(double v) {
  char t[32];
  std::snprintf(t, sizeof t, "%+.1f%%", v);
  return t;
}
std::string metres(double v) {
  char t[32];
  std::snprintf(t, sizeof t, "%.2f m", v);
  return t;
}
std::string share(double v) {
  char t[32];
  std::snprintf(t, sizeof t, v < 0.1 ? "%.1f%%" : "%.0f%%", 100.0 * v);
  return t;
}

bool has(const std::vector<std::string>& v, const std::string& x) { return std::find(v.begin(), v.end(), x) != v.end(); }

struct Ctx {
  const StudyNumbers& n;
  const StudyCell* base(const std::string& m, const std::string& p) const {
    const auto it = n.base.find({m, p});
    return it == n.base.end() ? nullptr : &it->second;
  }
  const StudyCell* ret(const std::string& m, const std::string& trained, const std::string& eval) const {
    const auto it = n.retrained.find({m, trained, eval});
    return it == n.retrained.end() ? nullptr : &it->second;
  }
  std::vector<std::string> learned() const {
    std::vector<std::string> v;
    for (const auto& m : n.models)
      if (m != "cv") v.push_back(m);
    return v;
  }
  std::vector<std::string> map_models() const {  // the learned models the missing road touches
    std::vector<std::string> v;
    for (const auto& m : learned())
      if (const auto* c = base(m, "missing_road"); c != nullptr && c->uses) v.push_back(m);
    return v;
  }
  std::vector<std::string> map_free() const {
    std::vector<std::string> v;
    for (const auto& m : n.models)
      if (const auto* c = base(m, "missing_road"); c != nullptr && !c->uses) v.push_back(m);
    return v;
  }
  double original(const std::string& m) const {
    const auto* c = base(m, "original");
    return c ? c->min_ade : std::nan("");
  }
};

void add(std::vector<Finding>& out, std::string claim, bool holds, std::string evidence) {
  out.push_back({std::move(claim), holds, std::move(evidence)});
}

}  // namespace

std::vector<Finding> study_findings(const StudyNumbers& n) {
  Ctx c{n};
  std::vector<Finding> out;
  const auto learned = c.learned();

  if (has(n.models, "cv")) {
    bool holds = true;
    std::string ev;
    for (const auto& p : n.perturbations)
      if (const auto* cell = c.base("cv", p)) {
        holds = holds && std::abs(cell->pct_delta()) < kUnaffectedPct;
        ev += (ev.empty() ? "" : ", ") + p + " " + pct(cell->pct_delta());
      }
    add(out, "constant velocity is unaffected by every perturbation", holds,
        "%Δ of constant velocity: " + ev + " (unaffected: |%Δ| < 0.5%)");
  }

  const auto maps = c.map_models(), free = c.map_free();
  if (!maps.empty() && !free.empty()) {
    bool holds = true;
    std::string ev;
    for (const auto& m : maps)
      for (const auto& f : free) holds = holds && c.original(m) < c.original(f);
    for (const auto& m : n.models) ev += (ev.empty() ? "" : ", ") + m + " " + metres(c.original(m));
    add(out, "the models that use the road and the other agents beat those that do not, on original data", holds,
        "minADE on original data: " + ev);

    holds = true;
    ev.clear();
    double best_free = INFINITY;
    for (const auto& f : free) best_free = std::min(best_free, c.original(f));
    for (const auto& m : maps) {
      const auto* cell = c.base(m, "missing_road");
      holds = holds && cell->min_ade < best_free;
      ev += (ev.empty() ? "" : ", ") + m + " " + metres(cell->min_ade) + " (" + pct(cell->pct_delta()) + ")";
    }
    add(out, "without the road, the map models degrade but still beat the models that never use it", holds,
        "minADE without the road: " + ev + "; best map-free model on original data: " + metres(best_free));
  }

  if (!learned.empty() && has(n.perturbations, "noisy_heading")) {
    bool holds = true;
    std::string ev;
    for (const auto& m : learned) {
      const auto* nh = c.base(m, "noisy_heading");
      if (!nh) continue;
      std::string worst = "noisy_heading";
      double worst_pct = nh->pct_delta();
      for (const auto& p : n.perturbations)
        if (const auto* cell = c.base(m, p); cell && cell->uses && cell->pct_delta() > worst_pct) {
          worst = p;
          worst_pct = cell->pct_delta();
        }
      holds = holds && worst == "noisy_heading";
      ev += (ev.empty() ? "" : "; ") + m + ": worst " + worst + " " + pct(worst_pct);
    }
    add(out, "the learned models degrade most under noisy heading", holds, ev);

    if (has(n.models, "cv")) {
      holds = true;
      ev.clear();
      for (const auto& m : learned)
        if (const auto* nh = c.base(m, "noisy_heading")) {
          holds = holds && nh->min_ade > c.original("cv");
          ev += (ev.empty() ? "" : ", ") + m + " " + metres(nh->min_ade);
        }
      add(out, "under noisy heading every learned model is worse than constant velocity", holds,
          "minADE under noisy heading: " + ev + "; constant velocity: " + metres(c.original("cv")));
    }
  }

  if (has(learned, "motioncnn") && learned.size() > 1 && has(n.perturbations, "late_detection")) {
    bool holds = true;
    std::string ev;
    const double mc = c.base("motioncnn", "late_detection")->pct_delta();
    for (const auto& m : learned) {
      const auto* cell = c.base(m, "late_detection");
      ev += (ev.empty() ? "" : ", ") + m + " " + pct(cell->pct_delta());
      if (m != "motioncnn" && cell->uses) holds = holds && mc > cell->pct_delta();
    }
    add(out, "late detection hurts MotionCNN (which sees no velocities) most among the learned models", holds,
        "%Δ under late detection: " + ev);
  }

  {
    bool holds = !learned.empty();
    std::string ev, low;
    double lowest = INFINITY;
    for (const auto& m : learned)
      for (const auto& p : n.perturbations)
        if (const auto* cell = c.base(m, p); cell && cell->uses) {
          holds = holds && cell->share_improved >= kSomeShare;
          if (cell->share_improved < lowest) {
            lowest = cell->share_improved;
            low = m + " under " + p;
          }
        }
    if (!learned.empty())
      add(out, "some trajectories get better when the input is degraded", holds,
          "lowest share improved: " + share(lowest) + " (" + low + "); 'some' is at least 1% for every learned model and perturbation it reads");
  }

  if (!n.retrained.empty()) {
    int pairs = 0, reduced = 0, nearly = 0, nh_pairs = 0, keeps = 0, halved = 0, cross = 0;
    std::string missed, not_nearly, kept_ev;
    for (const auto& m : learned)
      for (const auto& p : n.perturbations) {
        const auto* r = c.ret(m, p, p);
        const auto* b = c.base(m, p);
        const auto* ro = c.ret(m, p, "original");
        if (!r || !b || !ro) continue;
        ++pairs;
        if (r->pct_delta() < b->pct_delta()) ++reduced;
        else missed += (missed.empty() ? "" : ", ") + m + "/" + p + " " + pct(b->pct_delta()) + " → " + pct(r->pct_delta());
        if (p == "noisy_heading") {
          ++nh_pairs;
          if (r->pct_delta() * kNearlyRemovedFactor < b->pct_delta()) ++nearly;
          not_nearly += (not_nearly.empty() ? "" : ", ") + m + " " + pct(b->pct_delta()) + " → " + pct(r->pct_delta());
        }
        const double change = 100.0 * (ro->min_ade - c.original(m)) / c.original(m);
        if (std::abs(change) <= kKeepsAccuracyPct) ++keeps;
        kept_ev += (kept_ev.empty() ? "" : ", ") + m + "/" + p + " " + pct(change);
        // Carry-over to the perturbations it was not trained on.
        for (const auto& [key, cell] : n.retrained) {
          const auto& [rm, rt, re] = key;
          if (rm != m || rt != p || re == p || re == "original" || !cell.uses) continue;
          const auto* bq = c.base(m, re);
          if (!bq || !(bq->pct_delta() > 0)) continue;
          ++cross;
          if (cell.pct_delta() <= 0.5 * bq->pct_delta()) ++halved;
        }
      }
    if (pairs > 0) {
      add(out, "retraining with the perturbation reduces its degradation", reduced == pairs,
          std::to_string(reduced) + " of " + std::to_string(pairs) + " retrained models degrade less than their base model" +
              (missed.empty() ? std::string() : "; not: " + missed));
      add(out, "retraining keeps the accuracy on original data (within 5% of the base model)", keeps == pairs,
          "change of minADE on original data: " + kept_ev);
    }
    if (nh_pairs > 0)
      add(out, "retraining with noisy heading nearly removes its degradation (cuts %Δ at least tenfold)", nearly == nh_pairs,
          "%Δ under noisy heading, base → retrained: " + not_nearly);
    if (cross > 0)
      add(out, "retraining on one perturbation does not make a model robust to the others", 2 * halved < cross,
          std::to_string(halved) + " of " + std::to_string(cross) +
              " (model, trained on, tested on another) pairs have their degradation at least halved; the finding holds when fewer than half do");
  }

  if (!n.retrained_share_better.empty()) {
    bool holds = true;
    std::string ev;
    for (const auto& [key, s] : n.retrained_share_better) {
      holds = holds && s >= kSomeShare;
      ev += (ev.empty() ? "" : ", ") + key.first + "/" + key.second + " " + share(s);
    }
    add(out, "on original data, some trajectories are predicted better after retraining than before", holds,
        "share of trajectories better with the retrained model: " + ev);
  }
  return out;
}

}  // namespace trajrobust
