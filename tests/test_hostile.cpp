// Hostile sizes (docs/reliability.md): small crafted files that claim or hold
// absurd sizes. Each is refused with a one-line error or handled, within
// bounded memory (the claimed size is never allocated) and time.
#include <gtest/gtest.h>

#include <cstring>
#include <fstream>

#include "datasets/sumo/sumo.h"
#include "datasets/womd/protowire.h"
#include "datasets/womd/submission.h"
#include "datasets/womd/tfrecord.h"
#include "datasets/womd/womd.h"
#include "tests/test_util.h"
#include "trajrobust/error.h"
#include "trajrobust/safetensors.h"
#include "trajrobust/shard.h"

namespace trajrobust {
namespace {

using testing::run_cli;
using testing::TempDir;

void write(const std::string& path, const std::string& bytes) { std::ofstream(path, std::ios::binary) << bytes; }

// One line, naming `what`.
void expect_one_line_naming(const testing::CliResult& r, const std::string& what) {
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find(what), std::string::npos) << r.err;
  EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
}

TEST(Hostile, ATfRecordClaimingOneGibibyteIsRefusedWithoutReadingIt) {
  TempDir dir;
  std::string rec(12, '\0');
  const uint64_t n = 1ull << 30;
  std::memcpy(rec.data(), &n, 8);
  const uint32_t crc = womd::masked_crc32c(reinterpret_cast<const uint8_t*>(rec.data()), 8);
  std::memcpy(rec.data() + 8, &crc, 4);
  rec += "tiny";
  write(dir.file("big.tfrecord"), rec);
  const auto r = run_cli("import-womd " + dir.file("big.tfrecord") + " --out " + dir.file("out"));
  expect_one_line_naming(r, "big.tfrecord");
  EXPECT_NE(r.err.find("1073741824"), std::string::npos) << r.err;
}

TEST(Hostile, ASafetensorsHeaderClaimingOneTerabyteIsRefused) {
  TempDir dir;
  std::string f(8, '\0');
  const uint64_t n = 1ull << 40;
  std::memcpy(f.data(), &n, 8);
  f += "{}";
  write(dir.file("big.safetensors"), f);
  try {
    (void)read_safetensors(dir.file("big.safetensors"));
    FAIL() << "a 1 TB header was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("big.safetensors"), std::string::npos) << e.what();
  }
}

TEST(Hostile, XmlNestedAHundredThousandDeepIsRefused) {
  TempDir dir;
  std::string xml = "<?xml version=\"1.0\"?><net>";
  for (int i = 0; i < 100000; ++i) xml += "<a>";
  write(dir.file("deep.net.xml"), xml);
  EXPECT_THROW((void)sumo::read_network(dir.file("deep.net.xml")), Error);
  write(dir.file("n.net.xml"), "<net><edge id=\"e\"><lane id=\"e_0\" index=\"0\" speed=\"10\" length=\"10\" shape=\"0,0 10,0\"/></edge></net>");
  std::string fcd = "<fcd-export>";
  for (int i = 0; i < 100000; ++i) fcd += "<timestep time=\"0\">";
  write(dir.file("deep.fcd.xml"), fcd);
  expect_one_line_naming(run_cli("import-sumo --net " + dir.file("n.net.xml") + " --fcd " + dir.file("deep.fcd.xml") + " --out " +
                                 dir.file("out")),
                         "deep.fcd.xml");
}

// Found by the sumo_net fuzzer: an index too large for an int was cast anyway (undefined behaviour).
TEST(Hostile, ASumoIndexBeyondAnyLaneCountIsRefusedByName) {
  TempDir dir;
  for (const char* attr : {"index=\"1e120\"", "index=\"2.5\"", "index=\"-3\""}) {
    write(dir.file("n.net.xml"), std::string("<net><edge id=\"e\"><lane id=\"e_0\" ") + attr +
                                     " speed=\"10\" length=\"10\" shape=\"0,0 10,0\"/></edge></net>");
    try {
      (void)sumo::read_network(dir.file("n.net.xml"));
      FAIL() << attr << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("index="), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("n.net.xml"), std::string::npos) << e.what();
    }
  }
}

TEST(Hostile, TenMillionTrajectoriesForOneObjectAreCountedNotHeld) {
  womd::pb::Writer obj;
  obj.int_field(1, 7);
  const std::string empty_trajectory("\x12\x00", 2);  // field 2 (ScoredTrajectory), length 0
  std::string objects = std::string(obj.bytes.begin(), obj.bytes.end());
  objects.reserve(objects.size() + 2 * 10'000'000);
  for (int i = 0; i < 10'000'000; ++i) objects += empty_trajectory;
  // MotionChallengeSubmission { 1: ScenarioPredictions { 1: id, 2: { 1: object } } }, lengths by hand.
  auto len_field = [](int number, const std::string& body) {
    womd::pb::Writer w;
    w.string_field(number, body);
    return std::string(w.bytes.begin(), w.bytes.end());
  };
  const std::string sp = len_field(1, "s") + len_field(2, len_field(1, objects));
  const std::string sub = len_field(1, sp);
  const auto decoded = womd::decode_submission(reinterpret_cast<const uint8_t*>(sub.data()), sub.size(), "hostile");
  ASSERT_EQ(decoded.size(), 1u);
  ASSERT_EQ(decoded[0].objects.size(), 1u);
  EXPECT_EQ(decoded[0].objects[0].trajectory_count, 10'000'000u);
  EXPECT_EQ(decoded[0].objects[0].trajectories.size(), womd::kKeptTrajectories);
}

TEST(Hostile, ATrackLongerThanNinetyOneStepsIsRefused) {
  Scene s = testing::make_test_scene(3);
  womd::ScenarioEncodeOptions o;
  o.extra_states_of_track = 1;
  o.extra_states = 1;
  const auto rec = womd::encode_scenario(s, o);
  try {
    (void)womd::decode_scenario(rec.data(), rec.size());
    FAIL() << "a 92-step track was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("92"), std::string::npos) << e.what();
  }
}

TEST(Hostile, ScenesWithNoAgentsNoMapOrAMillionMapPoints) {
  TempDir dir;
  Scene empty = testing::make_test_scene(1, 0, 0);
  std::filesystem::create_directories(dir.file("none"));
  write_shard(dir.file("none/a.trs"), std::span(&empty, 1));
  expect_one_line_naming(run_cli("sweep --quiet --no-plots --data " + dir.file("none") + " --models cv --out " + dir.file("r0")),
                         "no tracks to predict");
  // No map at all: every model still predicts; a million map points: bounded by the raster's window.
  Scene no_map = testing::make_test_scene(2, 7, 0);
  Scene huge = testing::make_test_scene(3, 7, 1);
  huge.map[0].kind = MapKind::kLane;
  huge.map[0].points.resize(1'000'000);
  for (std::size_t i = 0; i < huge.map[0].points.size(); ++i)
    huge.map[0].points[i] = {static_cast<float>(i % 2000) * 0.1f, static_cast<float>(i / 2000) * 0.1f, 0.f};
  std::filesystem::create_directories(dir.file("maps"));
  write_shard(dir.file("maps/a.trs"), std::vector<Scene>{no_map, huge});
  const auto r = run_cli("sweep --quiet --no-plots --data " + dir.file("maps") +
                         " --models cv,motioncnn,multipath --perturbations original,missing_road --out " + dir.file("r1"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(dir.file("r1/summary.json")));
}

}  // namespace
}  // namespace trajrobust
