// Metrics against hand-computed cases, and the reducer's statistics and merge.
#include <gtest/gtest.h>

#include <cstring>

#include <cmath>
#include <limits>
#include <random>
#include <nlohmann/json.hpp>

#include "tests/test_util.h"
#include "trajrobust/batch.h"
#include "trajrobust/error.h"
#include "trajrobust/metrics.h"
#include "trajrobust/reducer.h"

namespace trajrobust {
namespace {

// One target moving along +x at 10 m/s from (0, 0); ground truth x = v t.
struct OneTarget {
  testing::TempDir tmp;
  AgentBatch batch{1};
  ModelInput in{1};
  Prediction pred;
  explicit OneTarget(int modes, float speed = 10.f) : pred(1, modes) {
    Scene s = testing::make_test_scene(1, 1, 0);
    AgentTrack& a = s.agents[0];
    a.predict = true;
    for (int t = 0; t < kSteps; ++t) {
      a.valid[t] = 1;
      a.x[t] = speed * static_cast<float>((t - kCurrentStep) * kStepSeconds);
      a.y[t] = 0;
      a.heading[t] = 0;
      a.vx[t] = speed;
      a.vy[t] = 0;
    }
    scene = s;
  }
  Scene scene;
  void load() {
    const std::vector<Scene> v = {scene};
    write_shard(tmp.file("m.trs"), v);
    BatchReader reader({tmp.file("m.trs")}, 1);
    reader.next(batch);
    build_model_input(batch, parse_perturbation("original"), 0, in);
  }
  // Prediction = ground truth + (dx, dy) for mode m.
  void offset(int m, float dx, float dy) {
    for (int k = 0; k < kFutureSteps; ++k) {
      pred.x[pred.at(0, m) + k] = scene.agents[0].x[kHistorySteps + k] + dx;
      pred.y[pred.at(0, m) + k] = scene.agents[0].y[kHistorySteps + k] + dy;
    }
  }
  TrajectoryMetrics run(MetricCompat c = MetricCompat::kStandard) {
    TrajectoryMetrics m;
    compute_metrics(batch, in, pred, c, &m);
    return m;
  }
};

TEST(Metrics, MinAdeIsTheBestModesMeanError) {
  OneTarget f(3);
  f.load();
  f.offset(0, 3, 4);   // 5 m off
  f.offset(1, 0, 1);   // 1 m off: the best
  f.offset(2, -2, 0);  // 2 m off
  const auto m = f.run();
  ASSERT_TRUE(m.scored);
  EXPECT_NEAR(m.min_ade, 1.0f, 1e-5f);
  for (float fde : m.min_fde) EXPECT_NEAR(fde, 1.0f, 1e-5f);
  EXPECT_EQ(m.valid_future, kFutureSteps);
}

TEST(Metrics, InvalidStepsAreSkippedOrCountedAsZeroInCompatMode) {
  OneTarget f(1);
  // Only the first 20 future steps are valid; the prediction is 2 m off there and 100 m off elsewhere.
  for (int k = 20; k < kFutureSteps; ++k) f.scene.agents[0].valid[kHistorySteps + k] = 0;
  f.load();
  f.offset(0, 0, 2);
  for (int k = 20; k < kFutureSteps; ++k) f.pred.y[f.pred.at(0, 0) + k] += 98;
  auto m = f.run();
  EXPECT_NEAR(m.min_ade, 2.0f, 1e-5f);
  EXPECT_EQ(m.valid_future, 20);
  EXPECT_EQ(m.miss[0], -1);  // 3 s is step 30: invalid
  EXPECT_TRUE(std::isnan(m.min_fde[2]));
  m = f.run(MetricCompat::kIfac23);
  EXPECT_NEAR(m.min_ade, 2.0f * 20 / 80, 1e-5f);
}

TEST(Metrics, NoValidFutureIsExcludedUnlessCompat) {
  OneTarget f(1);
  for (int k = 0; k < kFutureSteps; ++k) f.scene.agents[0].valid[kHistorySteps + k] = 0;
  f.load();
  f.offset(0, 1, 1);
  EXPECT_FALSE(f.run().scored);
  const auto m = f.run(MetricCompat::kIfac23);
  EXPECT_TRUE(m.scored);
  EXPECT_EQ(m.min_ade, 0.f);
}

TEST(Metrics, MissRateUsesSpeedScaledLateralAndLongitudinalThresholds) {
  OneTarget fast(1, 20.f);  // scale 1
  fast.load();
  fast.offset(0, 1.9f, 0.9f);  // inside 2.0 lon / 1.0 lat at 3 s
  auto m = fast.run();
  EXPECT_EQ(m.miss[0], 0);
  fast.offset(0, 0.f, 1.1f);  // lateral 1.1 > 1.0 at 3 s, < 1.8 at 5 s
  m = fast.run();
  EXPECT_EQ(m.miss[0], 1);
  EXPECT_EQ(m.miss[1], 0);
  EXPECT_EQ(m.miss[2], 0);

  OneTarget slow(1, 1.0f);  // below 1.4 m/s: thresholds halved
  slow.load();
  slow.offset(0, 0.f, 0.6f);  // > 0.5 lateral at 3 s
  m = slow.run();
  EXPECT_EQ(m.miss[0], 1);
  EXPECT_EQ(m.miss[2], 0);  // 1.5 m lateral at 8 s
  EXPECT_NEAR(miss_threshold_scale(6.2f), 0.75f, 1e-6f);
  EXPECT_EQ(miss_threshold_scale(0.f), 0.5f);
  EXPECT_EQ(miss_threshold_scale(30.f), 1.f);
}

TrajectoryMetrics ade(float v) {
  TrajectoryMetrics m;
  m.scored = true;
  m.min_ade = v;
  m.valid_future = kFutureSteps;
  m.min_fde.fill(v);
  m.miss.fill(0);
  return m;
}

Reducer make_reducer() {
  return Reducer({{"cv", kInputTargetVelocity}}, {{"original", 0}, {"late_detection", kInputTargetPast}}, {});
}

TEST(Reducer, StatisticsByHand) {
  Reducer r = make_reducer();
  // Deltas: -1, 0.5, 1, 3 (overflow).
  const float orig[] = {2, 1, 1, 1}, pert[] = {1, 1.5, 2, 4};
  for (int i = 0; i < 4; ++i) {
    const TrajectoryMetrics m[2] = {ade(orig[i]), ade(pert[i])};
    r.add({"s" + std::to_string(i), i, static_cast<uint8_t>(i == 0 ? 2 : 1)}, m);
  }
  TrajectoryMetrics none[2] = {ade(1), ade(1)};
  none[1].scored = false;
  r.add({"s9", 9, 1}, none);
  const auto out = r.render("{}");
  const auto j = nlohmann::json::parse(out.summary_json);
  const auto& res = j["results"][1];
  EXPECT_EQ(res["perturbation"], "late_detection");
  EXPECT_EQ(res["count"], 4);
  EXPECT_EQ(res["excluded"], 1);
  EXPECT_DOUBLE_EQ(res["min_ade_original"].get<double>(), 1.25);
  EXPECT_DOUBLE_EQ(res["min_ade"].get<double>(), 2.125);
  EXPECT_DOUBLE_EQ(res["delta"].get<double>(), 0.875);
  EXPECT_DOUBLE_EQ(res["pct_delta"].get<double>(), 70.0);
  EXPECT_DOUBLE_EQ(res["median_delta"].get<double>(), 0.75);  // numpy.percentile([-1, .5, 1, 3], 50)
  EXPECT_DOUBLE_EQ(res["p25_delta"].get<double>(), 0.125);
  EXPECT_DOUBLE_EQ(res["p75_delta"].get<double>(), 1.5);
  EXPECT_DOUBLE_EQ(res["share_improved"].get<double>(), 0.25);
  EXPECT_EQ(res["histogram"]["overflow"], 1);
  EXPECT_EQ(res["histogram"]["underflow"], 0);
  const auto& counts = res["histogram"]["counts"];
  ASSERT_EQ(counts.size(), 80u);
  EXPECT_EQ(counts[20], 1);  // -1 falls in [-1.00, -0.95)
  EXPECT_EQ(counts[50], 1);  // 0.5
  EXPECT_EQ(counts[60], 1);  // 1.0
  EXPECT_EQ(res["by_type"]["pedestrian"]["count"], 1);
  EXPECT_EQ(res["by_type"]["vehicle"]["count"], 3);
  // Original counts every trajectory scored on original input (5 here); the model does not use
  // the target's past: a dash for late_detection.
  EXPECT_NE(out.table_md.find("| cv | 1.20 | - | - | - |"), std::string::npos) << out.table_md;
  EXPECT_NE(out.histograms_csv.find("cv,late_detection,2,inf,1"), std::string::npos);
}

// The sweep streams per_trajectory.csv in pieces; they join into render()'s bytes.
TEST(Reducer, StreamedPerTrajectoryRowsAreRendersBytes) {
  Reducer r = make_reducer();
  for (int i = 0; i < 6000; ++i) {  // ~1 MB of rows: several pieces
    const TrajectoryMetrics m[2] = {ade(0.01f * (i % 97)), ade(0.013f * (i % 89))};
    r.add({"scene" + std::to_string((i * 7919) % 1000), i, 1}, m);
  }
  std::string streamed;
  int pieces = 0;
  r.write_per_trajectory_csv([&](const std::string& rows) {
    streamed += rows;
    ++pieces;
  });
  const RunOutputs whole = r.render("{}");
  EXPECT_GT(pieces, 2);
  EXPECT_EQ(streamed, whole.per_trajectory_csv);
  EXPECT_TRUE(r.render("{}", /*with_per_trajectory=*/false).per_trajectory_csv.empty());
  EXPECT_EQ(r.render("{}", false).summary_json, whole.summary_json);
}

TEST(Reducer, MergeOfPartsEqualsOneRunInAnyOrder) {
  std::vector<std::pair<TrajectoryKey, std::array<TrajectoryMetrics, 2>>> all;
  for (int i = 0; i < 50; ++i)
    all.push_back({{"scene" + std::to_string(i % 7), i, 1}, {ade(0.1f * i), ade(0.07f * i + std::sin(float(i)))}});
  Reducer one = make_reducer(), a = make_reducer(), b = make_reducer();
  for (const auto& [k, m] : all) one.add(k, m);
  for (std::size_t i = 0; i < all.size(); ++i) (i % 3 == 0 ? a : b).add(all[i].first, all[i].second);
  b.merge(a);  // the parts arrive in the other order
  const auto x = one.render("{\"k\":1}"), y = b.render("{\"k\":1}");
  EXPECT_EQ(x.summary_json, y.summary_json);
  EXPECT_EQ(x.per_trajectory_csv, y.per_trajectory_csv);
  EXPECT_EQ(x.histograms_csv, y.histograms_csv);
  EXPECT_EQ(x.table_md, y.table_md);
  Reducer other({{"lstm", 0}}, {{"original", 0}}, {});
  EXPECT_THROW(one.merge(other), Error);
}

TEST(Reducer, BytesCarryAPartialReductionWholeAndBadBytesAreNamed) {
  Reducer a = make_reducer(), b = make_reducer();
  for (int i = 0; i < 30; ++i) {
    const TrajectoryMetrics m[2] = {ade(0.3f * i), ade(0.2f * i + 1)};
    (i % 2 ? a : b).add({"scene" + std::to_string(i % 4), i, static_cast<uint8_t>(1 + i % 3), static_cast<uint8_t>(i % 8)}, m);
  }
  const std::string bytes = a.to_bytes();
  Reducer merged = make_reducer();
  merged.merge(b);
  merged.merge(Reducer::from_bytes(bytes, "rank 1"));
  Reducer direct = make_reducer();
  direct.merge(b);
  direct.merge(a);
  EXPECT_EQ(merged.render("{}").summary_json, direct.render("{}").summary_json);
  EXPECT_EQ(merged.render("{}").per_trajectory_csv, direct.render("{}").per_trajectory_csv);
  EXPECT_EQ(Reducer::from_bytes(bytes, "x").to_bytes(), bytes);
  // Cut short anywhere, another magic, a byte too many, a hostile count: one line naming the source.
  for (std::size_t cut : {std::size_t{0}, std::size_t{3}, std::size_t{17}, bytes.size() / 2, bytes.size() - 1}) {
    try {
      (void)Reducer::from_bytes(bytes.substr(0, cut), "rank 3");
      ADD_FAILURE() << "accepted " << cut << " bytes";
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).rfind("rank 3: ", 0), 0u) << e.what();
    }
  }
  std::string wrong = bytes;
  wrong[0] = 'X';
  EXPECT_THROW((void)Reducer::from_bytes(wrong, "r"), Error);
  EXPECT_THROW((void)Reducer::from_bytes(bytes + "z", "r"), Error);
  std::string hostile = make_reducer().to_bytes();
  const uint64_t huge = uint64_t{1} << 60;
  std::memcpy(hostile.data() + hostile.size() - sizeof huge, &huge, sizeof huge);
  EXPECT_THROW((void)Reducer::from_bytes(hostile, "r"), Error);
}

// Past its memory budget the reducer keeps its cells in a temporary file; every
// output, merge, byte form and join is the same bytes as from memory.
TrajectoryMetrics random_cell(std::mt19937& rng) {
  std::uniform_real_distribution<float> u(0.f, 5.f);
  TrajectoryMetrics m = ade(u(rng));
  m.scored = rng() % 17 != 0;
  for (auto& f : m.min_fde) f = u(rng);
  for (auto& x : m.miss) x = static_cast<int8_t>(static_cast<int>(rng() % 3) - 1);
  m.valid_future = static_cast<uint8_t>(rng() % (kFutureSteps + 1));
  m.waymo.entries = static_cast<uint8_t>(1 + rng() % 6);
  for (auto& c : m.waymo.confidence) c = u(rng) / 5;
  for (auto& a : m.waymo.ade) a = u(rng);
  for (auto& h : m.waymo.hits) h = static_cast<uint8_t>(rng() % 64);
  m.waymo.first_overlap = rng() % 3 ? WaymoObjectMetrics::kNoOverlap : static_cast<uint8_t>(rng() % 16);
  return m;
}

TEST(Reducer, SpilledCellsGiveTheBytesOfInMemoryOnes) {
  const std::vector<ReducerColumn> models = {{"cv", kInputTargetVelocity}, {"lstm", kInputTargetPast}};
  const std::vector<ReducerColumn> perts = {{"original", 0}, {"late_detection", kInputTargetPast}, {"missing_road", kInputMap}};
  ReducerOptions small, all;
  small.memory_budget = 4096;  // a few rows: most cells go to the file
  all.memory_budget = std::numeric_limits<std::size_t>::max();
  std::mt19937 rng(7);
  Reducer spilled(models, perts, small), held(models, perts, all);
  Reducer part_a(models, perts, small), part_b(models, perts, small);
  // The join matches trajectories by key, so its parts and their reference hold each key once.
  Reducer cv({models[0]}, perts, small), lstm({models[1]}, perts, small), cv_held({models[0]}, perts, all);
  Reducer unique(models, perts, all);
  TrajectoryKey previous;
  for (int i = 0; i < 3000; ++i) {
    // Scenarios interleave and return, so one id is interned more than once; a
    // few keys repeat, so the stable sort's ties keep the order of arrival.
    TrajectoryKey key{"scene" + std::to_string((i * 7919) % 401), i, static_cast<uint8_t>(1 + i % 3),
                      static_cast<uint8_t>(i % 9)};
    const bool repeated = i % 500 == 7;
    if (repeated) key = previous;
    previous = key;
    std::vector<TrajectoryMetrics> row(models.size() * perts.size());
    for (auto& c : row) c = random_cell(rng);
    spilled.add(key, row);
    held.add(key, row);
    // A repeated key goes to its first's part: ties keep their order of arrival.
    ((repeated ? i - 1 : i) % 5 < 2 ? part_a : part_b).add(key, row);
    if (repeated) continue;
    unique.add(key, row);
    cv.add(key, std::span(row).first(perts.size()));
    cv_held.add(key, std::span(row).first(perts.size()));
    lstm.add(key, std::span(row).last(perts.size()));
  }
  EXPECT_TRUE(spilled.spilled());
  EXPECT_FALSE(held.spilled());
  const RunOutputs want = held.render("{}");
  auto same_as = [](const Reducer& r, const RunOutputs& want, const char* what) {
    const RunOutputs got = r.render("{}");
    EXPECT_EQ(got.summary_json, want.summary_json) << what;
    EXPECT_EQ(got.per_trajectory_csv, want.per_trajectory_csv) << what;
    EXPECT_EQ(got.histograms_csv, want.histograms_csv) << what;
    EXPECT_EQ(got.table_md, want.table_md) << what;
  };
  auto same = [&](const Reducer& r, const char* what) { same_as(r, want, what); };
  same(spilled, "spilled");
  std::string streamed;
  spilled.write_per_trajectory_csv([&](const std::string& rows) { streamed += rows; });
  EXPECT_EQ(streamed, want.per_trajectory_csv);
  EXPECT_EQ(spilled.to_bytes(), held.to_bytes());
  same(Reducer::from_bytes(spilled.to_bytes(), "spilled"), "from bytes");
  part_b.merge(part_a);
  same(part_b, "merged");
  const RunOutputs want_unique = unique.render("{}");
  cv.add_models(lstm);
  EXPECT_TRUE(cv.spilled());
  same_as(cv, want_unique, "joined");
  cv_held.add_models(lstm);
  same_as(cv_held, want_unique, "joined in memory");

  // A spill directory that cannot take the file: one line naming it.
  ReducerOptions nowhere = small;
  nowhere.spill_dir = "/nonexistent/spill";
  Reducer r(models, perts, nowhere);
  std::vector<TrajectoryMetrics> row(models.size() * perts.size(), ade(1));
  try {
    for (int i = 0; i < 100; ++i) r.add({"s", i}, row);
    ADD_FAILURE() << "spilled into a missing directory";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/spill"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace trajrobust
