// The command-line program end to end: generate -> validate -> info, the
// Python reader written from docs/shard-format.md, flags and their errors.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>

#include "tests/test_util.h"
#include "kernels/isa.h"
#include "trajrobust/model_config.h"
#include "trajrobust/predictor.h"
#include "trajrobust/shard.h"
#include "trajrobust/torch_hooks.h"

namespace trajrobust {
namespace {

using testing::run_cli;
using testing::TempDir;

TEST(Cli, GenerateValidateInfo) {
  TempDir tmp;
  const std::string dir = tmp.file("d");
  auto r = run_cli("generate --out " + dir + " --scenes 12 --seed 5 --scenes-per-shard 5 --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(list_shards({dir}).size(), 3u);

  r = run_cli("validate " + dir);
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("3 shards ok, 0 bad"), std::string::npos) << r.out;

  r = run_cli("info --json " + dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["scenes"], 12);
  EXPECT_EQ(j["shards"], 3);
  EXPECT_GT(j["agents"].get<int>(), 12 * 10);
  EXPECT_GE(j["targets"].get<int>(), 12);
  EXPECT_LE(j["targets"].get<int>(), 12 * 8);
  EXPECT_TRUE(j["checksums_ok"].get<bool>());
  EXPECT_GT(j["map_features_by_kind"]["lane"].get<int>(), 0);
  int by_type = 0;
  for (const auto& [k, v] : j["targets_by_type"].items()) by_type += v.get<int>();
  EXPECT_EQ(by_type, j["targets"].get<int>());

  r = run_cli("info " + dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("checksums     ok"), std::string::npos) << r.out;
}

TEST(Cli, SameSeedGivesByteIdenticalShardsWithOneOrTwoThreads) {
  TempDir tmp;
  ASSERT_EQ(run_cli("generate --out " + tmp.file("a") + " --scenes 9 --seed 11 --scenes-per-shard 4 --threads 1 --quiet").exit_code, 0);
  ASSERT_EQ(run_cli("generate --out " + tmp.file("b") + " --scenes 9 --seed 11 --scenes-per-shard 4 --threads 2 --quiet").exit_code, 0);
  ASSERT_EQ(run_cli("generate --out " + tmp.file("c") + " --scenes 9 --seed 12 --scenes-per-shard 4 --quiet").exit_code, 0);
  const auto a = list_shards({tmp.file("a")}), b = list_shards({tmp.file("b")}), c = list_shards({tmp.file("c")});
  ASSERT_EQ(a.size(), 3u);
  ASSERT_EQ(b.size(), 3u);
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(testing::read_bytes(a[i]), testing::read_bytes(b[i])) << a[i];
    EXPECT_NE(testing::read_bytes(a[i]), testing::read_bytes(c[i])) << "another seed gave the same shard";
  }
}

TEST(Cli, PythonReaderFollowsTheDocument) {
  if (std::system("/usr/bin/python3 -c 'import numpy' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "Debian's python3-numpy is not installed (make -f Makefile.ci deps installs it)";
  TempDir tmp;
  const std::string dir = tmp.file("d");
  ASSERT_EQ(run_cli("generate --out " + dir + " --scenes 6 --seed 2 --scenes-per-shard 3 --quiet").exit_code, 0);
  const auto engine = nlohmann::json::parse(run_cli("info --json " + dir).out);
  std::string files;
  for (const auto& p : list_shards({dir})) files += " " + p;
  const std::string out = tmp.file("py.json");
  const std::string cmd = "/usr/bin/python3 " + std::string(TRAJROBUST_SOURCE_DIR) + "/tools/read_shard.py" + files + " > " + out;
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  std::ifstream f(out);
  const auto py = nlohmann::json::parse(f);
  for (const char* key : {"shards", "scenes", "agents", "targets", "targets_by_type", "map_features_by_kind", "map_points", "signals"})
    EXPECT_EQ(py[key], engine[key]) << key;
  EXPECT_EQ(py["first_scenario_id"].get<std::string>(), std::string(Shard::open(list_shards({dir})[0])->scene(0).scenario_id()));
}

// Every command `trajrobust --help` lists has its own --help.
TEST(Cli, HelpForEveryCommand) {
  const auto list = run_cli("--help");
  ASSERT_EQ(list.exit_code, 0);
  std::istringstream lines(list.out.substr(list.out.find("commands:")));
  std::vector<std::string> commands;
  for (std::string line; std::getline(lines, line);)
    if (line.rfind("  ", 0) == 0) commands.push_back(line.substr(2, line.find(' ', 2) - 2));
  EXPECT_GE(commands.size(), 11u) << list.out;
  for (const auto& cmd : commands) {
    if (cmd == "version") continue;
    const auto r = run_cli(cmd + " --help");
    EXPECT_EQ(r.exit_code, 0) << cmd;
    EXPECT_NE(r.out.find("usage: trajrobust " + cmd), std::string::npos) << cmd << ": " << r.out;
  }
  EXPECT_EQ(run_cli("version").exit_code, 0);
  EXPECT_EQ(run_cli("").exit_code, 2);
  // What the help promises is what the command takes.
  const std::string train = run_cli("train --help").out;
  for (const auto& m : model_names())
    if (is_learned(m)) {
      EXPECT_NE(train.find(m), std::string::npos) << "train --help omits " << m;
    }
  EXPECT_NE(run_cli("import-womd --help").out.find("tf.Example"), std::string::npos);
}

// A libtorch error carries a backtrace: the user sees its first line, and the
// line names the log with the rest (a damaged checkpoint makes torch::load throw).
TEST(CliErrors, ALibtorchErrorIsOneLineAndTheBacktraceGoesToALog) {
  TempDir tmp;
  ASSERT_EQ(run_cli("generate --quiet --out " + tmp.file("d") + " --scenes 3 --seed 2").exit_code, 0);
  const std::string w = tmp.file("w.safetensors");
  const std::string train = "train --model lstm --data " + tmp.file("d") + " --val " + tmp.file("d") + " --out " + w +
                            " --batch 16 --seed 1 --epochs 1 --quiet";
  ASSERT_EQ(run_cli(train).exit_code, 0);
  // The rerun resumes from the checkpoint, whose model file is now garbage.
  testing::write_bytes(w + ".ckpt.model.pt", std::vector<char>(100, 'x'));
  const auto r = run_cli(train);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(w + ".ckpt.model.pt: cannot resume from this checkpoint"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(w + ".error.log"), std::string::npos) << r.err;
  const auto log = testing::read_bytes(w + ".error.log");
  EXPECT_GT(testing::count_lines(std::string(log.begin(), log.end())), 1);
}

// The plot scripts run without a shell (a quote in the run folder's name is
// fine); a failing one's traceback goes to RUN/plots.log, not to the screen.
TEST(CliErrors, PlotScriptsRunWithoutAShellAndTheirOutputGoesToALog) {
  if (std::system("/usr/bin/python3 -c 'import matplotlib' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "Debian's python3-matplotlib is not installed (make -f Makefile.ci deps installs it)";
  TempDir tmp;
  ASSERT_EQ(run_cli("generate --quiet --out " + tmp.file("d") + " --scenes 3 --seed 2").exit_code, 0);
  const std::string run = tmp.file("it's a run");
  const std::string sweep = "sweep --quiet --models cv --perturbations original,late_detection --data " + tmp.file("d") +
                            " --out \"" + run + "\"";
  auto r = run_cli(sweep);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(run + "/density_delta.png"));
  EXPECT_FALSE(std::filesystem::exists(run + "/plots.log")) << "an empty log is not kept";

  const std::string fake = tmp.file("python");
  const std::string text = "#!/bin/sh\necho 'Traceback (most recent call last):' >&2\necho '  File x' >&2\nexit 3\n";
  testing::write_bytes(fake, std::vector<char>(text.begin(), text.end()));
  std::filesystem::permissions(fake, std::filesystem::perms::owner_all);
  ::setenv("TRAJROBUST_PYTHON", fake.c_str(), 1);
  r = run_cli(sweep);
  ::unsetenv("TRAJROBUST_PYTHON");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(run + "/plots.log"), std::string::npos) << r.err;
  EXPECT_EQ((r.out + r.err).find("Traceback"), std::string::npos) << r.out;
  const auto log = testing::read_bytes(run + "/plots.log");
  EXPECT_NE(std::string(log.begin(), log.end()).find("Traceback"), std::string::npos);
}

struct BadFlag {
  std::string args, message;
};

class CliBadFlags : public ::testing::TestWithParam<BadFlag> {};

TEST_P(CliBadFlags, AreOneLineErrors) {
  TempDir tmp;
  std::string args = GetParam().args;
  if (const auto at = args.find("@OUT"); at != std::string::npos) args.replace(at, 4, tmp.file("o"));
  const auto r = run_cli(args);
  EXPECT_NE(r.exit_code, 0) << args;
  EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(GetParam().message), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(tmp.file("o"))) << "a failed command left output behind";
}

INSTANTIATE_TEST_SUITE_P(
    All, CliBadFlags,
    ::testing::Values(BadFlag{"frobnicate", "unknown command 'frobnicate'"},
                      BadFlag{"generate --out @OUT --scenes 3 --bogus", "unknown flag --bogus"},
                      BadFlag{"generate --out @OUT --scenes abc", "--scenes: 'abc' is not an integer"},
                      BadFlag{"generate --out @OUT --scenes 0", "--scenes: 0 is out of range"},
                      BadFlag{"generate --out @OUT --scenes -4", "--scenes: -4 is out of range"},
                      BadFlag{"generate --scenes 3", "--out is required"},
                      BadFlag{"generate --out @OUT --scenes 3 --seed x1", "--seed: 'x1' is not a non-negative integer"},
                      BadFlag{"generate --out @OUT --scenes 3 --scenes-per-shard 0", "--scenes-per-shard: 0 is out of range"},
                      BadFlag{"generate --out @OUT --scenes 3 --threads many", "--threads: 'many' is not an integer"},
                      BadFlag{"generate --out @OUT --scenes", "--scenes needs a value"},
                      BadFlag{"generate --out @OUT --scenes 3 --scenes 4", "--scenes given twice"},
                      BadFlag{"info", "needs at least one PATH"},
                      BadFlag{"info --json=yes x", "--json takes no value"},
                      BadFlag{"validate", "needs at least one PATH"}));

}  // namespace
}  // namespace trajrobust

namespace trajrobust {
namespace {

// info --compute: the models' MACs per target and the measured int8 peak.
TEST(CliInfo, ComputeCountsEachModelsMacsAndMeasuresThePeak) {
  auto r = testing::run_cli("info --compute --json --threads 1");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  const auto& macs = j["macs_per_target"];
  EXPECT_EQ(macs["cv"].get<uint64_t>(), 0u);
  EXPECT_EQ(macs["multipath"].get<uint64_t>(), 0u);  // its sets' sizes vary by scene
  // The LSTM, from its architecture: four gates of (input + hidden) a layer,
  // over the 11 history steps (encoder) and the 80 future ones (decoder, with
  // the 2 x hidden head).
  const auto lstm = LstmConfig::from_json(architecture("lstm"));
  uint64_t enc = 0, dec = 0;
  for (int l = 0; l < lstm.layers; ++l) {
    const uint64_t h = static_cast<uint64_t>(lstm.hidden);
    enc += 4 * h * ((l == 0 ? static_cast<uint64_t>(lstm.num_features()) : h) + h);
    dec += 4 * h * ((l == 0 ? 2 : h) + h);
  }
  EXPECT_EQ(macs["lstm"].get<uint64_t>(), kHistorySteps * enc + kFutureSteps * (dec + 2 * static_cast<uint64_t>(lstm.hidden)));
  // MotionCNN: about 64 M a raster (issue 18's count of the shipped network).
  EXPECT_GT(macs["motioncnn"].get<uint64_t>(), 50'000'000u);
  EXPECT_LT(macs["motioncnn"].get<uint64_t>(), 80'000'000u);
  EXPECT_EQ(j["threads"], 1);
  // The probe of the best sequence the CPU has: VNNI's, else AVX2's.
  if (kernels::isa_supported(kernels::Isa::kAvx512Vnni)) {
    EXPECT_EQ(j["int8_peak_instructions"], "vpdpbusd");
  } else if (kernels::isa_supported(kernels::Isa::kAvx2)) {
    EXPECT_EQ(j["int8_peak_instructions"], "vpmaddubsw+vpmaddwd");
  }
  if (kernels::isa_supported(kernels::Isa::kAvx2)) {
    EXPECT_GT(j["int8_peak_macs_per_second"].get<double>(), 1e9);
  } else {
    EXPECT_EQ(j["int8_peak_macs_per_second"].get<double>(), 0.0);
  }
  r = testing::run_cli("info --compute");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("int8 peak"), std::string::npos) << r.out;
  r = testing::run_cli("info --compute --cpu");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("--compute: takes no PATH and no --cpu"), std::string::npos) << r.err;
  EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
  r = testing::run_cli("info --cpu --threads 2");  // the peak's threads mean nothing without it
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("--threads: only with --compute"), std::string::npos) << r.err;
  EXPECT_EQ(testing::count_lines(r.err), 1) << r.err;
}

TEST(CliInfo, CpuSaysWhatItDetectedAndChose) {
  auto r = testing::run_cli("info --cpu");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("kernel sets   scalar"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("(the best supported)"), std::string::npos) << r.out;
  // --json is JSON, for the CPU alone and with data.
  r = testing::run_cli("info --cpu --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto cpu = nlohmann::json::parse(r.out);
  EXPECT_EQ(cpu["kernel_sets"][0], "scalar");
  EXPECT_TRUE(cpu["chosen"].is_string());
  EXPECT_FALSE(cpu["forced_by_env"].get<bool>());
  testing::TempDir tmp;
  ASSERT_EQ(testing::run_cli("generate --quiet --out " + tmp.file("d") + " --scenes 2 --seed 1").exit_code, 0);
  r = testing::run_cli("info --cpu --json " + tmp.file("d"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto both = nlohmann::json::parse(r.out);
  EXPECT_EQ(both["cpu"]["chosen"], cpu["chosen"]);
  EXPECT_TRUE(both.contains("data"));
  ::setenv("TRAJROBUST_ISA", "scalar", 1);
  r = testing::run_cli("info --cpu");
  ::unsetenv("TRAJROBUST_ISA");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("chosen        scalar (forced by TRAJROBUST_ISA=scalar)"), std::string::npos) << r.out;
  ::setenv("TRAJROBUST_ISA", "sse9", 1);
  r = testing::run_cli("info --cpu");
  ::unsetenv("TRAJROBUST_ISA");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("TRAJROBUST_ISA"), std::string::npos) << r.err;
}

// libtorch's products run on OpenBLAS, whose kernels an environment can pin
// (OPENBLAS_CORETYPE): info --cpu says which ran and whether it was pinned.
TEST(CliInfo, CpuSaysWhichBlasKernelsLibtorchRuns) {
  if (!torch_available()) GTEST_SKIP() << "built without libtorch: no BLAS under it";
  const char* had = std::getenv("OPENBLAS_CORETYPE");
  const std::string saved = had ? had : "";
  ::setenv("OPENBLAS_CORETYPE", "Prescott", 1);
  auto r = testing::run_cli("info --cpu");
  ::unsetenv("OPENBLAS_CORETYPE");
  const auto own = testing::run_cli("info --cpu --json");
  if (had) ::setenv("OPENBLAS_CORETYPE", saved.c_str(), 1);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  if (r.out.find("blas          OpenBLAS") == std::string::npos) GTEST_SKIP() << "libtorch's BLAS here is not OpenBLAS";
  EXPECT_NE(r.out.find(", Prescott kernels (pinned by OPENBLAS_CORETYPE=Prescott)"), std::string::npos) << r.out;
  ASSERT_EQ(own.exit_code, 0) << own.err;
  const std::string blas = nlohmann::json::parse(own.out).value("blas", "");
  EXPECT_NE(blas.find(" kernels"), std::string::npos) << blas;
  EXPECT_EQ(blas.find("pinned"), std::string::npos) << blas;  // OpenBLAS's own choice for this CPU
}

}  // namespace
}  // namespace trajrobust
