// Every input the fuzzer ever crashed on (tests/fuzz/regressions/<target>/),
// replayed through its target in the ordinary build; and each target on a few
// inputs of every shape, so a target that breaks is seen here before a fuzz run.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>

#include "tests/fuzz/targets.h"

namespace trajrobust {
namespace {

namespace fs = std::filesystem;

std::vector<uint8_t> read_bytes(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

TEST(FuzzRegressions, EverySavedCrashIsNowRefusedOrAccepted) {
  const fs::path root = fs::path(TRAJROBUST_SOURCE_DIR) / "tests/fuzz/regressions";
  ASSERT_TRUE(fs::is_directory(root)) << root;
  int files = 0;
  for (const auto& dir : fs::directory_iterator(root)) {
    if (!dir.is_directory()) continue;  // the README
    const auto* target = fuzz::find_target(dir.path().filename().string());
    ASSERT_NE(target, nullptr) << dir.path() << " is not a fuzz target's name";
    for (const auto& file : fs::directory_iterator(dir.path())) {
      const auto bytes = read_bytes(file.path());
      SCOPED_TRACE(file.path().string());
      EXPECT_NO_THROW(target->run(bytes.data(), bytes.size()));
      ++files;
    }
  }
  RecordProperty("files", files);
}

TEST(FuzzRegressions, EveryTargetTakesEmptyRandomAndRepeatedInput) {
  std::mt19937 rng(1);
  for (const auto& t : fuzz::targets()) {
    SCOPED_TRACE(std::string(t.name));
    std::vector<std::vector<uint8_t>> inputs = {{}, {0}, std::vector<uint8_t>(4096, 0xff), std::vector<uint8_t>(100, '<')};
    for (int i = 0; i < 20; ++i) {
      std::vector<uint8_t> v(rng() % 512);
      for (auto& b : v) b = static_cast<uint8_t>(rng());
      inputs.push_back(v);
    }
    for (const auto& in : inputs) EXPECT_NO_THROW(t.run(in.data(), in.size()));
  }
}

}  // namespace
}  // namespace trajrobust
