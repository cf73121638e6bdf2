// The WOMD importer on Waymo's real Scenario record (../shared/fixtures/womd,
// read in place) and on records built here; the Embree raster's agreement
// with OpenCV on the real map.
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include <set>

#include "datasets/synthetic/generator.h"
#include "datasets/womd/protowire.h"
#include "datasets/womd/tfrecord.h"
#include "datasets/womd/womd.h"
#include "tests/raster_agreement.h"
#include "tests/test_util.h"
#include "trajrobust/batch.h"
#include "trajrobust/rasterizer.h"

namespace trajrobust {
namespace {

const std::string kFixtures = std::string(TRAJROBUST_SOURCE_DIR) + "/../shared/fixtures/womd";
const std::string kScenarioFixture = kFixtures + "/motion_data_one_scenario.tfrecord";

#define REQUIRE_FIXTURE()                                                                                        \
  if (!std::filesystem::exists(kScenarioFixture))                                                                \
  GTEST_SKIP() << "the real WOMD fixture is not here (" << kScenarioFixture << "): ../shared is absent on this machine"

std::vector<uint8_t> only_record(const std::string& path) {
  womd::TfRecordReader r(path);
  std::vector<uint8_t> payload, extra;
  EXPECT_TRUE(r.next(payload));
  EXPECT_FALSE(r.next(extra));
  return payload;
}

TEST(Womd, RealScenarioRecordHasWhatItsReadmeSays) {
  REQUIRE_FIXTURE();
  const auto payload = only_record(kScenarioFixture);
  const Scene s = womd::decode_scenario(payload.data(), payload.size());
  EXPECT_EQ(s.scenario_id, "637f20cafde22ff8");
  EXPECT_EQ(s.agents.size(), 83u);
  EXPECT_EQ(s.current_step, 10);
  int predict = 0;
  for (const auto& a : s.agents) predict += a.predict;
  EXPECT_EQ(predict, 3);
  std::map<MapKind, int> kinds;
  for (const auto& m : s.map) ++kinds[m.kind];
  EXPECT_EQ(kinds[MapKind::kLane], 199);
  EXPECT_EQ(kinds[MapKind::kRoadLine], 59);
  EXPECT_EQ(kinds[MapKind::kRoadEdge], 28);
  EXPECT_EQ(kinds[MapKind::kCrosswalk], 4);
  EXPECT_EQ(kinds[MapKind::kSpeedBump], 3);
  EXPECT_EQ(kinds[MapKind::kStopSign], 8);
  EXPECT_GE(s.sdc_index, 0);
  EXPECT_GT(s.timestamps[90], s.timestamps[0]);
  // Tracked boxes with plausible sizes; signals from the 91 dynamic map states.
  const AgentTrack& sdc = s.agents[static_cast<std::size_t>(s.sdc_index)];
  EXPECT_EQ(sdc.type, AgentType::kVehicle);
  EXPECT_TRUE(sdc.valid[10]);
  EXPECT_GT(sdc.length, 2.f);
  EXPECT_LT(sdc.length, 10.f);
  for (const auto& m : s.map) {
    if (m.kind == MapKind::kStopSign) {
      EXPECT_EQ(m.points.size(), 1u);
    }
  }
}

TEST(Womd, RealScenarioImportsAndSweeps) {
  REQUIRE_FIXTURE();
  testing::TempDir dir;
  auto r = testing::run_cli("import-womd " + kScenarioFixture + " --out " + dir.file("womd"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("imported 1 scenes"), std::string::npos) << r.out;
  r = testing::run_cli("validate " + dir.file("womd"));
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  r = testing::run_cli("sweep --data " + dir.file("womd") + " --models cv,motioncnn,multipath --no-plots --quiet --out " + dir.file("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream f(dir.file("run") + "/summary.json");
  const auto j = nlohmann::json::parse(f);
  for (const auto& res : j["results"]) {
    EXPECT_EQ(res["count"].get<int>(), 3) << res["model"];
    EXPECT_TRUE(std::isfinite(res["min_ade"].get<double>()));
  }
}

TEST(Womd, EmbreeRasterAgreesWithOpenCvOnTheRealMap) {
  REQUIRE_FIXTURE();
  testing::TempDir dir;
  womd::ImportOptions opt;
  opt.out = dir.file("womd");
  womd::import_scenarios({kScenarioFixture}, opt);
  BatchReader reader(list_shards({opt.out}), 8);
  AgentBatch b(8);
  ASSERT_TRUE(reader.next(b));
  ModelInput in(8);
  build_model_input(b, parse_perturbation("original"), 0, in);
  const auto held = road_scene(b, 0);
  const RoadScene& road = *held;
  EXPECT_GT(road.num_segments(), 1000);
  std::vector<float> e(raster::kFloats), aa(raster::kFloats), l8(raster::kFloats);
  SceneContext ctx;
  testing::Iou iou[raster::kChannels];
  for (float angle : {0.f, 0.3f, 0.785398f, 1.5708f, 2.4f, 3.14159f}) {
    const ModelInput r = testing::rotated(in, angle);
    for (int s = 0; s < b.size(); ++s) {
      rasterize(r, s, RasterBackend::kEmbree, ctx, e.data());
      rasterize(r, s, RasterBackend::kOpenCvAA, ctx, aa.data());
      rasterize(r, s, RasterBackend::kOpenCv, ctx, l8.data());
      // Roads against LINE_AA, boxes against the reference's aliased fill.
      for (int c = 0; c < raster::kChannels; ++c) iou[c].add_channel(e.data(), c < raster::kRoadChannels ? aa.data() : l8.data(), c);
    }
  }
  for (int c = 0; c < raster::kChannels; ++c) {
    if (iou[c].uni < 100) continue;
    EXPECT_GE(iou[c].value(), 0.9) << "channel " << c;
    if (c < raster::kRoadChannels) std::printf("real map, road channel %d IoU against LINE_AA: %.3f\n", c, iou[c].value());
  }
}

}  // namespace
}  // namespace trajrobust

namespace trajrobust {
namespace {

std::string write_records(const testing::TempDir& dir, const std::string& name, const std::vector<std::vector<uint8_t>>& payloads) {
  std::vector<uint8_t> file;
  for (const auto& p : payloads) womd::append_tfrecord(file, p);
  const std::string path = dir.file(name);
  testing::write_bytes(path, std::vector<char>(file.begin(), file.end()));
  return path;
}

TEST(Womd, BuiltRecordsRoundTripThroughShards) {
  testing::TempDir dir;
  std::vector<Scene> scenes;
  std::vector<std::vector<uint8_t>> payloads;
  // Seed 33's first five scenes hold every map kind (a speed bump is in one scene of ten).
  for (uint64_t i = 0; i < 5; ++i) {
    scenes.push_back(synth::generate_scene(33, i));
    payloads.push_back(womd::encode_scenario(scenes.back(), {.unknown_fields = true}));
  }
  const std::string file = write_records(dir, "built.tfrecord", payloads);
  womd::ImportOptions opt;
  opt.out = dir.file("out");
  opt.scenes_per_shard = 2;
  const auto res = womd::import_scenarios({file}, opt);
  EXPECT_EQ(res.scenes, 5u);
  EXPECT_EQ(res.shards, 3u);
  std::set<MapKind> kinds;
  std::size_t scene = 0;
  for (const auto& path : list_shards({opt.out})) {
    const auto sh = Shard::open(path, Verify::kFull);
    for (uint32_t k = 0; k < sh->num_scenes(); ++k, ++scene) {
      const Scene got = sh->materialize(k);
      const Scene& want = scenes[scene];
      ASSERT_EQ(got.scenario_id, want.scenario_id);
      ASSERT_EQ(got.agents.size(), want.agents.size());
      for (std::size_t a = 0; a < want.agents.size(); ++a) {
        EXPECT_EQ(got.agents[a].id, want.agents[a].id);
        EXPECT_EQ(got.agents[a].type, want.agents[a].type);
        EXPECT_EQ(got.agents[a].predict, want.agents[a].predict);
        for (int t = 0; t < kSteps; ++t) {
          ASSERT_EQ(got.agents[a].valid[t], want.agents[a].valid[t]);
          if (!want.agents[a].valid[t]) continue;
          EXPECT_EQ(got.agents[a].x[t], want.agents[a].x[t]);
          EXPECT_EQ(got.agents[a].heading[t], want.agents[a].heading[t]);
        }
      }
      ASSERT_EQ(got.map.size(), want.map.size());
      for (std::size_t m = 0; m < want.map.size(); ++m) {
        EXPECT_EQ(got.map[m].kind, want.map[m].kind);
        EXPECT_EQ(got.map[m].subtype, want.map[m].subtype);
        ASSERT_EQ(got.map[m].points.size(), want.map[m].points.size());
        kinds.insert(got.map[m].kind);
      }
      EXPECT_EQ(got.signals.size(), want.signals.size());
    }
  }
  EXPECT_EQ(scene, 5u);
  EXPECT_EQ(kinds.size(), static_cast<std::size_t>(kMapKindCount)) << "the built records cover every map kind";
  // One thread gives the same shards, byte for byte.
  {
    tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
    womd::ImportOptions single = opt;
    single.out = dir.file("out1");
    womd::import_scenarios({file}, single);
  }
  const auto a = list_shards({opt.out}), b = list_shards({dir.file("out1")});
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_EQ(testing::read_bytes(a[i]), testing::read_bytes(b[i])) << a[i];
}

struct BadCase {
  const char* name;
  std::string expect;  // in the error
};

TEST(Womd, BadRecordsNameTheFileAndRecordAndSkipBadGoesOn) {
  testing::TempDir dir;
  std::vector<std::vector<uint8_t>> good;
  for (uint64_t i = 0; i < 3; ++i) good.push_back(womd::encode_scenario(synth::generate_scene(32, i), {.unknown_fields = true}));
  std::vector<uint8_t> file;
  for (const auto& p : good) womd::append_tfrecord(file, p);
  const std::size_t second = 12 + good[0].size() + 4;  // offset of record 1

  const auto bad_file = [&](const std::string& name, const std::vector<uint8_t>& bytes) {
    const std::string path = dir.file(name);
    testing::write_bytes(path, std::vector<char>(bytes.begin(), bytes.end()));
    return path;
  };
  std::vector<std::pair<std::string, std::string>> cases;  // path, expected text
  {
    auto b = file;
    b[second + 12 + 40] ^= 0x5A;  // a payload byte of record 1
    cases.emplace_back(bad_file("crc.tfrecord", b), "record 1: payload CRC mismatch");
  }
  {
    auto b = file;
    b.resize(second + 12 + 100);  // record 1 cut short
    cases.emplace_back(bad_file("truncated.tfrecord", b), "record 1: length");
  }
  {
    auto b = file;
    b[second + 3] ^= 0x01;  // record 1's length
    cases.emplace_back(bad_file("length.tfrecord", b), "record 1: length CRC mismatch");
  }
  {
    auto b = file;
    b.resize(second + 7);  // record 1's header cut short
    cases.emplace_back(bad_file("header.tfrecord", b), "record 1: truncated");
  }
  {
    std::vector<uint8_t> junk(300);
    for (std::size_t i = 0; i < junk.size(); ++i) junk[i] = static_cast<uint8_t>(i * 37 + 11);
    cases.emplace_back(write_records(dir, "junk.tfrecord", {good[0], junk, good[2]}), "record 1: not a valid Scenario");
  }
  {
    womd::pb::Writer w;  // a well-formed message that is not a Scenario
    w.string_field(1, "features");
    cases.emplace_back(write_records(dir, "other.tfrecord", {good[0], w.bytes, good[2]}), "record 1: not a Scenario");
  }
  {
    womd::ScenarioEncodeOptions k;
    k.unknown_fields = true;
    k.drop_state_of_track = 2;
    cases.emplace_back(write_records(dir, "short.tfrecord", {good[0], womd::encode_scenario(synth::generate_scene(32, 1), k), good[2]}),
                       "record 1: track 2 has 90 states, not 91");
  }
  for (const auto& [path, expect] : cases) {
    const std::string out = dir.file("out_" + std::filesystem::path(path).stem().string());
    auto r = testing::run_cli("import-womd " + path + " --out " + out + " --scenes-per-shard 1 --quiet");
    EXPECT_EQ(r.exit_code, 1) << path;
    EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
    EXPECT_NE(r.err.find(path + ": " + expect), std::string::npos) << r.err;
    // A dataset is all its records or nothing: no folder, and nothing left beside it.
    EXPECT_FALSE(std::filesystem::exists(out)) << path;
    for (const auto& e : std::filesystem::directory_iterator(dir.path()))
      EXPECT_EQ(e.path().filename().string().find(".partial-"), std::string::npos) << e.path();
    // --skip-bad: the bad record is listed, the good ones are imported.
    r = testing::run_cli("import-womd " + path + " --out " + out + " --scenes-per-shard 1 --skip-bad");
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.err.find("skipped: " + path + ": " + expect), std::string::npos) << r.err;
    const bool framing = expect.find("CRC") != std::string::npos || expect.find("length") != std::string::npos ||
                         expect.find("truncated") != std::string::npos;
    EXPECT_EQ(list_shards({out}).size(), framing ? 1u : 2u) << path << ": a framing error ends the file, a bad record only itself";
  }
  // Nonsense arguments.
  auto r = testing::run_cli("import-womd " + dir.file("missing.tfrecord") + " --out " + dir.file("x"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("missing.tfrecord: no such file"), std::string::npos) << r.err;
  r = testing::run_cli("import-womd --out " + dir.file("x"));
  EXPECT_EQ(r.exit_code, 2) << r.err;
}

}  // namespace
}  // namespace trajrobust
namespace trajrobust {
namespace {

TEST(Womd, RealExampleRecordImportsAsTheSameKindOfScene) {
  const std::string path = kFixtures + "/motion_data_one_example.tfrecord";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "the real WOMD fixture is not here (" << path << "): ../shared is absent";
  const auto payload = only_record(path);
  womd::ExampleFeatures ex;
  ASSERT_TRUE(womd::is_example(payload.data(), payload.size(), ex));
  const Scene s = womd::decode_record(payload.data(), payload.size());
  EXPECT_FALSE(s.scenario_id.empty());
  EXPECT_GT(s.agents.size(), 10u);
  EXPECT_LE(s.agents.size(), 128u);
  int predict = 0;
  for (const auto& a : s.agents) predict += a.predict;
  EXPECT_GE(predict, 1);
  EXPECT_GE(s.sdc_index, 0);
  EXPECT_GT(s.map.size(), 50u);
  std::size_t points = 0;
  std::set<MapKind> kinds;
  for (const auto& m : s.map) {
    points += m.points.size();
    kinds.insert(m.kind);
  }
  EXPECT_GT(points, 1000u);
  EXPECT_LE(points, 20000u);
  EXPECT_GE(kinds.size(), 3u);
  for (int k = 1; k < kSteps; ++k) EXPECT_NEAR(s.timestamps[k] - s.timestamps[k - 1], 0.1, 0.02) << k;
  // The importer detects the format; the result validates and sweeps.
  testing::TempDir dir;
  auto r = testing::run_cli("import-womd " + path + " --out " + dir.file("ex"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = testing::run_cli("validate " + dir.file("ex"));
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  r = testing::run_cli("sweep --data " + dir.file("ex") + " --models cv --no-plots --quiet --out " + dir.file("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::printf("tf.Example: %s, %zu agents, %d to predict, %zu map features (%zu points), %zu signals\n", s.scenario_id.c_str(),
              s.agents.size(), predict, s.map.size(), points, s.signals.size());
}

}  // namespace
}  // namespace trajrobust
