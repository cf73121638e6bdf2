// Scoring submitted predictions: read each source, check it against the
// data's tracks to predict, then put every trajectory through the sweep's own
// metrics (compute_metrics, on the submission's steps) and reducer.
#include "trajrobust/score.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <unordered_map>

#include "datasets/womd/submission.h"
#include "trajrobust/batch.h"
#include "trajrobust/bytes.h"
#include "trajrobust/checksum.h"
#include "trajrobust/error.h"
#include "trajrobust/model_input.h"
#include "trajrobust/shard.h"

namespace trajrobust {

namespace {

using womd::ObjectPrediction;
using womd::PredictedTrajectory;
using womd::ScenarioPrediction;

constexpr std::size_t kPoints2Hz = 16;  // steps 15, 20, ..., 90
constexpr std::size_t kPoints10Hz = kFutureSteps;

// One source's predictions, indexed by scenario and object.
struct Source {
  const PredictionSource* spec = nullptr;
  std::vector<ScenarioPrediction> scenarios;
  std::unordered_map<std::string, std::size_t> by_scenario;
  std::map<std::pair<std::size_t, int32_t>, std::size_t> by_object;  // (scenario, object id) -> object
  std::vector<uint8_t> scenario_in_data;

  const ObjectPrediction* find(const std::string& scenario, int32_t object) const {
    const auto s = by_scenario.find(scenario);
    if (s == by_scenario.end()) return nullptr;
    const auto o = by_object.find({s->second, object});
    return o == by_object.end() ? nullptr : &scenarios[s->second].objects[o->second];
  }
};

std::string where(const ScenarioPrediction& s) { return s.file + ": scenario " + s.scenario_id; }

// The problems of one object's trajectories, or "" when it can be scored.
std::string trajectory_problem(const ObjectPrediction& o) {
  if (o.trajectories.empty()) return "no trajectories";
  if (o.trajectory_count > static_cast<uint64_t>(kMaxSubmittedTrajectories))
    return std::to_string(o.trajectory_count) + " trajectories, at most " + std::to_string(kMaxSubmittedTrajectories);
  const std::size_t n = o.trajectories.front().x.size();
  for (const auto& t : o.trajectories) {
    if (t.x.size() != t.y.size())
      return "a trajectory with " + std::to_string(t.x.size()) + " center_x and " + std::to_string(t.y.size()) + " center_y values";
    if (t.x.size() != kPoints2Hz && t.x.size() != kPoints10Hz)
      return "a trajectory of " + std::to_string(t.x.size()) +
             " points; expected 16 (2 Hz: steps 15, 20, ..., 90) or 80 (10 Hz: steps 11 ... 90)";
    if (t.x.size() != n) return "trajectories of " + std::to_string(n) + " and " + std::to_string(t.x.size()) + " points";
    if (!std::isfinite(t.confidence)) return "a non-finite confidence";
    for (std::size_t i = 0; i < t.x.size(); ++i)
      if (!std::isfinite(t.x[i]) || !std::isfinite(t.y[i])) return "a non-finite coordinate at point " + std::to_string(i);
  }
  return "";
}

Source read_source(const PredictionSource& spec, ScoreCheck& check) {
  Source src;
  src.spec = &spec;
  src.scenarios = womd::read_submission(spec.path);
  for (std::size_t i = 0; i < src.scenarios.size(); ++i) {
    const ScenarioPrediction& s = src.scenarios[i];
    if (s.scenario_id.empty()) {
      check.problems.push_back({s.file + ": a scenario prediction without a scenario_id", false});
      continue;
    }
    const auto [it, inserted] = src.by_scenario.emplace(s.scenario_id, i);
    if (!inserted) {
      check.problems.push_back({where(s) + ": predicted twice (also in " + src.scenarios[it->second].file + ")", false});
      continue;
    }
    for (std::size_t j = 0; j < s.objects.size(); ++j) {
      const ObjectPrediction& o = s.objects[j];
      const std::string at = where(s) + " object " + std::to_string(o.object_id) + ": ";
      if (!src.by_object.emplace(std::make_pair(i, o.object_id), j).second) {
        check.problems.push_back({at + "predicted twice", false});
        continue;
      }
      if (const std::string p = trajectory_problem(o); !p.empty()) check.problems.push_back({at + p, false});
    }
  }
  src.scenario_in_data.assign(src.scenarios.size(), 0);
  return src;
}

// One shard's tracks to predict against every source: missing scenarios and
// objects, and predicted objects that are not the scene's tracks to predict.
// Marks the scenarios it saw.
void check_shard(const std::string& path, std::vector<Source>& sources, ScoreCheck& check) {
  const auto sh = Shard::open(path);
  const auto ids = sh->column<int32_t>(shard::kAgentId);
  const auto predict = sh->column<uint8_t>(shard::kAgentPredict);
  for (uint32_t s = 0; s < sh->num_scenes(); ++s) {
    const SceneView v = sh->scene(s);
    const std::string scenario(v.scenario_id());
    std::vector<int32_t> targets;
    for (uint32_t a = v.agent_begin; a < v.agent_end; ++a)
      if (predict[a]) targets.push_back(ids[a]);
    if (targets.empty()) continue;
    std::vector<int32_t> sorted = targets;
    std::sort(sorted.begin(), sorted.end());
    for (Source& src : sources) {
      check.targets += targets.size();
      const auto it = src.by_scenario.find(scenario);
      if (it == src.by_scenario.end()) {
        check.problems.push_back({src.spec->path + ": scenario " + scenario + ": missing (" + std::to_string(targets.size()) +
                                      " tracks to predict, from " + path + ")",
                                  true});
        check.missing += targets.size();
        continue;
      }
      src.scenario_in_data[it->second] = 1;
      const ScenarioPrediction& sp = src.scenarios[it->second];
      for (int32_t id : targets) {
        if (src.by_object.count({it->second, id})) {
          ++check.predicted;
        } else {
          check.problems.push_back({where(sp) + " object " + std::to_string(id) + ": a track to predict with no prediction", true});
          ++check.missing;
        }
      }
      for (const auto& o : sp.objects)
        if (!std::binary_search(sorted.begin(), sorted.end(), o.object_id))
          check.problems.push_back({where(sp) + " object " + std::to_string(o.object_id) + ": not in tracks_to_predict", false});
    }
  }
}

// After every shard: the predicted scenarios none of them had.
void check_unseen(const std::vector<Source>& sources, ScoreCheck& check) {
  for (const Source& src : sources)
    for (std::size_t i = 0; i < src.scenarios.size(); ++i)
      if (!src.scenario_in_data[i] && !src.scenarios[i].scenario_id.empty() &&
          src.by_scenario.at(src.scenarios[i].scenario_id) == i)
        check.problems.push_back({where(src.scenarios[i]) + ": not in the data, or it has no tracks to predict", false});
}

// Indices into cfg.predictions: original first (the reducer's deltas are against it), then as given.
std::vector<std::size_t> in_reducer_order(const ScoreConfig& cfg) {
  std::vector<std::size_t> order;
  for (std::size_t i = 0; i < cfg.predictions.size(); ++i)
    if (cfg.predictions[i].perturbation.kind == PerturbationKind::kOriginal) order.insert(order.begin(), i);
    else order.push_back(i);
  return order;
}

void check_config(const ScoreConfig& cfg) {
  if (cfg.model.empty()) throw Error("--model: needs a name for the model column");
  if (cfg.predictions.empty()) throw Error("--predictions: none given");
  int originals = 0;
  for (std::size_t i = 0; i < cfg.predictions.size(); ++i) {
    originals += cfg.predictions[i].perturbation.kind == PerturbationKind::kOriginal;
    for (std::size_t j = 0; j < i; ++j)
      if (cfg.predictions[i].perturbation.label == cfg.predictions[j].perturbation.label)
        throw Error("--predictions: '" + cfg.predictions[i].perturbation.label + "' listed twice");
  }
  if (originals != 1) throw Error("--predictions: needs exactly one original=PATH (every delta is against it)");
  if (cfg.shards.empty()) throw Error("--data: no shards");
}

// A source's trajectories of the batch's targets into `pred` (world frame,
// modes ranked by confidence, fewer than `pred.modes` padded with the best);
// `form[s]` says which steps slot s is scored at, 0 where nothing is predicted.
void fill(const Source& src, const AgentBatch& b, Prediction& pred, std::vector<int>& form, std::vector<uint8_t>& entries) {
  const auto& mask2 = scored_step_mask(ScoredSteps::kSubmission2Hz);
  std::vector<int> steps2;
  for (int t = 0; t < kFutureSteps; ++t)
    if (mask2[static_cast<std::size_t>(t)]) steps2.push_back(t);
  for (int s = 0; s < b.size(); ++s) {
    form[static_cast<std::size_t>(s)] = 0;
    entries[static_cast<std::size_t>(s)] = 0;
    const ObjectPrediction* o = src.find(std::string(b.scenario_id(s)), b.agent_id(s));
    if (!o || !trajectory_problem(*o).empty()) continue;
    std::vector<const PredictedTrajectory*> ranked;
    for (const auto& t : o->trajectories) ranked.push_back(&t);
    std::stable_sort(ranked.begin(), ranked.end(), [](auto* a, auto* c) { return a->confidence > c->confidence; });
    const bool hz2 = ranked.front()->x.size() == kPoints2Hz;
    form[static_cast<std::size_t>(s)] = hz2 ? 2 : 10;
    entries[static_cast<std::size_t>(s)] = static_cast<uint8_t>(std::min<std::size_t>(ranked.size(), static_cast<std::size_t>(pred.modes)));
    for (int m = 0; m < pred.modes; ++m) {
      const PredictedTrajectory& t = *ranked[std::min<std::size_t>(static_cast<std::size_t>(m), ranked.size() - 1)];
      float* x = &pred.x[pred.at(s, m)];
      float* y = &pred.y[pred.at(s, m)];
      std::fill(x, x + kFutureSteps, 0.f);
      std::fill(y, y + kFutureSteps, 0.f);
      for (std::size_t i = 0; i < t.x.size(); ++i) {
        const std::size_t step = hz2 ? static_cast<std::size_t>(steps2[i]) : i;
        x[step] = t.x[i];
        y[step] = t.y[i];
      }
      pred.prob[static_cast<std::size_t>(s) * pred.modes + m] = m < static_cast<int>(ranked.size()) ? t.confidence : 0.f;
    }
  }
}

}  // namespace

struct LoadedPredictions::Impl {
  std::vector<Source> sources;
  ScoreCheck check;
  std::vector<std::size_t> share;  // the shards checked and scored (indices into the config's shards)
};
struct ScoreAccess {
  static const LoadedPredictions::Impl& of(const LoadedPredictions& l) { return *l.impl_; }
};

LoadedPredictions::LoadedPredictions(const ScoreConfig& cfg, ReadOnly) : impl_(std::make_unique<Impl>()) {
  check_config(cfg);
  impl_->sources.reserve(cfg.predictions.size());
  for (const auto& p : cfg.predictions) impl_->sources.push_back(read_source(p, impl_->check));
}

LoadedPredictions::LoadedPredictions(const ScoreConfig& cfg) : LoadedPredictions(cfg, ReadOnly::kReadOnly) {
  for (std::size_t i = 0; i < cfg.shards.size(); ++i) {
    check_shard(cfg.shards[i], impl_->sources, impl_->check);
    impl_->share.push_back(i);
  }
  check_unseen(impl_->sources, impl_->check);
}
LoadedPredictions::~LoadedPredictions() = default;
const ScoreCheck& LoadedPredictions::check() const { return impl_->check; }

namespace {

void put_problems(ByteWriter& w, const std::vector<ScoreProblem>& problems, std::size_t from) {
  w.put(static_cast<uint64_t>(problems.size() - from));
  for (std::size_t i = from; i < problems.size(); ++i) {
    w.put_string(problems[i].text);
    w.put(static_cast<uint8_t>(problems[i].missing));
  }
}

void get_problems(ByteReader& r, std::vector<ScoreProblem>& problems) {
  const auto n = r.get<uint64_t>();
  r.need(n);  // at least a byte each: a count cannot allocate beyond the message
  for (uint64_t i = 0; i < n; ++i) {
    ScoreProblem p;
    p.text = r.get_string();
    p.missing = r.get<uint8_t>() != 0;
    problems.push_back(std::move(p));
  }
}

}  // namespace

void LoadedPredictions::check_share(const ScoreConfig& cfg, const std::vector<std::size_t>& share) {
  Impl& m = *impl_;
  Cluster& job = cluster();
  // This rank's findings, shard by shard: (shard index, its problems), the
  // counts, and the scenarios its shards had.
  ByteWriter w;
  ScoreCheck own;
  w.put(static_cast<uint64_t>(share.size()));
  for (const std::size_t i : share) {
    if (i >= cfg.shards.size()) throw Error("score: a share beyond the data's " + std::to_string(cfg.shards.size()) + " shards");
    const std::size_t from = own.problems.size();
    check_shard(cfg.shards[i], m.sources, own);
    w.put(static_cast<uint64_t>(i));
    put_problems(w, own.problems, from);
  }
  w.put(own.targets);
  w.put(own.predicted);
  w.put(own.missing);
  for (const Source& src : m.sources) w.out.append(src.scenario_in_data.begin(), src.scenario_in_data.end());
  const std::vector<std::string> all = job.gather(w.out);

  ByteWriter whole;  // rank 0's: the check as one process makes it
  if (job.root()) {
    std::vector<std::vector<ScoreProblem>> by_shard(cfg.shards.size());
    for (std::size_t rank = 0; rank < all.size(); ++rank) {
      const std::string where = "rank " + std::to_string(rank) + "'s check";
      ByteReader r{all[rank], where, "a score check"};
      const auto shards = r.get<uint64_t>();
      for (uint64_t k = 0; k < shards; ++k) {
        const auto i = r.get<uint64_t>();
        if (i >= by_shard.size()) throw Error(where + ": shard " + std::to_string(i) + " is not in the data");
        get_problems(r, by_shard[static_cast<std::size_t>(i)]);
      }
      m.check.targets += r.get<uint64_t>();
      m.check.predicted += r.get<uint64_t>();
      m.check.missing += r.get<uint64_t>();
      for (Source& src : m.sources) {
        r.need(src.scenario_in_data.size());
        for (std::size_t s = 0; s < src.scenario_in_data.size(); ++s) src.scenario_in_data[s] |= static_cast<uint8_t>(all[rank][r.at + s]);
        r.at += src.scenario_in_data.size();
      }
      if (r.at != all[rank].size()) throw Error(where + ": " + std::to_string(all[rank].size() - r.at) + " bytes too many");
    }
    for (auto& p : by_shard) m.check.problems.insert(m.check.problems.end(), std::make_move_iterator(p.begin()), std::make_move_iterator(p.end()));
    check_unseen(m.sources, m.check);
    put_problems(whole, m.check.problems, 0);
    whole.put(m.check.targets);
    whole.put(m.check.predicted);
    whole.put(m.check.missing);
  }
  const std::string got = job.broadcast(whole.out);
  if (!job.root()) {
    const std::string where = "rank 0's check";
    ByteReader r{got, where, "a score check"};
    ScoreCheck c;
    get_problems(r, c.problems);
    c.targets = r.get<uint64_t>();
    c.predicted = r.get<uint64_t>();
    c.missing = r.get<uint64_t>();
    m.check = std::move(c);
  }
  m.share = share;
}

InputDigest LoadedPredictions::digest() const {
  uint32_t h = 0;
  auto add = [&h](const void* p, std::size_t n) { h = crc32(p, n, h); };
  uint64_t scenarios = 0, objects = 0;
  for (const Source& src : impl_->sources) {
    add(src.spec->perturbation.label.data(), src.spec->perturbation.label.size());
    for (const auto& s : src.scenarios) {
      ++scenarios;
      add(s.scenario_id.data(), s.scenario_id.size() + 1);
      for (const auto& o : s.objects) {
        ++objects;
        add(&o.object_id, sizeof o.object_id);
        add(&o.trajectory_count, sizeof o.trajectory_count);
        for (const auto& t : o.trajectories) {
          add(&t.confidence, sizeof t.confidence);
          add(t.x.data(), t.x.size() * sizeof(float));
          add(t.y.data(), t.y.size() * sizeof(float));
        }
      }
    }
  }
  const std::string hex = crc_hex(h);
  return {"predictions", hex,
          std::to_string(impl_->sources.size()) + " sources, " + std::to_string(scenarios) + " scenarios, " +
              std::to_string(objects) + " objects, crc32 " + hex};
}

ScoreResult run_score(const ScoreConfig& cfg) { return score_predictions(cfg, LoadedPredictions(cfg)); }

void refuse_problems(const ScoreConfig& cfg, const ScoreCheck& check) {
  const ScoreProblem* first = nullptr;
  for (const auto& p : check.problems)
    if (!cfg.allow_missing || !p.missing) {
      first = &p;
      break;
    }
  if (first)
    throw Error(first->text + (check.problems.size() > 1 ? " (and " + std::to_string(check.problems.size() - 1) +
                                                               " more problems: trajrobust score --check lists them)"
                                                         : ""));
}

ScoreResult score_predictions(const ScoreConfig& cfg, const LoadedPredictions& loaded) {
  const auto& sources = ScoreAccess::of(loaded).sources;
  const ScoreCheck& check = loaded.check();
  if (sources.size() != cfg.predictions.size()) throw Error("score: the predictions were loaded for another configuration");
  refuse_problems(cfg, check);
  std::vector<const Source*> by_column;
  std::vector<ReducerColumn> perts;
  for (const std::size_t i : in_reducer_order(cfg)) {
    perts.push_back({cfg.predictions[i].perturbation.label, cfg.predictions[i].perturbation.touches()});
    by_column.push_back(&sources[i]);
  }
  constexpr uint32_t kEverything = ~0u;  // an external model may read any input
  ScoreResult result{Reducer({{cfg.model, kEverything}}, perts, cfg.reducer), check};
  if (cfg.batch_size < 1) throw Error("--batch: must be at least 1");
  const int cap = cfg.batch_size;
  std::vector<std::string> shards;
  for (const std::size_t i : ScoreAccess::of(loaded).share) shards.push_back(cfg.shards.at(i));
  BatchReader reader(shards, cap, Verify::kStructure);
  AgentBatch batch(cap);
  ModelInput in(cap);
  const Perturbation original = parse_perturbation("original");
  Prediction pred(cap, kMaxSubmittedTrajectories);
  std::vector<int> form(static_cast<std::size_t>(cap));
  std::vector<uint8_t> entries(static_cast<std::size_t>(cap));
  std::vector<TrajectoryMetrics> all(static_cast<std::size_t>(cap)), hz2(static_cast<std::size_t>(cap));
  std::vector<TrajectoryMetrics> row(by_column.size());
  while (reader.next(batch)) {
    build_model_input(batch, original, 0, in);  // which targets are observed (scored as the sweep scores)
    std::vector<std::vector<TrajectoryMetrics>> per_column(by_column.size());
    for (std::size_t c = 0; c < by_column.size(); ++c) {
      fill(*by_column[c], batch, pred, form, entries);
      // Each scoring only where a slot needs it: the 2 Hz steps for 16-point
      // trajectories, every step for 80-point ones and for unpredicted slots
      // (whose valid_future_steps per_trajectory.csv still reports).
      const auto end = form.begin() + batch.size();
      if (std::any_of(form.begin(), end, [](int f) { return f != 2; }))
        compute_metrics(batch, in, pred, cfg.compat, all.data(), ScoredSteps::kAll);
      if (std::find(form.begin(), end, 2) != end) compute_metrics(batch, in, pred, cfg.compat, hz2.data(), ScoredSteps::kSubmission2Hz);
      per_column[c].resize(static_cast<std::size_t>(batch.size()));
      for (int s = 0; s < batch.size(); ++s) {
        TrajectoryMetrics m = form[static_cast<std::size_t>(s)] == 2 ? hz2[static_cast<std::size_t>(s)] : all[static_cast<std::size_t>(s)];
        if (form[static_cast<std::size_t>(s)] == 0) m.scored = false;  // not predicted (--allow-missing)
        per_column[c][static_cast<std::size_t>(s)] = m;
      }
      compute_waymo_metrics(batch, pred, entries.data(), per_column[c].data());
    }
    for (int s = 0; s < batch.size(); ++s) {
      for (std::size_t c = 0; c < by_column.size(); ++c) row[c] = per_column[c][static_cast<std::size_t>(s)];
      result.reducer.add({std::string(batch.scenario_id(s)), batch.agent_id(s), batch.type[static_cast<std::size_t>(s)],
                          classify_track(batch, s)},
                         row);
    }
  }
  return result;
}

std::string describe_score(const ScoreConfig& cfg) {
  nlohmann::ordered_json config;
  config["data"] = cfg.data_labels.empty() ? cfg.shards : cfg.data_labels;
  config["shards"] = cfg.shards.size();
  config["models"] = {cfg.model};
  std::vector<std::string> labels;
  nlohmann::ordered_json predictions;
  for (const std::size_t i : in_reducer_order(cfg)) {
    labels.push_back(cfg.predictions[i].perturbation.label);
    predictions[cfg.predictions[i].perturbation.label] = cfg.predictions[i].path;
  }
  config["perturbations"] = labels;
  config["predictions"] = predictions;
  config["metric_compat"] = cfg.compat == MetricCompat::kIfac23 ? "ifac23" : "standard";
  config["bin_width"] = cfg.reducer.bin_width;
  config["allow_missing"] = cfg.allow_missing;
  config["trajrobust_version"] = TRAJROBUST_VERSION;
  return config.dump();
}

}  // namespace trajrobust
