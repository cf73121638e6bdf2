// The study's Figure 4: one scene, the example model's six modes under original
// and perturbed input, before and after retraining, exported as example.json
// for tools/plot_study.py.
#include <algorithm>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>

#include "kernels/kernels.h"
#include "src/study/results.h"
#include "src/study/study_internal.h"
#include "trajrobust/batch.h"
#include "trajrobust/error.h"
#include "trajrobust/io.h"
#include "trajrobust/metrics.h"
#include "trajrobust/model_input.h"
#include "trajrobust/predictor.h"
#include "trajrobust/shard.h"

namespace trajrobust::study {

namespace {

using json = nlohmann::ordered_json;

// Metres around the target that the figure shows (road features are clipped to it).
constexpr float kViewRadius = 80.f;

struct Choice {
  std::string scenario_id;
  int agent_id = 0;
  std::string why;
};

Choice parse_choice(const std::string& text) {
  const auto colon = text.rfind(':');
  Choice c;
  try {
    if (colon == std::string::npos || colon == 0) throw std::invalid_argument("");
    std::size_t used = 0;
    c.agent_id = std::stoi(text.substr(colon + 1), &used);
    if (used != text.size() - colon - 1) throw std::invalid_argument("");
  } catch (const std::exception&) {
    throw Error("--example: '" + text + "' is not SCENARIO_ID:AGENT_ID");
  }
  c.scenario_id = text.substr(0, colon);
  c.why = "chosen with --example";
  return c;
}

// The vehicle whose degradation retraining reduces most under every perturbation
// the example model was retrained on, among those the base model predicts at
// least as well as the median on original input (so the example shows the
// perturbation, not a hard case).
Choice pick(const StudyLayout& layout) {
  const std::string& m = layout.plan->example_model;
  const std::string base = layout.eval_dir("base");
  struct Acc {
    double base_original = 0, score = INFINITY;
    int perts = 0;
    bool vehicle = false;
  };
  std::map<std::pair<std::string, int>, Acc> acc;
  std::vector<double> originals;
  for (const auto& t : load_trajectories(base, m, "original")) {
    auto& a = acc[{t.scenario_id, t.agent_id}];
    a.base_original = t.min_ade;
    a.vehicle = t.type == "vehicle";
    originals.push_back(t.min_ade);
  }
  if (originals.empty()) throw Error(base + "/per_trajectory.csv: no scored trajectory of " + m + " to pick an example from");
  std::sort(originals.begin(), originals.end());
  const double median = originals[originals.size() / 2];
  int used = 0;
  for (const auto& [p, models] : layout.retrained_in_order()) {
    if (std::find(models.begin(), models.end(), m) == models.end()) continue;
    ++used;
    std::map<std::pair<std::string, int>, double> base_delta;
    for (const auto& t : load_trajectories(base, m, p)) base_delta[{t.scenario_id, t.agent_id}] = t.min_ade - t.min_ade_original;
    for (const auto& t : load_trajectories(layout.eval_dir(p), m, p)) {
      const auto it = base_delta.find({t.scenario_id, t.agent_id});
      auto ai = acc.find({t.scenario_id, t.agent_id});
      if (it == base_delta.end() || ai == acc.end()) continue;
      ai->second.score = std::min(ai->second.score, it->second - (t.min_ade - t.min_ade_original));
      ai->second.perts++;
    }
  }
  const std::pair<std::string, int>* best = nullptr;
  double best_score = -INFINITY;
  for (const auto& [key, a] : acc)  // map order: canonical, so ties go to the first
    if (a.vehicle && a.perts == used && a.base_original <= median && a.score > best_score) {
      best = &key;
      best_score = a.score;
    }
  if (best == nullptr)  // no vehicle qualifies: take the first scored trajectory
    for (const auto& [key, a] : acc)
      if (a.perts == used) {
        best = &key;
        break;
      }
  if (best == nullptr) throw Error(base + ": no trajectory scored under every perturbation to pick an example from");
  char why[200];
  std::snprintf(why, sizeof why,
                "picked: the vehicle whose degradation retraining reduces most (by at least %.2f m under each "
                "perturbation) among those the base model predicts at least as well as the median (%.2f m)",
                best_score, median);
  return {best->first, best->second, why};
}

json point(float x, float y) { return json::array({std::round(x * 100.f) / 100.f, std::round(y * 100.f) / 100.f}); }

}  // namespace

void write_example(const StudyLayout& layout, const std::vector<std::string>& test_shards, const std::string& out_path) {
  const StudyConfig& cfg = *layout.config;
  const Choice choice = cfg.example.empty() ? pick(layout) : parse_choice(cfg.example);

  // Find the target in the test data.
  AgentBatch batch(kDefaultBatchSize);
  std::shared_ptr<const Shard> shard;
  uint32_t scene_index = 0;
  for (const auto& path : test_shards) {
    auto s = Shard::open(path);
    for (uint32_t si = 0; si < s->num_scenes() && !shard; ++si) {
      const SceneView sv = s->scene(si);
      if (sv.scenario_id() != choice.scenario_id) continue;
      for (uint32_t agent : s->target_agents())
        if (agent >= sv.agent_begin && agent < sv.agent_end && s->column<int32_t>(shard::kAgentId)[agent] == choice.agent_id) {
          batch.push(s, agent);
          shard = s;
          scene_index = si;
          break;
        }
    }
    if (shard) break;
  }
  if (!shard)
    throw Error(std::string(cfg.example.empty() ? "example" : "--example") + ": no track to predict " +
                std::to_string(choice.agent_id) + " in scene '" + choice.scenario_id + "' of the test data");

  const Scene scene = shard->materialize(scene_index);
  const std::string& model = layout.plan->example_model;
  json j;
  j["scenario_id"] = choice.scenario_id;
  j["agent_id"] = choice.agent_id;
  j["model"] = model;
  j["choice"] = choice.why;
  const int t = kCurrentStep;
  const AgentTrack* target = nullptr;
  for (const auto& a : scene.agents)
    if (a.id == choice.agent_id) target = &a;
  const float cx = target->x[t], cy = target->y[t];
  json road = json::array();
  for (const auto& f : scene.map) {
    json pts = json::array();
    bool near = false;
    for (const auto& p : f.points) {
      pts.push_back(point(p.x, p.y));
      near = near || std::hypot(p.x - cx, p.y - cy) < kViewRadius;
    }
    if (near) road.push_back({{"kind", std::string(map_kind_name(f.kind))}, {"points", pts}});
  }
  j["road"] = road;
  json agents = json::array();
  for (const auto& a : scene.agents) {
    if (!a.valid[t] || a.id == choice.agent_id || std::hypot(a.x[t] - cx, a.y[t] - cy) > kViewRadius) continue;
    agents.push_back({{"type", std::string(agent_type_name(a.type))},
                      {"x", a.x[t]}, {"y", a.y[t]}, {"heading", a.heading[t]}, {"length", a.length}, {"width", a.width}});
  }
  j["agents"] = agents;
  json future = json::array(), history = json::array();
  for (int s = 0; s < kSteps; ++s)
    if (target->valid[s]) (s <= t ? history : future).push_back(point(target->x[s], target->y[s]));
  j["target"] = {{"type", std::string(agent_type_name(target->type))}, {"length", target->length},
                 {"width", target->width}, {"history", history}, {"future", future}};

  // Panels: the base model on original and each perturbation, then each
  // retrained model on original and on its perturbation.
  struct Panel {
    std::string weights, perturbation;
  };
  std::vector<Panel> panels = {{"base", "original"}};
  for (const auto& p : layout.plan->study) panels.push_back({"base", p.label});
  for (const auto& p : layout.plan->study) {
    const auto& models = layout.retrained.at(p.label);
    if (std::find(models.begin(), models.end(), model) == models.end()) continue;
    panels.push_back({p.label, "original"});
    panels.push_back({p.label, p.label});
  }
  json out_panels = json::array();
  const auto& k = kernels::kernels();
  for (const auto& panel : panels) {
    ModelOptions o;
    o.weights_dir = layout.model_dir(panel.weights);
    o.precision = cfg.precision;
    const auto predictor = make_predictor(model, o);
    const Perturbation pert = parse_perturbation(panel.perturbation);
    ModelInput in(batch.capacity());
    build_model_input(batch, pert, cfg.seed, in);
    Prediction pred(batch.capacity(), predictor->modes());
    predictor->predict(in, pred);
    pred.to_world(in);
    TrajectoryMetrics metrics[kDefaultBatchSize];
    compute_metrics(batch, in, pred, MetricCompat::kStandard, metrics);
    json modes = json::array();
    for (int mo = 0; mo < pred.modes; ++mo) {
      json pts = json::array();
      for (int s = 0; s < kFutureSteps; ++s) pts.push_back(point(pred.x[pred.at(0, mo) + s], pred.y[pred.at(0, mo) + s]));
      modes.push_back({{"probability", pred.prob[static_cast<std::size_t>(mo)]}, {"points", pts}});
    }
    // The history as the model saw it, back in the world frame.
    json seen = json::array();
    for (int s = 0; s < kHistorySteps; ++s) {
      if (!in.valid[in.at(0, s)]) continue;
      float wx = 0, wy = 0;
      k.from_frame(&in.x[in.at(0, s)], &in.y[in.at(0, s)], &wx, &wy, 1, in.frame[0]);
      seen.push_back(point(wx, wy));
    }
    out_panels.push_back({{"weights", panel.weights},
                          {"perturbation", panel.perturbation},
                          {"road_given", !in.map_removed()},
                          {"heading", in.frame_heading[0]},
                          {"history_seen", seen},
                          {"min_ade", metrics[0].scored ? json(metrics[0].min_ade) : json()},
                          {"modes", modes}});
  }
  j["panels"] = out_panels;
  write_file_atomic(out_path, j.dump(1) + "\n");
}

}  // namespace trajrobust::study
