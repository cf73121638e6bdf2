// External models inside a sweep: the command template's words (no shell),
// the export -> command -> score loop, its rerun, and every way a command
// can fail.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>

#include "datasets/synthetic/generator.h"
#include "tests/test_util.h"
#include "trajrobust/csv.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/error.h"
#include "trajrobust/external.h"

namespace trajrobust {
namespace {

namespace fs = std::filesystem;

TEST(ExternalCommand, WordsSplitAsAShellSplitsThemWithNothingExpanded) {
  using V = std::vector<std::string>;
  EXPECT_EQ(split_command("python3 predict.py --in {in} --out {out}", "--external m"),
            (V{"python3", "predict.py", "--in", "{in}", "--out", "{out}"}));
  EXPECT_EQ(split_command("a 'b c' \"d \\\"e\\\" $HOME\" f\\ g", "x"), (V{"a", "b c", "d \"e\" $HOME", "f g"}));
  EXPECT_EQ(split_command("echo $(rm -rf /) | tee > x; ls", "x"), (V{"echo", "$(rm", "-rf", "/)", "|", "tee", ">", "x;", "ls"}));
  EXPECT_EQ(split_command("  a\t'b'\"\"  ", "x"), (V{"a", "b"}));
  for (const char* bad : {"a 'b", "a \"b", "a \\", "   "}) {
    try {
      split_command(bad, "--external m");
      ADD_FAILURE() << bad;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("--external m: "), std::string::npos) << e.what();
    }
  }
  const V filled = fill_command({"x", "--in={in}", "{out}/{out}"}, "/r/it's here", "/o; rm -rf ~");
  EXPECT_EQ(filled, (V{"x", "--in=/r/it's here", "/o; rm -rf ~//o; rm -rf ~"}));
}

class ExternalSweep : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    DatasetWriteOptions opt;
    opt.scenes_per_shard = 3;
    write_dataset(dir_->file("data"), 5, [](uint64_t i) { return synth::generate_scene(44, i); }, opt);
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  static std::string sweep(const std::string& out, const std::string& extra) {
    return "sweep --no-plots --data " + dir_->file("data") + " --perturbations original,missing_road,late_detection --out '" + out +
           "' " + extra;
  }
  static testing::TempDir* dir_;
};
testing::TempDir* ExternalSweep::dir_ = nullptr;

TEST_F(ExternalSweep, AFailingCommandIsOneLineNamingThePerturbationAndTheLog) {
  struct Case {
    std::string flags, expect;
  };
  for (const auto& c : std::vector<Case>{{"--models ext:bad --external bad=false", "the command failed (exit status 1)"},
                                         {"--models ext:slow --external 'slow=sleep 30' --external-timeout 0.5", "timed out after 0.5 s"},
                                         {"--models ext:none --external none=true", "wrote no predictions"},
                                         {"--models cv,ext:x --external 'x=nonexistent-program-xyz'", "cannot run"},
                                         {"--models ext:q --external \"q=python3 'unbalanced\"", "unbalanced"},
                                         {"--models cv,ext:y", "needs --external y=CMD"},
                                         {"--models cv --external z=true", "not in --models"}}) {
    const std::string out = dir_->file("fail");
    const auto r = testing::run_cli(sweep(out, c.flags + " --quiet"));
    EXPECT_NE(r.exit_code, 0) << c.flags;
    EXPECT_EQ(testing::count_lines(r.err), 1) << c.flags << "\n" << r.err;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.flags << "\n" << r.err;
    if (c.expect.find("exit status") != std::string::npos || c.expect.find("timed out") != std::string::npos) {
      EXPECT_NE(r.err.find("on original"), std::string::npos) << r.err;
      EXPECT_NE(r.err.find("log.txt"), std::string::npos) << r.err;
    }
    EXPECT_FALSE(fs::exists(out + "/summary.json")) << c.flags;
  }
}

// The whole loop with tools/external_cv.py, in a run folder whose name has a
// blank and a quote (the command gets each path as one argument).
TEST_F(ExternalSweep, ExternalRowsJoinTheBuiltInOnesAndARerunReusesThem) {
  const std::string protos = std::string(TRAJROBUST_SOURCE_DIR) + "/../shared/womd-protos";
  if (!fs::exists(protos)) GTEST_SKIP() << "Waymo's .proto files are not here (" << protos << "): ../shared is absent on this machine";
  const std::string out = dir_->file("run with space");
  const std::string cmd = "--models cv,ext:xcv --external \"xcv=/usr/bin/python3 " + std::string(TRAJROBUST_SOURCE_DIR) +
                          "/tools/external_cv.py --in {in} --out {out} --protos " + protos + "\"";
  const auto r = testing::run_cli(sweep(out, cmd));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("--external xcv on missing_road: exported and predicted"), std::string::npos) << r.err;
  std::ifstream f(out + "/per_trajectory.csv");
  CsvReader csv(f, out + "/per_trajectory.csv");
  const std::size_t cm = csv.column("model"), cp = csv.column("perturbation"), cd = csv.column("delta"), cs = csv.column("scored");
  std::map<std::string, int> rows;
  std::vector<std::string> row;
  while (csv.next(row)) {
    ++rows[row[cm]];
    if (row[cm] == "xcv" && row[cp] == "missing_road" && row[cs] == "1") {
      EXPECT_EQ(std::stod(row[cd]), 0.0) << "the road moved CV";
    }
  }
  EXPECT_GT(rows["xcv"], 0);
  EXPECT_EQ(rows["xcv"], rows["cv"]) << "one row per trajectory and perturbation for each model";
  const std::string table = testing::read_file(out + "/table.md");
  EXPECT_NE(table.find("xcv"), std::string::npos) << table;
  const auto stamp = fs::last_write_time(out + "/external/xcv/original/log.txt");
  const std::string first = testing::read_file(out + "/per_trajectory.csv");

  const auto again = testing::run_cli(sweep(out, cmd));
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_NE(again.err.find("--external xcv on original: up to date, reused"), std::string::npos) << again.err;
  EXPECT_EQ(fs::last_write_time(out + "/external/xcv/original/log.txt"), stamp) << "the command ran again";
  EXPECT_EQ(testing::read_file(out + "/per_trajectory.csv"), first);
}

}  // namespace
}  // namespace trajrobust
