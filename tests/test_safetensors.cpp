// safetensors round trip, and clear errors for files that do not fit a model.
#include <gtest/gtest.h>

#include <cstring>

#include "tests/test_util.h"
#include "trajrobust/error.h"
#include "trajrobust/safetensors.h"

namespace trajrobust {
namespace {

TensorFile sample() {
  TensorFile f;
  f.tensors["b.bias"] = Tensor::f32({3}, {1.f, -2.f, 3.5f});
  f.tensors["a.weight"] = Tensor::f32({2, 3}, {1, 2, 3, 4, 5, 6});
  f.metadata["config"] = "{\"hidden\":128}";
  f.metadata["seed"] = "7";
  return f;
}

TEST(Safetensors, RoundTrip) {
  testing::TempDir tmp;
  write_safetensors(tmp.file("w.safetensors"), sample());
  const auto back = read_safetensors(tmp.file("w.safetensors"));
  ASSERT_EQ(back.tensors.size(), 2u);
  EXPECT_EQ(back.metadata.at("config"), "{\"hidden\":128}");
  EXPECT_EQ(back.tensors.at("a.weight").shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(back.tensors.at("b.bias").f32_data()[2], 3.5f);
  // The layout PyTorch's reader expects: u64 header length, JSON, data.
  const auto bytes = testing::read_bytes(tmp.file("w.safetensors"));
  uint64_t n = 0;
  std::memcpy(&n, bytes.data(), 8);
  EXPECT_EQ(n % 8, 0u);
  EXPECT_EQ(bytes[8], '{');
  EXPECT_EQ(bytes.size(), 8 + n + (3 + 6) * 4);
}

TEST(Safetensors, CheckNamesWhatDoesNotFit) {
  const auto f = sample();
  std::map<std::string, TensorSpec> want = {{"a.weight", {"F32", {2, 3}}}, {"b.bias", {"F32", {3}}}};
  EXPECT_NO_THROW(check_tensors(f, want, "w.safetensors"));
  want["a.weight"].shape = {3, 2};
  want["c.weight"] = {"F32", {1}};
  try {
    check_tensors(f, want, "w.safetensors");
    FAIL();
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("w.safetensors: "), std::string::npos);
    EXPECT_NE(m.find("tensor 'a.weight' has shape [2, 3], expected [3, 2]"), std::string::npos) << m;
    EXPECT_NE(m.find("missing tensor 'c.weight'"), std::string::npos) << m;
  }
  want = {{"a.weight", {"F32", {2, 3}}}};
  EXPECT_THROW(check_tensors(f, want, "w"), Error);  // b.bias unexpected
}

TEST(Safetensors, DamagedFiles) {
  testing::TempDir tmp;
  const std::string p = tmp.file("w.safetensors");
  write_safetensors(p, sample());
  auto bytes = testing::read_bytes(p);
  testing::write_bytes(p, std::vector<char>(bytes.begin(), bytes.begin() + 5));
  EXPECT_THROW(read_safetensors(p), Error);
  testing::write_bytes(p, std::vector<char>(bytes.begin(), bytes.end() - 4));
  EXPECT_THROW(read_safetensors(p), Error);
  auto bad = bytes;
  bad[8] = 'x';
  testing::write_bytes(p, bad);
  EXPECT_THROW(read_safetensors(p), Error);
  EXPECT_THROW(read_safetensors(tmp.file("missing")), Error);
}

}  // namespace
}  // namespace trajrobust

namespace trajrobust {
namespace {

// The shipped weights carry the checksum, and trajrobust's writer gives back their
// exact bytes (so tools/add_weights_checksum.py and the writer agree).
TEST(Safetensors, ShippedWeightsCarryTheirChecksumAndRewriteToTheSameBytes) {
  testing::TempDir dir;
  int n = 0;
  for (const auto& e : std::filesystem::directory_iterator(std::string(TRAJROBUST_SOURCE_DIR) + "/models")) {
    if (e.path().extension() != ".safetensors") continue;
    const std::string bytes = testing::read_file(e.path().string());
    EXPECT_NE(bytes.find("\"trajrobust_crc32\":\""), std::string::npos) << e.path();
    write_safetensors(dir.file("w"), read_safetensors(e.path().string()));
    EXPECT_EQ(testing::read_file(dir.file("w")), bytes) << e.path();
    ++n;
  }
  EXPECT_EQ(n, 8);
}

TEST(Safetensors, ADamagedByteOrAMissingChecksumIsRefused) {
  testing::TempDir dir;
  TensorFile f;
  f.tensors["w"] = Tensor::f32({4}, {1, 2, 3, 4});
  f.metadata["provenance"] = "a test";
  write_safetensors(dir.file("ok"), f);
  EXPECT_EQ(read_safetensors(dir.file("ok")).metadata, f.metadata);
  std::string bytes = testing::read_file(dir.file("ok"));
  bytes[bytes.size() - 3] ^= 0x10;  // inside the tensor data: still finite, so only the checksum can tell
  testing::write_bytes(dir.file("bad"), std::vector<char>(bytes.begin(), bytes.end()));
  try {
    read_safetensors(dir.file("bad"));
    ADD_FAILURE() << "a damaged file was read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("checksum mismatch"), std::string::npos) << e.what();
  }
  std::string renamed = testing::read_file(dir.file("ok"));
  renamed.replace(renamed.find("trajrobust_crc32"), 16, "trajrobust_crc33");
  testing::write_bytes(dir.file("nokey"), std::vector<char>(renamed.begin(), renamed.end()));
  try {
    read_safetensors(dir.file("nokey"));
    ADD_FAILURE() << "a file of trajrobust's without its checksum was read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no trajrobust_crc32 checksum"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace trajrobust
