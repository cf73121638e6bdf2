// Waymo's metric set: average precision on the check values of Waymo's own
// unit tests, ClassifyTrack's buckets and their edges, soft mAP's treatment of
// duplicates, the overlap test, and sums that ignore order.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "tests/test_util.h"
#include "trajrobust/batch.h"
#include "trajrobust/metrics.h"
#include "trajrobust/predictor.h"
#include "trajrobust/scene.h"
#include "trajrobust/shard.h"
#include "trajrobust/waymo_metrics.h"

namespace trajrobust {
namespace {

constexpr float kPi = std::numbers::pi_v<float>;

TEST(WaymoMetrics, AveragePrecisionMatchesWaymosCheckValues) {
  // motion_metrics_test.cc's two PR-curve cases.
  EXPECT_NEAR(average_precision({{.3f, true}, {.7f, true}, {.4f, false}, {.8f, true}, {.5f, false}, {.2f, false}}, 4), 0.65, 1e-9);
  // Ties: the false positives at 0.5 rank before the true ones.
  EXPECT_NEAR(average_precision({{.8f, true}, {.5f, false}, {.5f, true}, {.5f, true}, {.5f, false}, {.5f, false}}, 6), 1.0 / 3, 1e-9);
  EXPECT_EQ(average_precision({}, 3), 0.0);
  EXPECT_EQ(average_precision({{.5f, true}}, 1), 1.0);
}

// A track along a path given per step, with the heading along it and speed from it.
struct Track {
  std::array<float, kSteps> x{}, y{}, heading{}, vx{}, vy{};
  std::array<uint8_t, kSteps> valid{};
};
Track track(float speed, float turn, float lateral_drift = 0.f) {
  // Straight at `speed` until the current step, then the heading turns linearly by `turn` over the future.
  Track t;
  float x = 0, y = 0;
  for (int s = 0; s < kSteps; ++s) {
    const float frac = s <= kCurrentStep ? 0.f : static_cast<float>(s - kCurrentStep) / kFutureSteps;
    const float h = turn * frac;
    t.heading[s] = h;
    t.vx[s] = speed * std::cos(h);
    t.vy[s] = speed * std::sin(h);
    t.x[s] = x;
    t.y[s] = y + (s > kCurrentStep ? lateral_drift * frac : 0.f);
    x += 0.1f * t.vx[s];
    y += 0.1f * t.vy[s];
    t.valid[s] = 1;
  }
  return t;
}
uint8_t classify(const Track& t) { return classify_track(t.x.data(), t.y.data(), t.heading.data(), t.vx.data(), t.vy.data(), t.valid.data()); }

TEST(WaymoMetrics, ClassifyTrackBucketsAndItsStrictEdges) {
  using T = TrajectoryType;
  EXPECT_EQ(classify(track(0.f, 0.f)), static_cast<uint8_t>(T::kStationary));
  EXPECT_EQ(classify(track(10.f, 0.f)), static_cast<uint8_t>(T::kStraight));
  EXPECT_EQ(classify(track(10.f, 0.f, 4.f)), static_cast<uint8_t>(T::kStraightLeft));
  EXPECT_EQ(classify(track(10.f, 0.f, -4.f)), static_cast<uint8_t>(T::kStraightRight));
  EXPECT_EQ(classify(track(8.f, kPi / 2)), static_cast<uint8_t>(T::kLeftTurn));
  EXPECT_EQ(classify(track(8.f, -kPi / 2)), static_cast<uint8_t>(T::kRightTurn));
  // Only the start and end states count: turned around and behind the start is a U-turn.
  Track u = track(5.f, 0.f);
  const float x0 = u.x[kCurrentStep];
  u.x.back() = x0 - 5.f;
  u.y.back() = 6.f;
  u.heading.back() = kPi;
  EXPECT_EQ(classify(u), static_cast<uint8_t>(T::kLeftUTurn));
  u.y.back() = -6.f;
  EXPECT_EQ(classify(u), static_cast<uint8_t>(T::kRightUTurn));
  u.x.back() = x0;  // not behind (dx = 0 is not < 0): a right turn
  EXPECT_EQ(classify(u), static_cast<uint8_t>(T::kRightTurn));

  // Edges: max speed exactly 2.0 m/s is not stationary (strict <), whatever the displacement.
  Track slow = track(0.f, 0.f);
  slow.vx[kCurrentStep] = kStationarySpeed;
  EXPECT_NE(classify(slow), static_cast<uint8_t>(T::kStationary));
  slow.vx[kCurrentStep] = 0.99f * kStationarySpeed;
  EXPECT_EQ(classify(slow), static_cast<uint8_t>(T::kStationary));
  // The heading difference is wrapped: +179 deg to -179 deg is a 2 degree change, straight.
  Track wrap = track(10.f, 0.f);
  for (int s = 0; s < kSteps; ++s) wrap.heading[s] = s <= kCurrentStep ? 0.999f * kPi : -0.999f * kPi;
  for (int s = 0; s < kSteps; ++s) wrap.x[s] = -wrap.x[s];
  EXPECT_EQ(classify(wrap), static_cast<uint8_t>(T::kStraight));
  // The end is the last valid state; none, or an invalid current state: unclassified.
  Track ends = track(8.f, kPi / 2);
  for (int s = 21; s < kSteps; ++s) ends.valid[s] = 0;
  EXPECT_EQ(classify(ends), static_cast<uint8_t>(T::kStraight)) << "the first second of a slow turn";
  for (int s = kCurrentStep + 1; s < kSteps; ++s) ends.valid[s] = 0;
  EXPECT_EQ(classify(ends), kUnclassified);
  Track no_current = track(8.f, 0.f);
  no_current.valid[kCurrentStep] = 0;
  EXPECT_EQ(classify(no_current), kUnclassified);
}

// One object's metrics, as compute_waymo_metrics would leave them.
TrajectoryMetrics object(std::initializer_list<std::pair<float, bool>> entries) {
  TrajectoryMetrics m;
  m.scored = true;
  m.miss.fill(0);
  m.min_fde.fill(1.f);
  m.waymo.ade.fill(1.f);
  for (const auto& [conf, hit] : entries) {
    const int k = m.waymo.entries++;
    m.waymo.confidence[static_cast<std::size_t>(k)] = conf;
    for (auto& h : m.waymo.hits) h |= static_cast<uint8_t>(hit ? 1u << k : 0u);
  }
  return m;
}

TEST(WaymoMetrics, MapCountsDuplicateHitsAsFalsePositivesAndSoftMapIgnoresThem) {
  const auto vehicle = static_cast<uint8_t>(AgentType::kVehicle), straight = static_cast<uint8_t>(TrajectoryType::kStraight);
  {
    // Waymo's TwoJointPredictionsNoMiss: the less confident entry hits, the more confident misses.
    WaymoAccumulator acc;
    acc.add(vehicle, straight, object({{0.8f, false}, {0.2f, true}}));
    const auto b = acc.by_object_type(AgentType::kVehicle);
    EXPECT_NEAR(b[0].map, 0.5, 1e-9);
    EXPECT_NEAR(b[0].soft_map, 0.5, 1e-9);
  }
  // A hits twice (0.9, 0.8), B once (0.7): mAP ranks 0.9 T, 0.8 F, 0.7 T -> 0.5 + 0.5 * 2/3; soft mAP drops the duplicate.
  WaymoAccumulator acc;
  acc.add(vehicle, straight, object({{0.8f, true}, {0.9f, true}}));
  acc.add(vehicle, straight, object({{0.7f, true}}));
  const auto b = acc.by_object_type(AgentType::kVehicle);
  for (const auto& h : b) {
    EXPECT_NEAR(h.map, 0.5 + 0.5 * 2.0 / 3.0, 1e-9);
    EXPECT_NEAR(h.soft_map, 1.0, 1e-9);
    EXPECT_EQ(h.objects, 2u);
    EXPECT_EQ(h.miss_rate, 0.0);
  }
  // The bucket's own view holds the same AP; other buckets and types have no objects.
  EXPECT_NEAR(acc.by_trajectory_type(straight)[2].map, b[2].map, 1e-12);
  EXPECT_TRUE(std::isnan(acc.by_trajectory_type(static_cast<uint8_t>(TrajectoryType::kLeftTurn))[0].map));
  EXPECT_EQ(acc.by_object_type(AgentType::kPedestrian)[0].objects, 0u);
}

TEST(WaymoMetrics, MapIsTheMeanOverTrajectoryBucketsAndFoldsRightUTurnsIntoRightTurns) {
  const auto vehicle = static_cast<uint8_t>(AgentType::kVehicle);
  WaymoAccumulator acc;
  acc.add(vehicle, static_cast<uint8_t>(TrajectoryType::kStraight), object({{0.9f, true}}));     // AP 1
  acc.add(vehicle, static_cast<uint8_t>(TrajectoryType::kLeftTurn), object({{0.9f, false}}));    // AP 0
  acc.add(vehicle, static_cast<uint8_t>(TrajectoryType::kRightTurn), object({{0.5f, true}}));
  // The same bucket: 0.6 F then 0.5 T over 2 objects, AP 0.5 * 0.5.
  acc.add(vehicle, static_cast<uint8_t>(TrajectoryType::kRightUTurn), object({{0.6f, false}}));
  acc.add(vehicle, kUnclassified, object({{0.9f, false}}));  // in the miss rate, not in mAP
  const auto b = acc.by_object_type(AgentType::kVehicle)[1];
  EXPECT_NEAR(b.map, (1.0 + 0.0 + 0.25) / 3.0, 1e-9);
  EXPECT_EQ(b.objects, 5u);
  EXPECT_NEAR(b.miss_rate, 0.0, 1e-12) << "miss is TrajectoryMetrics' own: 0 here";
}

TEST(WaymoMetrics, ExactMeanIsTheSameInAnyOrder) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1e3, 1e4);
  std::vector<double> v(10000);
  for (auto& x : v) x = u(rng);
  ExactMean a, b, c;
  for (double x : v) a.add(x);
  std::shuffle(v.begin(), v.end(), rng);
  for (std::size_t i = 0; i < v.size() / 2; ++i) b.add(v[i]);
  for (std::size_t i = v.size() / 2; i < v.size(); ++i) c.add(v[i]);
  c.merge(b);
  EXPECT_EQ(a.mean(), c.mean());
  double plain = 0;
  for (double x : v) plain += x;
  EXPECT_NEAR(a.mean(), plain / static_cast<double>(v.size()), 1e-9);
  EXPECT_TRUE(std::isnan(ExactMean().mean()));
}

// A scene of a target driving along +x at 10 m/s and one parked car ahead on its path.
Scene overlap_scene(float parked_x, float parked_y, bool parked_valid_now = true) {
  Scene s;
  s.scenario_id = "overlap";
  for (int i = 0; i < kSteps; ++i) s.timestamps[static_cast<std::size_t>(i)] = 0.1 * i;
  AgentTrack target;
  target.id = 1;
  target.type = AgentType::kVehicle;
  target.length = 4.f;
  target.width = 2.f;
  target.predict = true;
  AgentTrack parked = target;
  parked.id = 2;
  parked.predict = false;
  for (int i = 0; i < kSteps; ++i) {
    target.x[static_cast<std::size_t>(i)] = (i - kCurrentStep) * 1.f;
    target.vx[static_cast<std::size_t>(i)] = 10.f;
    target.valid[static_cast<std::size_t>(i)] = 1;
    parked.x[static_cast<std::size_t>(i)] = parked_x;
    parked.y[static_cast<std::size_t>(i)] = parked_y;
    parked.valid[static_cast<std::size_t>(i)] = i == kCurrentStep ? parked_valid_now : 1;
  }
  s.agents = {target, parked};
  return s;
}

// The first overlap of a prediction that follows the ground truth exactly.
uint8_t first_overlap_of(const Scene& scene) {
  testing::TempDir dir;
  write_shard(dir.file("s.trs"), std::span(&scene, 1));
  const auto sh = Shard::open(dir.file("s.trs"));
  AgentBatch batch(1);
  batch.push(sh, 0);
  Prediction pred(1, 1);
  for (int t = 0; t < kFutureSteps; ++t) {
    pred.x[static_cast<std::size_t>(t)] = batch.x[batch.at(0, kHistorySteps + t)];
    pred.y[static_cast<std::size_t>(t)] = batch.y[batch.at(0, kHistorySteps + t)];
  }
  pred.prob[0] = 1.f;
  TrajectoryMetrics m;
  m.scored = true;
  compute_waymo_metrics(batch, pred, nullptr, &m);
  EXPECT_EQ(m.waymo.entries, 1);
  for (float a : m.waymo.ade) EXPECT_NEAR(a, 0.f, 1e-6f);
  return m.waymo.first_overlap;
}

TEST(WaymoMetrics, OverlapIsThePositiveAreaOfTheMostConfidentEntrysBoxAgainstOthers) {
  // Point p is at x = 5 (p + 1) m: a car parked at x = 42 (4 m long) overlaps point 7 (x = 40), not point 6 (x = 35).
  EXPECT_EQ(first_overlap_of(overlap_scene(42.f, 0.f)), 7);
  // Beside the path with a gap of 0.5 m: no overlap. Touching sides (1 + 1 = 2 m apart): no area, no overlap.
  EXPECT_EQ(first_overlap_of(overlap_scene(40.f, 2.5f)), WaymoObjectMetrics::kNoOverlap);
  EXPECT_EQ(first_overlap_of(overlap_scene(40.f, 2.0f)), WaymoObjectMetrics::kNoOverlap);
  EXPECT_EQ(first_overlap_of(overlap_scene(40.f, 1.9f)), 7);
  // An agent not valid at the current step is not a candidate.
  EXPECT_EQ(first_overlap_of(overlap_scene(42.f, 0.f, false)), WaymoObjectMetrics::kNoOverlap);
}

}  // namespace
}  // namespace trajrobust
