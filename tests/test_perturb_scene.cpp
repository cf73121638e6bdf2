// The scene path and the batch path of every perturbation agree: perturbing a
// scene in the world frame and building a target's input without a
// perturbation gives the input that perturbing on the fly gives.
#include <gtest/gtest.h>

#include <cstring>

#include "datasets/synthetic/generator.h"
#include "tests/test_util.h"
#include "trajrobust/batch.h"
#include "trajrobust/error.h"
#include "trajrobust/features.h"
#include "trajrobust/model_config.h"
#include "trajrobust/model_input.h"
#include "trajrobust/perturbation.h"
#include "trajrobust/rasterizer.h"
#include "trajrobust/scene_context.h"

namespace trajrobust {
namespace {

constexpr uint64_t kSeed = 7;

// Every kind at its defaults, and the study's heading offset with noise on top.
std::vector<Perturbation> every_kind() {
  std::vector<Perturbation> out;
  for (const auto& s : perturbation_specs()) out.push_back(parse_perturbation(s.name));
  out.push_back(parse_perturbation("noisy_heading:deg=30,sigma_deg=20"));
  out.push_back(parse_perturbation("history_length:k=4"));
  return out;
}

template <class V>
void expect_same(const V& a, const V& b, const std::string& what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  if (a.empty()) return;  // memcmp may not be given an empty vector's null data()
  EXPECT_EQ(std::memcmp(a.data(), b.data(), a.size() * sizeof(a[0])), 0) << what;
}

// Everything a model reads of one target, copied out of the engine's buffers.
struct TargetInputs {
  std::vector<float> history;  // x, y, heading, vx, vy
  std::vector<uint8_t> valid;
  std::vector<float> frame;
  int last = -1;
  SceneContext near, all;      // within the raster's radius (no map), and everything
  std::vector<float> raster;
  MultipathInputs mp;
};

TargetInputs inputs_of(const ModelInput& in, int slot, const MultipathConfig& mpc) {
  TargetInputs t;
  for (const auto* v : {&in.x, &in.y, &in.heading, &in.vx, &in.vy})
    t.history.insert(t.history.end(), v->begin() + in.at(slot, 0), v->begin() + in.at(slot, 0) + kHistorySteps);
  t.valid.assign(in.valid.begin() + in.at(slot, 0), in.valid.begin() + in.at(slot, 0) + kHistorySteps);
  t.last = in.last_observed[slot];
  if (t.last < 0) return t;
  const auto& f = in.frame[slot];
  t.frame = {f.x0, f.y0, f.cos_h, f.sin_h, in.frame_heading[slot]};
  t.all.build(in, slot);
  t.raster.resize(static_cast<std::size_t>(raster::kChannels) * raster::kPixels);
  rasterize(in, slot, RasterBackend::kEmbree, t.near, t.raster.data());
  SceneContext scratch;
  multipath_features(in, slot, mpc, scratch, t.mp);
  return t;
}

void expect_same_context(const SceneContext& a, const SceneContext& b, const std::string& what) {
  expect_same(a.agent_type, b.agent_type, what + " agent types");
  expect_same(a.agent_width, b.agent_width, what + " agent widths");
  for (auto m : {&SceneContext::ax, &SceneContext::ay, &SceneContext::aheading, &SceneContext::avx, &SceneContext::avy})
    expect_same(a.*m, b.*m, what + " agents");
  expect_same(a.avalid, b.avalid, what + " agent validity");
  expect_same(a.feature_kind, b.feature_kind, what + " feature kinds");
  expect_same(a.feature_subtype, b.feature_subtype, what + " feature subtypes");
  expect_same(a.point_offsets, b.point_offsets, what + " feature points");
  expect_same(a.px, b.px, what + " map x");
  expect_same(a.py, b.py, what + " map y");
}

void expect_same_inputs(const TargetInputs& a, const TargetInputs& b, const std::string& what) {
  ASSERT_EQ(a.last, b.last) << what;
  expect_same(a.history, b.history, what + " history");
  expect_same(a.valid, b.valid, what + " validity");
  expect_same(a.frame, b.frame, what + " frame");
  if (a.last < 0) return;
  expect_same_context(a.all, b.all, what + " context");
  expect_same_context(a.near, b.near, what + " raster context");
  expect_same(a.raster, b.raster, what + " raster");
  EXPECT_EQ(a.mp.n_agents, b.mp.n_agents) << what;
  EXPECT_EQ(a.mp.n_segments, b.mp.n_segments) << what;
  expect_same(a.mp.target, b.mp.target, what + " MultiPath++ target");
  expect_same(a.mp.agents, b.mp.agents, what + " MultiPath++ agents");
  expect_same(a.mp.segments, b.mp.segments, what + " MultiPath++ segments");
}

// One shard of generated scenes (maps with signals, several targets each), so
// the map and agent draws are numbered by rows that do not start at 0.
struct GeneratedShard {
  testing::TempDir tmp;
  std::shared_ptr<const Shard> shard;
  GeneratedShard() {
    std::vector<Scene> scenes;
    for (uint64_t i = 0; i < 3; ++i) scenes.push_back(synth::generate_scene(11, i));
    write_shard(tmp.file("a.trs"), scenes);
    shard = Shard::open(tmp.file("a.trs"));
  }
};

TEST(PerturbScene, EveryKindGivesTheBatchPathsInputs) {
  GeneratedShard g;
  const auto mpc = MultipathConfig::from_json(architecture("multipath"));
  const Perturbation original = parse_perturbation("original");
  int compared = 0;
  for (const Perturbation& p : every_kind()) {
    for (uint32_t s = 0; s < g.shard->num_scenes(); ++s) {
      const SceneView view = g.shard->scene(s);
      const Scene scene = g.shard->materialize(s);
      for (uint32_t a = view.agent_begin; a < view.agent_end; ++a) {
        if (!g.shard->column<uint8_t>(shard::kAgentPredict)[a]) continue;
        // The batch path: the target in the original shard, perturbed on the fly.
        AgentBatch batch(1);
        batch.push(g.shard, a);
        ModelInput in(1);
        build_model_input(batch, p, kSeed, in);
        const TargetInputs on_the_fly = inputs_of(in, 0, mpc);
        // The scene path: the scene perturbed for this target, written, read back unperturbed.
        const int local = static_cast<int>(a - view.agent_begin);
        const Scene perturbed = perturb_scene(scene, p, kSeed, {view.agent_begin, view.feature_begin, local});
        testing::TempDir tmp;
        write_shard(tmp.file("b.trs"), std::span(&perturbed, 1));
        const auto sh = Shard::open(tmp.file("b.trs"), Verify::kFull);
        uint32_t row = sh->num_agents();
        for (uint32_t b = 0; b < sh->num_agents(); ++b)
          if (sh->column<int32_t>(shard::kAgentId)[b] == scene.agents[static_cast<std::size_t>(local)].id) row = b;
        ASSERT_LT(row, sh->num_agents());
        AgentBatch batch2(1);
        batch2.push(sh, row);
        ModelInput in2(1);
        build_model_input(batch2, original, kSeed, in2);
        expect_same_inputs(on_the_fly, inputs_of(in2, 0, mpc), p.label + " scene " + scene.scenario_id);
        ++compared;
      }
    }
  }
  EXPECT_GT(compared, 3 * static_cast<int>(every_kind().size()));
}

// What perturb_scene changes, and what it keeps.
TEST(PerturbScene, ChangesOnlyWhatThePerturbationTouches) {
  GeneratedShard g;
  const Scene scene = g.shard->materialize(1);
  int targets = 0;
  for (const auto& t : scene.agents) targets += t.predict;
  ASSERT_GT(targets, 1);

  // late_detection: every target keeps only its current step; the future and the rest stay.
  const Scene late = perturb_scene(scene, parse_perturbation("late_detection"), kSeed);
  ASSERT_EQ(late.agents.size(), scene.agents.size());
  EXPECT_EQ(late.map.size(), scene.map.size());
  EXPECT_EQ(late.signals.size(), scene.signals.size());
  for (std::size_t a = 0; a < scene.agents.size(); ++a) {
    const auto &before = scene.agents[a], &after = late.agents[a];
    EXPECT_EQ(before.id, after.id);
    for (int t = 0; t < kSteps; ++t) {
      const bool dropped = before.predict && t < kCurrentStep;
      EXPECT_EQ(after.valid[t], dropped ? 0 : before.valid[t]) << a << " " << t;
      EXPECT_EQ(after.x[t], before.x[t]);
    }
  }

  // missing_road: no map, no signal of a lane; agents as recorded.
  const Scene road = perturb_scene(scene, parse_perturbation("missing_road"), kSeed);
  EXPECT_TRUE(road.map.empty());
  EXPECT_TRUE(road.signals.empty());
  ASSERT_EQ(road.agents.size(), scene.agents.size());
  EXPECT_EQ(std::memcmp(road.agents[0].x.data(), scene.agents[0].x.data(), sizeof(float) * kSteps), 0);

  // noisy_heading: only the targets' heading at their last observation moves, by 90 degrees.
  const Scene turned = perturb_scene(scene, parse_perturbation("noisy_heading"), kSeed);
  for (std::size_t a = 0; a < scene.agents.size(); ++a)
    for (int t = 0; t < kSteps; ++t) {
      const bool moved = scene.agents[a].predict && t == kCurrentStep && scene.agents[a].valid[t];
      if (moved)
        EXPECT_NEAR(std::remainder(turned.agents[a].heading[t] - scene.agents[a].heading[t], 2 * M_PI), M_PI / 2, 1e-5);
      else
        EXPECT_EQ(turned.agents[a].heading[t], scene.agents[a].heading[t]);
    }

  // agent_removal never removes a track to predict, and keeps the SDC index right.
  const Scene fewer = perturb_scene(scene, parse_perturbation("agent_removal:fraction=1"), kSeed);
  EXPECT_EQ(static_cast<int>(fewer.agents.size()), targets);
  for (const auto& t : fewer.agents) EXPECT_TRUE(t.predict);

  // A target that is not a track to predict is refused.
  int other = -1;
  for (std::size_t a = 0; a < scene.agents.size(); ++a)
    if (!scene.agents[a].predict) other = static_cast<int>(a);
  ASSERT_GE(other, 0);
  EXPECT_THROW(perturb_scene(scene, parse_perturbation("original"), kSeed, {0, 0, other}), Error);
}

}  // namespace
}  // namespace trajrobust
