// The SUMO importer on a network and floating-car data written here (no SUMO
// needed): the angle convention, front bumpers, lanes, lines, crossings,
// signal schedules, scene windows, bad files. A slow test runs real SUMO.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "datasets/sumo/sumo.h"
#include "tests/sumo_fixture.h"
#include "tests/test_util.h"
#include "trajrobust/shard.h"

namespace trajrobust {
namespace {

using testing::fcd;
using testing::kNet;

void write_text(const std::string& path, const std::string& text) {
  std::ofstream f(path);
  f << text;
}

TEST(Sumo, AngleConventionIsClockwiseFromNorth) {
  EXPECT_NEAR(sumo::heading_from_sumo_angle(0), M_PI / 2, 1e-12);     // north: +y
  EXPECT_NEAR(sumo::heading_from_sumo_angle(90), 0, 1e-12);           // east: +x
  EXPECT_NEAR(std::fabs(sumo::heading_from_sumo_angle(270)), M_PI, 1e-12);  // west
  EXPECT_NEAR(sumo::heading_from_sumo_angle(180), -M_PI / 2, 1e-12);  // south
}

TEST(Sumo, NetworkBecomesWomdMapFeaturesAndSignalSchedules) {
  testing::TempDir dir;
  write_text(dir.file("n.net.xml"), kNet);
  const auto net = sumo::read_network(dir.file("n.net.xml"));
  std::map<MapKind, int> kinds;
  for (const auto& m : net.map) ++kinds[m.kind];
  EXPECT_EQ(kinds[MapKind::kLane], 5);  // 4 driving lanes + the junction connector; no sidewalk
  EXPECT_EQ(kinds[MapKind::kCrosswalk], 1);
  EXPECT_EQ(kinds[MapKind::kRoadEdge], 2);  // each direction's right-hand edge
  EXPECT_EQ(kinds[MapKind::kRoadLine], 4);  // white between lanes, yellow centre line on each side
  for (const auto& m : net.map) {
    if (m.kind == MapKind::kRoadEdge && m.points.front().y < 0) {
      EXPECT_NEAR(m.points.front().y, -6.4, 1e-4);  // lane 1's right border
    }
  }
  ASSERT_EQ(net.links.size(), 1u);
  const auto& link = net.links.front();
  EXPECT_EQ(net.state(link, 0.0), SignalState::kGo);
  EXPECT_EQ(net.state(link, 31.0), SignalState::kCaution);
  EXPECT_EQ(net.state(link, 40.0), SignalState::kStop);
  EXPECT_EQ(net.state(link, 61.0), SignalState::kGo);  // the cycle (60 s) repeats
}

TEST(Sumo, FcdBecomesScenesWithBoxCentresAndTracksToPredict) {
  testing::TempDir dir;
  write_text(dir.file("n.net.xml"), kNet);
  write_text(dir.file("f.fcd.xml"), fcd());
  auto r = testing::run_cli("import-sumo --net " + dir.file("n.net.xml") + " --fcd " + dir.file("f.fcd.xml") + " --out " + dir.file("ds"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto shards = list_shards({dir.file("ds")});
  ASSERT_EQ(shards.size(), 1u);
  const auto sh = Shard::open(shards.front(), Verify::kFull);
  ASSERT_EQ(sh->num_scenes(), 1u) << "100 steps hold one 91-step scene";
  const Scene s = sh->materialize(0);
  ASSERT_EQ(s.agents.size(), 3u);
  const AgentTrack& car = s.agents[0];
  EXPECT_EQ(car.type, AgentType::kVehicle);
  EXPECT_EQ(s.sdc_index, 0);
  EXPECT_NEAR(car.heading[10], 0.f, 1e-6);
  EXPECT_NEAR(car.vx[10], 10.f, 1e-5);
  EXPECT_NEAR(car.x[10], 20 + 10 * 1.0 - 2.5, 1e-3) << "SUMO's position is the front bumper";
  EXPECT_EQ(s.agents[1].type, AgentType::kCyclist);
  EXPECT_FLOAT_EQ(s.agents[1].length, 1.6f);
  EXPECT_NEAR(std::fabs(s.agents[1].heading[10]), M_PI, 1e-5);
  EXPECT_EQ(s.agents[2].type, AgentType::kPedestrian);
  EXPECT_NEAR(s.agents[2].heading[10], M_PI / 2, 1e-5);
  EXPECT_NEAR(s.agents[2].vy[10], 1.2f, 1e-5);
  int predict = 0;
  for (const auto& a : s.agents) predict += a.predict;
  EXPECT_GE(predict, 2);
  EXPECT_EQ(s.signals.size(), 1u);
  EXPECT_EQ(s.signals[0].state[0], static_cast<uint8_t>(SignalState::kGo));
  EXPECT_NEAR(s.timestamps[90] - s.timestamps[0], 9.0, 1e-9);
  // And it sweeps.
  r = testing::run_cli("sweep --data " + dir.file("ds") + " --models cv,motioncnn,multipath --no-plots --quiet --out " + dir.file("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
}

TEST(Sumo, TypeFilesGiveBoxesAndClasses) {
  testing::TempDir dir;
  write_text(dir.file("types.xml"), R"(<routes><vType id="DEFAULT_VEHTYPE" length="4.2" width="1.7"/>
    <vType id="bike_bicycle" vClass="bicycle"/><vType id="coach" vClass="bus" length="14"/></routes>)");
  const auto t = sumo::read_types({dir.file("types.xml")});
  ASSERT_EQ(t.size(), 3u);
  EXPECT_FLOAT_EQ(t.at("DEFAULT_VEHTYPE").length, 4.2f);
  EXPECT_EQ(t.at("bike_bicycle").type, AgentType::kCyclist);
  EXPECT_FLOAT_EQ(t.at("coach").length, 14.f);
  EXPECT_FLOAT_EQ(t.at("coach").width, 2.5f);  // the bus default
  write_text(dir.file("n.net.xml"), kNet);
  write_text(dir.file("f.fcd.xml"), fcd());
  auto r = testing::run_cli("import-sumo --net " + dir.file("n.net.xml") + " --fcd " + dir.file("f.fcd.xml") + " --types " +
                            dir.file("types.xml") + " --out " + dir.file("ds"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const Scene s = Shard::open(list_shards({dir.file("ds")}).front())->materialize(0);
  EXPECT_FLOAT_EQ(s.agents[0].length, 4.2f);
  EXPECT_NEAR(s.agents[0].x[10], 20 + 10 * 1.0 - 2.1, 1e-3);
  write_text(dir.file("bad.xml"), R"(<routes><vType id="x" length="-1"/></routes>)");
  r = testing::run_cli("import-sumo --net " + dir.file("n.net.xml") + " --fcd " + dir.file("f.fcd.xml") + " --types " +
                       dir.file("bad.xml") + " --out " + dir.file("ds2"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("bad.xml:1: type x: length and width must be positive"), std::string::npos) << r.err;
}

TEST(Sumo, BadFilesAreNamed) {
  testing::TempDir dir;
  write_text(dir.file("n.net.xml"), kNet);
  write_text(dir.file("slow.fcd.xml"), fcd(0.2));
  write_text(dir.file("broken.xml"), "<net><edge id=\"x\">");
  write_text(dir.file("routes.xml"), "<routes/>");
  // Bytes the declared encoding cannot convert: libxml2 would print its own lines.
  write_text(dir.file("badenc.fcd.xml"), "<?xml version=\"1.0\" encoding=\"EUC-JP\"?>\n<fcd-export><timestep time=\"0\">"
                                         "<vehicle id=\"a\x81\xff\xfe\x80\" x=\"1\" y=\"0\" angle=\"0\"/></timestep></fcd-export>");
  write_text(dir.file("badnum.fcd.xml"), "<fcd-export><timestep time=\"0\"><vehicle id=\"a\" x=\"abc\" y=\"1\" angle=\"0\"/></timestep></fcd-export>");
  const std::string net = " --net " + dir.file("n.net.xml");
  struct Case {
    std::string args, expect;
  } cases[] = {
      {net + " --fcd " + dir.file("slow.fcd.xml"), "slow.fcd.xml:"},
      {net + " --fcd " + dir.file("slow.fcd.xml"), "0.1 s step"},
      {" --net " + dir.file("broken.xml") + " --fcd " + dir.file("slow.fcd.xml"), "broken.xml"},
      {" --net " + dir.file("routes.xml") + " --fcd " + dir.file("slow.fcd.xml"), "not a SUMO network"},
      {net + " --fcd " + dir.file("routes.xml"), "not SUMO floating-car data"},
      {net + " --fcd " + dir.file("badnum.fcd.xml"), "x=\"abc\" is not a number"},
      {net + " --fcd " + dir.file("badenc.fcd.xml"), "badenc.fcd.xml: not well-formed XML near line 2 (input conversion failed"},
      {net + " --fcd " + dir.file("none.xml"), "none.xml: no such file"},
  };
  for (const auto& c : cases) {
    const auto r = testing::run_cli("import-sumo" + c.args + " --out " + dir.file("out"));
    EXPECT_EQ(r.exit_code, 1) << c.args;
    EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << r.err;
  }
  const auto r = testing::run_cli("import-sumo" + net + " --fcd x --out y --stride 0");
  EXPECT_EQ(r.exit_code, 2) << r.err;
}

// Real SUMO (Debian's sumo, sumo-tools): three network types, a minute each,
// imported and swept. Slow tier; skipped without SUMO.
TEST(SumoSlow, RealSimulationsImportAndSweep) {
  if (std::system("command -v sumo >/dev/null 2>&1 && command -v netgenerate >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "sumo is not installed (make -f Makefile.ci data-sumo installs it)";
  testing::TempDir dir;
  const std::string cmd = std::string(TRAJROBUST_SOURCE_DIR) + "/tools/make_sumo_dataset.sh " + TRAJROBUST_CLI_PATH + " " +
                          dir.file("sumo") + " 60 > " + dir.file("log") + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << testing::read_bytes(dir.file("log")).data();
  const auto r = testing::run_cli("sweep --data " + dir.file("sumo/grid") + "," + dir.file("sumo/spider") + "," + dir.file("sumo/rand") +
                                  " --models cv,lstm,motioncnn,multipath --no-plots --quiet --out " + dir.file("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
}

}  // namespace
}  // namespace trajrobust
