// The WOMD importer on Waymo's real Scenario record (../shared/fixtures/womd,
// read in place) and on records built here; the Embree raster's agreement
// with OpenCV on the real map.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "datasets/womd/protowire.h"
#include "datasets/womd/tfrecord.h"
#include "datasets/womd/womd.h"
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
  for (const auto& m : s.map)
    if (m.kind == MapKind::kStopSign) EXPECT_EQ(m.points.size(), 1u);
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
  const RoadScene& road = road_scene(b, 0);
  EXPECT_GT(road.num_segments(), 1000);
  std::vector<float> e(raster::kFloats), aa(raster::kFloats), l8(raster::kFloats);
  SceneContext ctx;
  double inter[raster::kChannels] = {}, uni[raster::kChannels] = {};
  for (float angle : {0.f, 0.3f, 0.785398f, 1.5708f, 2.4f, 3.14159f}) {
    ModelInput r = in;
    for (int s = 0; s < b.size(); ++s) {
      auto& fr = r.frame[static_cast<std::size_t>(s)];
      const float c = std::cos(angle), sn = std::sin(angle), nc = fr.cos_h * c - fr.sin_h * sn;
      fr.sin_h = fr.sin_h * c + fr.cos_h * sn;
      fr.cos_h = nc;
      r.frame_heading[static_cast<std::size_t>(s)] += angle;
    }
    for (int s = 0; s < b.size(); ++s) {
      rasterize(r, s, RasterBackend::kEmbree, ctx, e.data());
      rasterize(r, s, RasterBackend::kOpenCvAA, ctx, aa.data());
      rasterize(r, s, RasterBackend::kOpenCv, ctx, l8.data());
      for (int c = 0; c < raster::kChannels; ++c)
        for (std::size_t p = 0; p < raster::kPixels; ++p) {
          const std::size_t i = static_cast<std::size_t>(c) * raster::kPixels + p;
          const bool a = e[i] >= 0.5f, o = (c < raster::kRoadChannels ? aa[i] : l8[i]) >= 0.5f;
          inter[c] += a && o;
          uni[c] += a || o;
        }
    }
  }
  for (int c = 0; c < raster::kChannels; ++c) {
    if (uni[c] < 100) continue;
    EXPECT_GE(inter[c] / uni[c], 0.9) << "channel " << c;
    if (c < raster::kRoadChannels) std::printf("real map, road channel %d IoU against LINE_AA: %.3f\n", c, inter[c] / uni[c]);
  }
}

}  // namespace
}  // namespace trajrobust
