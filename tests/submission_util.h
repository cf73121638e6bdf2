// Submissions in Waymo's format for the tests that score them (test_score.cpp,
// test_mpi.cpp): the wire bytes, and predictions made from the data's truth.
#pragma once

#include <array>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "datasets/womd/protowire.h"
#include "datasets/womd/submission.h"
#include "trajrobust/data_dir.h"
#include "trajrobust/shard.h"

namespace trajrobust::testing {

using womd::ObjectPrediction;
using womd::PredictedTrajectory;
using womd::ScenarioPrediction;

// A MotionChallengeSubmission's bytes (motion_submission.proto's field numbers).
inline std::string encode_submission(const std::vector<ScenarioPrediction>& scenarios) {
  womd::pb::Writer sub;
  sub.int_field(2, 1);  // submission_type: MOTION_PREDICTION
  for (const auto& s : scenarios) {
    womd::pb::Writer sp, set;
    sp.string_field(1, s.scenario_id);
    for (const auto& o : s.objects) {
      womd::pb::Writer obj;
      obj.int_field(1, o.object_id);
      for (const auto& t : o.trajectories) {
        womd::pb::Writer scored, traj;
        traj.packed_floats(2, t.x.data(), t.x.size());
        traj.packed_floats(3, t.y.data(), t.y.size());
        scored.message(1, traj);
        scored.float_field(2, t.confidence);
        obj.message(2, scored);
      }
      set.message(1, obj);
    }
    sp.message(2, set);
    sub.message(1, sp);
  }
  return {sub.bytes.begin(), sub.bytes.end()};
}


// The ground truth of every track to predict, by (scenario, id).
struct Truth {
  std::array<float, kSteps> x, y;
  std::array<uint8_t, kSteps> valid;
};
inline std::map<std::pair<std::string, int>, Truth> truths(const std::string& data) {
  std::map<std::pair<std::string, int>, Truth> out;
  for (const auto& path : list_shards({data})) {
    const auto sh = Shard::open(path);
    for (uint32_t s = 0; s < sh->num_scenes(); ++s) {
      const Scene scene = sh->materialize(s);
      for (const auto& t : scene.agents)
        if (t.predict) out[{scene.scenario_id, t.id}] = {t.x, t.y, t.valid};
    }
  }
  return out;
}

// Predictions that are the ground truth shifted by `offset` metres in x (16 or 80 points).
inline std::vector<ScenarioPrediction> shifted_truth(const std::string& data, float offset, std::size_t points) {
  std::map<std::string, ScenarioPrediction> by_scenario;
  for (const auto& [key, t] : truths(data)) {
    auto& sp = by_scenario[key.first];
    sp.scenario_id = key.first;
    ObjectPrediction o;
    o.object_id = key.second;
    PredictedTrajectory tr;
    tr.confidence = 0.9f;
    for (std::size_t i = 0; i < points; ++i) {
      const int step = points == 16 ? 15 + 5 * static_cast<int>(i) : kCurrentStep + 1 + static_cast<int>(i);
      tr.x.push_back(t.x[step] + offset);
      tr.y.push_back(t.y[step]);
    }
    o.trajectories.push_back(tr);
    // A worse, less confident second mode: minADE keeps the better one.
    for (auto& v : tr.x) v += 5.f;
    tr.confidence = 0.1f;
    o.trajectories.push_back(tr);
    sp.objects.push_back(o);
  }
  std::vector<ScenarioPrediction> out;
  for (auto& [id, sp] : by_scenario) out.push_back(sp);
  return out;
}

}  // namespace trajrobust::testing
