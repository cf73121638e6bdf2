// Shard write/read round trip, batches, dataset listing.
#include <gtest/gtest.h>

#include <cstring>
#include <set>

#include "tests/test_util.h"
#include "trajrobust/batch.h"
#include "trajrobust/checksum.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/error.h"
#include "trajrobust/shard.h"

namespace trajrobust {
namespace {

using testing::make_test_scene;
using testing::TempDir;

void expect_same_scene(const Scene& a, const Scene& b) {
  EXPECT_EQ(a.scenario_id, b.scenario_id);
  EXPECT_EQ(a.timestamps, b.timestamps);
  EXPECT_EQ(a.current_step, b.current_step);
  EXPECT_EQ(a.sdc_index, b.sdc_index);
  ASSERT_EQ(a.agents.size(), b.agents.size());
  for (std::size_t i = 0; i < a.agents.size(); ++i) {
    const auto &p = a.agents[i], &q = b.agents[i];
    EXPECT_EQ(p.id, q.id);
    EXPECT_EQ(p.type, q.type);
    EXPECT_EQ(p.width, q.width);
    EXPECT_EQ(p.length, q.length);
    EXPECT_EQ(p.height, q.height);
    EXPECT_EQ(p.predict, q.predict);
    EXPECT_EQ(p.difficulty, q.difficulty);
    EXPECT_EQ(p.x, q.x);
    EXPECT_EQ(p.y, q.y);
    EXPECT_EQ(p.z, q.z);
    EXPECT_EQ(p.heading, q.heading);
    EXPECT_EQ(p.vx, q.vx);
    EXPECT_EQ(p.vy, q.vy);
    EXPECT_EQ(p.valid, q.valid);
  }
  ASSERT_EQ(a.map.size(), b.map.size());
  for (std::size_t i = 0; i < a.map.size(); ++i) {
    const auto &p = a.map[i], &q = b.map[i];
    EXPECT_EQ(p.id, q.id);
    EXPECT_EQ(p.kind, q.kind);
    EXPECT_EQ(p.subtype, q.subtype);
    EXPECT_EQ(p.speed_limit_mph, q.speed_limit_mph);
    ASSERT_EQ(p.points.size(), q.points.size());
    for (std::size_t k = 0; k < p.points.size(); ++k) {
      EXPECT_EQ(p.points[k].x, q.points[k].x);
      EXPECT_EQ(p.points[k].y, q.points[k].y);
      EXPECT_EQ(p.points[k].z, q.points[k].z);
    }
  }
  ASSERT_EQ(a.signals.size(), b.signals.size());
  for (std::size_t i = 0; i < a.signals.size(); ++i) {
    EXPECT_EQ(a.signals[i].lane_id, b.signals[i].lane_id);
    EXPECT_EQ(a.signals[i].state, b.signals[i].state);
    EXPECT_EQ(a.signals[i].stop_point.x, b.signals[i].stop_point.x);
    EXPECT_EQ(a.signals[i].stop_point.y, b.signals[i].stop_point.y);
    EXPECT_EQ(a.signals[i].stop_point.z, b.signals[i].stop_point.z);
  }
}

TEST(Shard, RoundTripEveryColumn) {
  TempDir tmp;
  // Scenes of different sizes, including one with no agents, map or signals.
  std::vector<Scene> scenes = {make_test_scene(1), make_test_scene(2, 13, 21), make_test_scene(3, 0, 0),
                               make_test_scene(4, 1, 1)};
  const std::string path = tmp.file("a.trs");
  write_shard(path, scenes, "round trip");
  const auto sh = Shard::open(path, Verify::kFull);
  ASSERT_EQ(sh->num_scenes(), scenes.size());
  EXPECT_EQ(sh->producer(), "round trip");
  for (uint32_t s = 0; s < scenes.size(); ++s) expect_same_scene(scenes[s], sh->materialize(s));
  EXPECT_EQ(sh->scene(1).num_agents(), 13u);
  EXPECT_EQ(sh->scene(2).num_features(), 0u);
  EXPECT_EQ(sh->scene(0).scenario_id(), "scene1");
}

TEST(Shard, ColumnsAreAlignedAndReadInPlace) {
  TempDir tmp;
  const std::vector<Scene> scenes = {make_test_scene(5), make_test_scene(6)};
  const std::string path = tmp.file("a.trs");
  write_shard(path, scenes);
  const auto sh = Shard::open(path);
  for (int c = 0; c < shard::kColumnCount; ++c) {
    const auto& info = sh->column_info(static_cast<shard::Column>(c));
    EXPECT_EQ(info.offset % 64, 0u) << info.name;
  }
  const auto x = sh->column<float>(shard::kAgentX);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(x.data()) % 64, 0u);
  ASSERT_EQ(x.size(), (scenes[0].agents.size() + scenes[1].agents.size()) * kSteps);
  // Agent 2 of scene 1 is row agents(scene 0) + 2.
  const std::size_t row = scenes[0].agents.size() + 2;
  EXPECT_EQ(std::memcmp(x.data() + row * kSteps, scenes[1].agents[2].x.data(), sizeof(float) * kSteps), 0);
  // Signals resolve their lane to the scene-local feature index.
  const auto feature = sh->column<int32_t>(shard::kSignalFeature);
  ASSERT_FALSE(scenes[0].signals.empty());
  EXPECT_EQ(scenes[0].map[feature[0]].id, scenes[0].signals[0].lane_id);
}

TEST(Shard, EncodingIsDeterministic) {
  const std::vector<Scene> scenes = {make_test_scene(7), make_test_scene(8)};
  EXPECT_EQ(encode_shard(scenes, "p"), encode_shard(scenes, "p"));
}

TEST(Shard, ChecksumIsZlibCrc32) {
  // The documented check value of CRC-32/ISO-HDLC, what Python's zlib.crc32 computes.
  EXPECT_EQ(crc32("123456789", 9), 0xCBF43926u);
}

TEST(Shard, WriterRefusesNonFiniteValidStates) {
  TempDir tmp;
  Scene s = make_test_scene(9);
  s.agents[1].valid[5] = 1;
  s.agents[1].x[5] = std::nanf("");
  const std::vector<Scene> scenes = {s};
  EXPECT_THROW(write_shard(tmp.file("x.trs"), scenes), Error);
  EXPECT_FALSE(std::filesystem::exists(tmp.file("x.trs")));
  // Invalid steps may hold anything.
  s.agents[1].valid[5] = 0;
  const std::vector<Scene> ok = {s};
  EXPECT_NO_THROW(write_shard(tmp.file("x.trs"), ok));
}

TEST(Shard, WriterRefusesEmptyShard) {
  TempDir tmp;
  EXPECT_THROW(write_shard(tmp.file("e.trs"), std::span<const Scene>{}), Error);
}

TEST(Shard, FailedWriteKeepsThePreviousFile) {
  TempDir tmp;
  const std::string path = tmp.file("keep.trs");
  const std::vector<Scene> good = {make_test_scene(10)};
  write_shard(path, good);
  const auto before = testing::read_bytes(path);
  Scene bad = make_test_scene(11);
  bad.current_step = 500;
  const std::vector<Scene> bads = {bad};
  EXPECT_THROW(write_shard(path, bads), Error);
  EXPECT_EQ(testing::read_bytes(path), before);
  for (const auto& e : std::filesystem::directory_iterator(tmp.path()))
    EXPECT_EQ(e.path().filename(), "keep.trs") << "left a temp file behind";
}

TEST(Dataset, ListsFoldersSortedAndRejectsEmptyOnes) {
  TempDir tmp;
  DatasetWriteOptions opt;
  opt.scenes_per_shard = 2;
  write_dataset(tmp.file("d"), 5, [](uint64_t i) { return make_test_scene(static_cast<uint32_t>(i)); }, opt);
  const auto paths = list_shards({tmp.file("d")});
  ASSERT_EQ(paths.size(), 3u);
  EXPECT_TRUE(paths[0].ends_with("shard-00000.trs"));
  EXPECT_TRUE(paths[2].ends_with("shard-00002.trs"));
  EXPECT_EQ(Shard::open(paths[2])->num_scenes(), 1u);
  // A smaller rewrite removes the stale third shard.
  write_dataset(tmp.file("d"), 3, [](uint64_t i) { return make_test_scene(static_cast<uint32_t>(i)); }, opt);
  EXPECT_EQ(list_shards({tmp.file("d")}).size(), 2u);

  std::filesystem::create_directories(tmp.file("empty"));
  try {
    list_shards({tmp.file("empty")});
    FAIL() << "no error for an empty folder";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(tmp.file("empty")), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("no shards"), std::string::npos);
  }
  EXPECT_THROW(list_shards({tmp.file("missing")}), Error);
}

TEST(Batch, GathersTargetsAcrossShardsWithPadding) {
  TempDir tmp;
  DatasetWriteOptions opt;
  opt.scenes_per_shard = 2;
  std::vector<Scene> all;
  for (uint32_t i = 0; i < 5; ++i) all.push_back(make_test_scene(20 + i, 3 + static_cast<int>(i), 2));
  write_dataset(tmp.file("d"), all.size(), [&](uint64_t i) { return all[i]; }, opt);

  // Expected targets in file order.
  std::vector<std::pair<std::string, int32_t>> expected;
  for (const auto& s : all)
    for (const auto& a : s.agents)
      if (a.predict) expected.emplace_back(s.scenario_id, a.id);

  BatchReader reader(list_shards({tmp.file("d")}), 4);
  AgentBatch batch(4);
  std::vector<std::pair<std::string, int32_t>> got;
  int batches = 0;
  while (reader.next(batch)) {
    ++batches;
    for (int i = 0; i < batch.capacity(); ++i) EXPECT_EQ(batch.slot_valid[i], i < batch.size() ? 1 : 0);
    for (int i = 0; i < batch.size(); ++i) {
      got.emplace_back(std::string(batch.scenario_id(i)), batch.agent_id(i));
      // The gathered columns equal the scene's track, and the scene view finds it.
      const SceneView v = batch.scene(i);
      const Scene& src = all[std::stoi(std::string(v.scenario_id()).substr(5)) - 20];
      const AgentTrack* tr = nullptr;
      for (const auto& a : src.agents)
        if (a.id == batch.agent_id(i)) tr = &a;
      ASSERT_NE(tr, nullptr);
      EXPECT_EQ(std::memcmp(&batch.x[batch.at(i, 0)], tr->x.data(), sizeof(float) * kSteps), 0);
      EXPECT_EQ(std::memcmp(&batch.valid[batch.at(i, 0)], tr->valid.data(), kSteps), 0);
      EXPECT_EQ(batch.width[i], tr->width);
      EXPECT_EQ(batch.type[i], static_cast<uint8_t>(tr->type));
      EXPECT_GE(batch.refs[i].agent, v.agent_begin);
      EXPECT_LT(batch.refs[i].agent, v.agent_end);
    }
    // Padding slots are zero after a full batch was followed by a partial one.
    for (int i = batch.size(); i < batch.capacity(); ++i) EXPECT_EQ(batch.x[batch.at(i, 3)], 0.f);
  }
  EXPECT_EQ(got, expected);
  EXPECT_EQ(batches, static_cast<int>((expected.size() + 3) / 4));
}

TEST(Batch, BatchSizeMustBeAPowerOfTwo) {
  EXPECT_THROW(AgentBatch(6), Error);
  EXPECT_THROW(BatchReader({}, 12), Error);
  EXPECT_NO_THROW(AgentBatch(8));
}

}  // namespace
}  // namespace trajrobust
