// Every kind of damaged shard gets a one-line error that names the file and
// the problem, from the library and from `trajrobust validate`; nothing crashes.
#include <gtest/gtest.h>

#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>

#include "tests/test_util.h"
#include "trajrobust/checksum.h"
#include "trajrobust/error.h"
#include "trajrobust/shard.h"

namespace trajrobust {
namespace {

using testing::TempDir;

// A padded producer note leaves room to rewrite the directory in place.
const std::string kRoomyProducer(200, 'p');

class BadShard : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = tmp_.file("s.trs");
    const std::vector<Scene> scenes = {testing::make_test_scene(1), testing::make_test_scene(2)};
    write_shard(path_, scenes, kRoomyProducer);
    bytes_ = testing::read_bytes(path_);
  }

  template <class T>
  T get(std::size_t at) const {
    T v;
    std::memcpy(&v, bytes_.data() + at, sizeof v);
    return v;
  }
  template <class T>
  void put(std::size_t at, T v) {
    std::memcpy(bytes_.data() + at, &v, sizeof v);
  }
  nlohmann::json directory() const {
    return nlohmann::json::parse(std::string(bytes_.data() + get<uint64_t>(16), get<uint64_t>(24)));
  }
  // Rewrites the directory in place (same region, new CRC), as a writer with a bug might.
  void set_directory(nlohmann::json dir) {
    dir["producer"] = "";
    const std::string text = dir.dump();
    ASSERT_LE(text.size(), get<uint64_t>(24) + kRoomyProducer.size());
    std::memcpy(bytes_.data() + get<uint64_t>(16), text.data(), text.size());
    put<uint64_t>(24, text.size());
    put<uint32_t>(32, crc32(text.data(), text.size()));
  }
  nlohmann::json& column(nlohmann::json& dir, const std::string& name) {
    for (auto& c : dir["columns"])
      if (c["name"] == name) return c;
    throw std::runtime_error("no column " + name);
  }
  // Overwrites bytes of a column and fixes its checksum, so only the value checks can catch it.
  template <class T>
  void poke_column(const std::string& name, std::size_t index, T value) {
    auto dir = directory();
    auto& c = column(dir, name);
    const std::size_t off = c["offset"].get<std::size_t>();
    put<T>(off + index * sizeof(T), value);
    c["crc32"] = crc32(bytes_.data() + off, c["nbytes"].get<std::size_t>());
    set_directory(dir);
  }

  // Expects both the library and the CLI to reject the file with `problem` in a one-line message.
  void expect_rejected(const std::string& problem, Verify verify = Verify::kStructure) {
    testing::write_bytes(path_, bytes_);
    try {
      Shard::open(path_, verify);
      ADD_FAILURE() << "opened a bad shard without error (expected '" << problem << "')";
    } catch (const Error& e) {
      const std::string msg = e.what();
      EXPECT_EQ(msg.rfind(path_ + ": ", 0), 0u) << msg;
      EXPECT_NE(msg.find(problem), std::string::npos) << msg;
      EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
    }
    const auto r = testing::run_cli("validate " + path_);
    EXPECT_EQ(r.exit_code, 1) << r.out << r.err;
    EXPECT_NE(r.out.find("FAIL  " + path_ + ": "), std::string::npos) << r.out;
    EXPECT_NE(r.out.find(problem), std::string::npos) << r.out;
    const auto info = testing::run_cli("info " + path_);
    EXPECT_EQ(info.exit_code, 1);
    EXPECT_EQ(testing::count_lines(info.err), 1) << info.err;
    EXPECT_NE(info.err.find(path_), std::string::npos) << info.err;
  }

  TempDir tmp_;
  std::string path_;
  std::vector<char> bytes_;
};

TEST_F(BadShard, IntactShardPasses) {
  EXPECT_NO_THROW(Shard::open(path_, Verify::kFull));
  const auto r = testing::run_cli("validate " + path_);
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
}

TEST_F(BadShard, Truncated) {
  bytes_.resize(bytes_.size() / 2);
  expect_rejected("truncated");
}

TEST_F(BadShard, TruncatedInsideTheHeader) {
  bytes_.resize(20);
  expect_rejected("truncated");
}

TEST_F(BadShard, EmptyFile) {
  bytes_.clear();
  expect_rejected("truncated");
}

TEST_F(BadShard, WrongMagic) {
  bytes_[0] = 'X';
  expect_rejected("bad magic");
}

TEST_F(BadShard, UnknownVersion) {
  put<uint32_t>(8, 7);
  expect_rejected("unsupported shard version 7");
}

TEST_F(BadShard, DirectoryChecksum) {
  bytes_[get<uint64_t>(16) + 10] ^= 0x20;
  expect_rejected("directory checksum mismatch");
}

TEST_F(BadShard, DirectoryNotJson) {
  auto text = std::string("{not json");
  std::memcpy(bytes_.data() + 64, text.data(), text.size());
  put<uint64_t>(24, text.size());
  put<uint32_t>(32, crc32(text.data(), text.size()));
  expect_rejected("not valid JSON");
}

TEST_F(BadShard, ColumnChecksum) {
  auto dir = directory();
  const std::size_t off = column(dir, "agent/heading")["offset"].get<std::size_t>();
  bytes_[off + 17] ^= 0x01;
  // Structure checks do not read column data; the full check does.
  testing::write_bytes(path_, bytes_);
  EXPECT_NO_THROW(Shard::open(path_, Verify::kStructure));
  expect_rejected("column 'agent/heading': checksum mismatch", Verify::kFull);
}

TEST_F(BadShard, OffsetOutsideTheFile) {
  auto dir = directory();
  column(dir, "point/x")["offset"] = (bytes_.size() / 64 + 10) * 64;
  set_directory(dir);
  expect_rejected("column 'point/x': data lies outside the file");
}

TEST_F(BadShard, OffsetNotAligned) {
  auto dir = directory();
  column(dir, "agent/vx")["offset"] = column(dir, "agent/vx")["offset"].get<uint64_t>() + 4;
  set_directory(dir);
  expect_rejected("not 64-byte aligned");
}

TEST_F(BadShard, ShapeDisagreesWithCounts) {
  auto dir = directory();
  column(dir, "agent/x")["shape"][1] = 90;
  set_directory(dir);
  expect_rejected("column 'agent/x': shape does not match");
}

TEST_F(BadShard, WrongDtype) {
  auto dir = directory();
  column(dir, "agent/y")["dtype"] = "<f8";
  set_directory(dir);
  expect_rejected("column 'agent/y': dtype");
}

TEST_F(BadShard, MissingColumn) {
  auto dir = directory();
  auto& cols = dir["columns"];
  for (std::size_t i = 0; i < cols.size(); ++i)
    if (cols[i]["name"] == "agent/valid") cols.erase(i);
  set_directory(dir);
  expect_rejected("missing column 'agent/valid'");
}

TEST_F(BadShard, MissingField) {
  auto dir = directory();
  dir.erase("counts");
  set_directory(dir);
  expect_rejected("missing field 'counts'");
}

TEST_F(BadShard, NoScenes) {
  auto dir = directory();
  dir["counts"]["scenes"] = 0;
  set_directory(dir);
  expect_rejected("shard has no scenes");
}

TEST_F(BadShard, AgentOffsetsDecrease) {
  poke_column<uint32_t>("scene/agent_offsets", 1, 100000);
  expect_rejected("column 'scene/agent_offsets'");
}

TEST_F(BadShard, CurrentStepOutOfRange) {
  poke_column<int32_t>("scene/current_step", 1, 91);
  expect_rejected("current_step 91 out of range");
}

TEST_F(BadShard, NanWhereValid) {
  // Agent 0 of scene 0 is valid at the current step (the test scene keeps it valid).
  poke_column<float>("agent/x", kCurrentStep, std::numeric_limits<float>::quiet_NaN());
  testing::write_bytes(path_, bytes_);
  EXPECT_NO_THROW(Shard::open(path_, Verify::kStructure));
  expect_rejected("non-finite agent/x at valid step 10", Verify::kFull);
}

TEST_F(BadShard, InfiniteMapPoint) {
  poke_column<float>("point/y", 3, std::numeric_limits<float>::infinity());
  expect_rejected("point/y row 3: non-finite", Verify::kFull);
}

TEST_F(BadShard, AgentTypeOutOfRange) {
  poke_column<uint8_t>("agent/type", 2, 9);
  expect_rejected("type 9 out of range", Verify::kFull);
}

TEST_F(BadShard, TrailingGarbage) {
  bytes_.push_back('x');
  expect_rejected("trailing bytes");
}

TEST(BadPaths, FolderWithoutShardsAndMissingFiles) {
  TempDir tmp;
  std::filesystem::create_directories(tmp.file("empty"));
  auto r = testing::run_cli("validate " + tmp.file("empty"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(tmp.file("empty") + ": folder holds no shards"), std::string::npos) << r.err;
  r = testing::run_cli("info " + tmp.file("nope.trs"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find(tmp.file("nope.trs") + ": no such file"), std::string::npos) << r.err;
}

TEST(BadPaths, ValidateReportsEveryBadShardAndCountsThem) {
  TempDir tmp;
  const std::vector<Scene> scenes = {testing::make_test_scene(3)};
  write_shard(tmp.file("a.trs"), scenes);
  write_shard(tmp.file("b.trs"), scenes);
  auto b = testing::read_bytes(tmp.file("b.trs"));
  b[1] = 'Z';
  testing::write_bytes(tmp.file("b.trs"), b);
  write_shard(tmp.file("c.trs"), scenes);
  const auto r = testing::run_cli("validate " + tmp.path().string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.out.find("ok    " + tmp.file("a.trs")), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("FAIL  " + tmp.file("b.trs") + ": not a trajrobust shard (bad magic)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("ok    " + tmp.file("c.trs")), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("2 shards ok, 1 bad"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace trajrobust
