// The MPI tier (ctest -L mpi; make -f Makefile.ci test-mpi): the program under
// mpirun on localhost, oversubscribed. A distributed sweep or score writes the
// bytes of one process for any number of ranks; one rank failing (killed, or a bad
// shard) ends the job with a line naming it and no half-written output; ranks
// started on different inputs are refused before any work.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>
#include <tuple>

#include "datasets/synthetic/generator.h"
#include "datasets/womd/tfrecord.h"
#include "datasets/womd/womd.h"
#include "tests/submission_util.h"
#include "tests/test_util.h"

namespace trajrobust {
namespace {

namespace fs = std::filesystem;
using testing::run_cli;
using testing::run_command;
using testing::TempDir;

const char* const kOutputs[] = {"summary.json", "per_trajectory.csv", "histograms.csv", "table.md"};
const std::string kCli = TRAJROBUST_CLI_PATH;

// mpirun on this machine: as many ranks as asked on two cores, as root in CI.
std::string mpirun(int ranks) {
  return "mpirun --oversubscribe" + std::string(::geteuid() == 0 ? " --allow-run-as-root" : "") +
         " --mca btl_vader_single_copy_mechanism none -n " + std::to_string(ranks) + " ";
}

bool have_mpirun() { return std::system("command -v mpirun >/dev/null 2>&1") == 0; }

// The lines of `text` that start with `prefix`.
std::vector<std::string> lines_starting(const std::string& text, const std::string& prefix) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);)
    if (l.rfind(prefix, 0) == 0) lines.push_back(l);
  return lines;
}

// The lines of the program's own (not mpirun's) on stderr.
std::vector<std::string> own_lines(const std::string& err) { return lines_starting(err, "trajrobust"); }

class Mpi : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    // Five shards of uneven sizes (5, 5, 5, 5, 1 scenes), so plans differ with the ranks.
    ASSERT_EQ(run_cli("generate --out " + data() + " --scenes 21 --seed 12 --scenes-per-shard 5 --quiet").exit_code, 0);
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  void SetUp() override {
    if (!TRAJROBUST_CLI_HAS_MPI) GTEST_SKIP() << "this build has no MPI (install libopenmpi-dev and reconfigure)";
    if (!have_mpirun()) GTEST_SKIP() << "mpirun is not installed (openmpi-bin)";
  }
  static std::string data() { return dir_->file("data"); }
  // One process's sweep of data(), made by the first test that asks (each test
  // runs in a process of its own, and most need none).
  static std::string reference() {
    const std::string ref = dir_->file("reference");
    if (!fs::exists(ref)) {
      const auto r = run_cli(sweep_flags(data(), ref));
      if (r.exit_code != 0) ADD_FAILURE() << "the one-process sweep failed: " << r.err;
    }
    return ref;
  }
  // The shipped int8 models, the study's perturbations and a random one.
  static std::string sweep_flags(const std::string& data, const std::string& out) {
    return "sweep --data " + data + " --models cv,lstm,motioncnn,multipath --perturbations "
           "original,missing_road,late_detection,noisy_heading,position_noise --seed 3 --batch 16 --no-plots --quiet --threads 1 --out " +
           out;
  }
  static void expect_same_outputs(const std::string& a, const std::string& b, const std::string& what) {
    for (const char* f : kOutputs) {
      const std::string x = testing::read_file(a + "/" + f), y = testing::read_file(b + "/" + f);
      EXPECT_FALSE(x.empty()) << what << ": " << f;
      EXPECT_TRUE(x == y) << what << ": " << f << " differs from one process's";
    }
  }
  static TempDir* dir_;
};
TempDir* Mpi::dir_ = nullptr;

TEST_F(Mpi, SweepWritesOneProcesssBytesOnOneToFourRanks) {
  TempDir tmp;
  for (int k = 1; k <= 4; ++k) {
    const std::string out = tmp.file("run" + std::to_string(k));
    const auto r = run_command(mpirun(k) + kCli + " " + sweep_flags(data(), out));
    ASSERT_EQ(r.exit_code, 0) << k << " ranks: " << r.err;
    expect_same_outputs(reference(), out, std::to_string(k) + " ranks");
    // run.json's plan: every shard once, balanced by targets.
    const auto run = nlohmann::json::parse(testing::read_file(out + "/run.json"));
    if (k == 1) {
      EXPECT_FALSE(run.contains("mpi")) << "one rank is a single process";
      continue;
    }
    ASSERT_TRUE(run.contains("mpi")) << k;
    EXPECT_EQ(run["mpi"]["ranks"], k);
    std::multiset<std::string> shards;
    uint64_t targets = 0;
    for (const auto& p : run["mpi"]["plan"]) {
      for (const auto& s : p["shards"]) shards.insert(s.get<std::string>());
      targets += p["targets"].get<uint64_t>();
      EXPECT_GT(p["bytes_sent"].get<uint64_t>(), 0u);
    }
    EXPECT_EQ(shards.size(), 5u) << k;
    EXPECT_EQ(std::set<std::string>(shards.begin(), shards.end()).size(), 5u) << k << ": a shard in two shares";
    EXPECT_EQ(targets, run["trajectories"].get<uint64_t>());
  }
}

TEST_F(Mpi, MoreRanksThanShardsLeavesSomeRanksWithoutWork) {
  TempDir tmp;
  const std::string small = tmp.file("small"), ref = tmp.file("ref"), out = tmp.file("out");
  ASSERT_EQ(run_cli("generate --out " + small + " --scenes 6 --seed 5 --scenes-per-shard 3 --quiet").exit_code, 0);
  ASSERT_EQ(run_cli(sweep_flags(small, ref)).exit_code, 0);
  const auto r = run_command(mpirun(4) + kCli + " " + sweep_flags(small, out));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  expect_same_outputs(ref, out, "4 ranks, 2 shards");
  const auto run = nlohmann::json::parse(testing::read_file(out + "/run.json"));
  int idle = 0;
  for (const auto& p : run["mpi"]["plan"]) idle += p["shards"].empty();
  EXPECT_EQ(idle, 2);
}

// Predictions of another model in Waymo's format, scored on 1 to 4 ranks: the
// outputs, the --check listing and the refusal are one process's, though each
// rank checks only its own shards.
TEST_F(Mpi, ScoreWritesAndChecksAsOneProcessOnOneToFourRanks) {
  TempDir tmp;
  auto write = [](const std::string& path, const std::string& bytes) { std::ofstream(path, std::ios::binary) << bytes; };
  const std::string orig = tmp.file("orig.bin"), late = tmp.file("late.bin"), part = tmp.file("part.bin"), bad = tmp.file("bad.bin");
  write(orig, testing::encode_submission(testing::shifted_truth(data(), 0.4f, 16)));
  write(late, testing::encode_submission(testing::shifted_truth(data(), 1.3f, 80)));
  // Missing predictions in scenarios of different shards (--allow-missing scores the rest) ...
  auto subs = testing::shifted_truth(data(), 0.7f, 16);
  ASSERT_GE(subs.size(), 20u);
  subs[3].objects.pop_back();
  subs.erase(subs.begin() + 17);
  subs.erase(subs.begin() + 8);
  write(part, testing::encode_submission(subs));
  // ... and problems --check lists: an object not to predict, and a scenario not in the data.
  subs[11].objects.push_back(subs[11].objects.front());
  subs[11].objects.back().object_id = 4242;
  subs.push_back(subs[0]);
  subs.back().scenario_id = "nowhere";
  write(bad, testing::encode_submission(subs));
  const std::string base = "score --no-plots --quiet --batch 8 --data " + data() + " --model theirs";
  const std::string both = base + " --predictions original=" + orig + ",late_detection=" + late + " --out ";
  const std::string missing = base + " --allow-missing --predictions original=" + part + ",late_detection=" + late + " --out ";
  const std::string check = base + " --check --predictions original=" + bad + ",late_detection=" + late;
  for (const std::string& one : {both + tmp.file("ref"), missing + tmp.file("ref_missing")}) {
    const auto r = run_cli(one);
    ASSERT_EQ(r.exit_code, 0) << one << ": " << r.err;
  }
  const auto checked = run_cli(check);
  ASSERT_EQ(checked.exit_code, 1) << checked.err;
  EXPECT_NE(checked.out.find("object 4242: not in tracks_to_predict"), std::string::npos) << checked.out;
  EXPECT_NE(checked.out.find("scenario nowhere: not in the data"), std::string::npos) << checked.out;
  for (int k = 2; k <= 4; ++k) {
    const std::string ks = std::to_string(k) + " ranks";
    const std::string out = tmp.file("run" + std::to_string(k)), out_missing = tmp.file("missing" + std::to_string(k));
    auto r = run_command(mpirun(k) + kCli + " " + both + out);
    ASSERT_EQ(r.exit_code, 0) << ks << ": " << r.err;
    expect_same_outputs(tmp.file("ref"), out, ks);
    const auto run = nlohmann::json::parse(testing::read_file(out + "/run.json"));
    ASSERT_TRUE(run.contains("mpi")) << ks;
    EXPECT_EQ(run["mpi"]["ranks"], k);
    if (k != 3) continue;  // the rest on three ranks, whose shares are uneven (5 shards)
    r = run_command(mpirun(k) + kCli + " " + missing + out_missing);
    ASSERT_EQ(r.exit_code, 0) << ks << ": " << r.err;
    expect_same_outputs(tmp.file("ref_missing"), out_missing, ks + ", --allow-missing");
    r = run_command(mpirun(k) + kCli + " " + check);
    EXPECT_EQ(r.exit_code, 1) << ks << ": " << r.err;
    EXPECT_EQ(r.out, checked.out) << ks << ": --check lists other problems, or in another order";
    // Without --check the first problem is one line, said once, and nothing is written.
    const std::string refused = tmp.file("refused" + std::to_string(k));
    r = run_command(mpirun(k) + kCli + " " + base + " --predictions original=" + bad + " --out " + refused);
    EXPECT_EQ(r.exit_code, 1) << ks;
    const auto lines = own_lines(r.err);
    ASSERT_EQ(lines.size(), 1u) << ks << ": " << r.err;
    EXPECT_EQ(lines[0].find("trajrobust score: error: " + bad + ": scenario "), 0u) << lines[0];
    EXPECT_FALSE(fs::exists(refused + "/summary.json")) << ks;
  }
}

// Export's files and manifest on 1 to 4 ranks: the bytes of one process, each
// shard's files written by one rank into rank 0's folder.
TEST_F(Mpi, ExportWritesOneProcesssFilesOnOneToFourRanks) {
  TempDir tmp;
  const std::string flags = "export --quiet --data " + data() + " --perturbations original,noisy_heading,position_noise --seed 5 --out ";
  const std::string ref = tmp.file("ref");
  ASSERT_EQ(run_cli(flags + ref).exit_code, 0);
  // Every file of a folder, by its path inside it.
  auto files = [](const std::string& root) {
    std::map<std::string, std::string> out;
    for (const auto& e : fs::recursive_directory_iterator(root))
      if (e.is_regular_file() && e.path().filename() != "run.json")
        out[fs::relative(e.path(), root).string()] = testing::read_file(e.path().string());
    return out;
  };
  const auto expected = files(ref);
  ASSERT_EQ(expected.size(), 1u + 3 * 5) << "a manifest and a file per perturbation and shard";
  for (int k = 2; k <= 4; ++k) {
    const std::string out = tmp.file("run" + std::to_string(k));
    const auto r = run_command(mpirun(k) + kCli + " " + flags + out);
    ASSERT_EQ(r.exit_code, 0) << k << " ranks: " << r.err;
    const auto got = files(out);
    EXPECT_EQ(got.size(), expected.size()) << k << " ranks";
    for (const auto& [name, bytes] : expected) {
      const auto it = got.find(name);
      ASSERT_NE(it, got.end()) << k << " ranks: no " << name;
      EXPECT_TRUE(it->second == bytes) << k << " ranks: " << name << " differs from one process's";
    }
  }
}

// Two "hosts" on one machine (docs/distributed.md says what this proves and
// what it does not): each a network namespace with its own hostname, /tmp and
// /dev/shm, joined to the other by a veth pair on addresses no other network
// has. mpirun on host A starts host B's rank through an rsh agent that enters
// B, so the ranks meet over TCP across the veth interface. Only the source and
// build folders are shared, as a cluster shares its file system; the data and
// outputs are in the build folder.
// The shard files of a dataset folder, name -> bytes.
std::map<std::string, std::string> shard_bytes(const std::string& dir) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() == ".trs") out[e.path().filename().string()] = testing::read_file(e.path().string());
  return out;
}

// TFRecord files imported by one process and by 2 to 4 ranks give the same
// shards, the same summary and the same list of skipped records, though each
// rank frames only some of the files and decodes only some of the shards: a
// bad record in one rank's share moves every later shard's boundary.
TEST_F(Mpi, ImportWomdWritesOneProcesssShardsOnTwoToFourRanks) {
  TempDir tmp;
  uint64_t next = 0;
  auto good = [&] { return womd::encode_scenario(synth::generate_scene(77, next++)); };
  auto write = [&](const std::string& name, const std::vector<std::vector<uint8_t>>& records, std::size_t keep = SIZE_MAX) {
    std::vector<uint8_t> bytes;
    for (const auto& r : records) womd::append_tfrecord(bytes, r);
    bytes.resize(std::min(keep, bytes.size()));
    const std::string dir = tmp.file(name.substr(0, name.find('/')));
    fs::create_directories(dir);
    std::ofstream(tmp.file(name), std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    return bytes;
  };
  // Clean files of uneven sizes, one of them empty.
  write("clean/a.tfrecord", {good(), good(), good(), good(), good()});
  write("clean/b.tfrecord", {});
  write("clean/c.tfrecord", {good(), good()});
  write("clean/d.tfrecord", {good(), good(), good(), good(), good(), good(), good()});
  // Bad records of every kind, in files different ranks frame.
  std::vector<uint8_t> junk(300);
  for (std::size_t i = 0; i < junk.size(); ++i) junk[i] = static_cast<uint8_t>(i * 37 + 11);
  write("bad/a.tfrecord", {good(), good(), good()});
  write("bad/b.tfrecord", {good(), junk, good(), good()});  // record 1 does not decode
  {
    const std::vector<std::vector<uint8_t>> recs = {good(), good(), good(), good(), good()};
    std::vector<uint8_t> bytes = write("bad/c.tfrecord", recs);  // record 2's payload CRC fails: records 2-4 go
    const std::size_t at = 16 + recs[0].size() + 16 + recs[1].size() + 12 + 40;
    bytes[at] ^= 0x5A;
    std::ofstream(tmp.file("bad/c.tfrecord"), std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  }
  write("bad/d.tfrecord", {good(), good(), good(), good()}, SIZE_MAX);
  {
    std::vector<uint8_t> bytes = write("bad/e.tfrecord", {good(), good(), good()});
    bytes.resize(bytes.size() + 5, 0x33);  // a header cut short after record 2
    std::ofstream(tmp.file("bad/e.tfrecord"), std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  }
  write("bad/f.tfrecord", {good(), junk, good(), good(), good(), good()});  // record 1 again

  struct Case {
    std::string inputs, flags;
    std::vector<int> ranks;
  };
  // The bad files on 2 to 4 ranks; the clean ones on 3; more ranks than files or shards.
  for (const Case& c : {Case{tmp.file("bad"), "--scenes-per-shard 3 --skip-bad", {2, 3, 4}}, Case{tmp.file("clean"), "--scenes-per-shard 3", {3}},
                        Case{tmp.file("clean/c.tfrecord"), "--scenes-per-shard 1", {4}}}) {
    const std::string one = tmp.file("one");
    fs::remove_all(one);
    const auto ref = run_cli("import-womd " + c.inputs + " " + c.flags + " --out " + one);
    ASSERT_EQ(ref.exit_code, 0) << ref.err;
    const auto expected = shard_bytes(one);
    ASSERT_FALSE(expected.empty());
    for (const int k : c.ranks) {
      const std::string out = tmp.file("k" + std::to_string(k));
      fs::remove_all(out);
      const auto r = run_command(mpirun(k) + kCli + " import-womd " + c.inputs + " " + c.flags + " --out " + out);
      ASSERT_EQ(r.exit_code, 0) << c.flags << ", " << k << " ranks: " << r.err;
      const std::string what = c.inputs + " " + c.flags + ", " + std::to_string(k) + " ranks";
      EXPECT_TRUE(shard_bytes(out) == expected) << what << ": the shards differ from one process's";
      std::string summary = ref.out;
      summary.replace(summary.find(" in " + one), 4 + one.size(), " in " + out);
      EXPECT_EQ(r.out, summary) << what;
      EXPECT_EQ(lines_starting(r.err, "skipped: "), lines_starting(ref.err, "skipped: ")) << what;
      const auto run = nlohmann::json::parse(testing::read_file(out + "/run.json"));
      const auto run_one = nlohmann::json::parse(testing::read_file(one + "/run.json"));
      for (const char* key : {"input_files", "records", "skipped", "scenes", "shards"}) EXPECT_EQ(run[key], run_one[key]) << what << ": " << key;
      ASSERT_TRUE(run.contains("mpi")) << what;
      // The bad records move later shards' boundaries: a second round writes them again.
      EXPECT_EQ(run["mpi"]["rounds"], c.flags.find("skip-bad") != std::string::npos ? 2 : 1) << what;
    }
  }
  // The bad files list every kind of bad record; without --skip-bad the first
  // (in record order) ends the job as it ends one process, and nothing is written.
  const auto ref = run_cli("import-womd " + tmp.file("bad") + " --scenes-per-shard 3 --out " + tmp.file("none"));
  ASSERT_EQ(ref.exit_code, 1);
  EXPECT_NE(ref.err.find("b.tfrecord: record 1: not a valid Scenario"), std::string::npos) << ref.err;
  for (const int k : {3}) {
    const auto r = run_command(mpirun(k) + kCli + " import-womd " + tmp.file("bad") + " --scenes-per-shard 3 --out " + tmp.file("none"));
    EXPECT_EQ(r.exit_code, 1) << r.err;
    const auto lines = own_lines(r.err);
    ASSERT_EQ(lines.size(), 1u) << r.err;
    EXPECT_EQ(lines[0] + "\n", ref.err) << k << " ranks";
    EXPECT_FALSE(fs::exists(tmp.file("none")));
  }
  // Ranks given different files are refused before any work.
  const std::string mpmd = "mpirun --oversubscribe" + std::string(::geteuid() == 0 ? " --allow-run-as-root" : "") +
                           " --mca btl_vader_single_copy_mechanism none -n 1 " + kCli + " import-womd " + tmp.file("clean") +
                           " --out " + tmp.file("none") + " : -n 1 " + kCli + " import-womd " + tmp.file("bad") + " --out " + tmp.file("none");
  const auto r = run_command(mpmd);
  EXPECT_EQ(r.exit_code, 1) << r.err;
  const auto lines = own_lines(r.err);
  ASSERT_EQ(lines.size(), 1u) << r.err;
  EXPECT_NE(lines[0].find("rank 1 of 2 was started with a different input than rank 0"), std::string::npos) << lines[0];
  EXPECT_FALSE(fs::exists(tmp.file("none")));
}

// tools/slurm/*.sbatch under a stand-in srun that hands the command to
// mpirun: the scripts' variables and command lines, not Slurm itself.
TEST_F(Mpi, SlurmScriptsRunWithAStandInSrun) {
  TempDir tmp;
  const std::string bin = tmp.file("bin");
  fs::create_directories(bin);
  {
    std::ofstream srun(bin + "/srun");
    srun << "#!/bin/sh\n# srun --mpi=pmix --cpu-bind=none CMD...: mpirun with the allocation's task count\n"
         << "while [ \"${1#--}\" != \"$1\" ]; do shift; done\n"
         << "exec " << mpirun(2).substr(0, mpirun(2).size() - 2) << "\"$SLURM_NTASKS\" \"$@\"\n";
  }
  fs::permissions(bin + "/srun", fs::perms::owner_all);
  fs::create_symlink(kCli, bin + "/trajrobust");
  const std::string env = "PATH=" + bin + ":$PATH SLURM_JOB_ID=7 SLURM_NTASKS=2 SLURM_CPUS_PER_TASK=1 ";
  const std::string scripts = std::string(TRAJROBUST_SOURCE_DIR) + "/tools/slurm/";
  auto r = run_command(env + "DATA=" + data() + " OUT=" + tmp.file("sweep") + " MODELS=cv,lstm bash " + scripts + "sweep.sbatch");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto run = nlohmann::json::parse(testing::read_file(tmp.file("sweep") + "/run.json"));
  EXPECT_EQ(run["mpi"]["ranks"], 2);
  EXPECT_TRUE(fs::exists(tmp.file("sweep") + "/summary.json"));
  // An import of an export of the data: one process's shards.
  r = run_cli("export --quiet --data " + data() + " --perturbations original --out " + tmp.file("womd"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string in = tmp.file("womd") + "/original";
  r = run_cli("import-womd " + in + " --out " + tmp.file("one") + " --scenes-per-shard 4 --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = run_command(env + "IN=" + in + " OUT=" + tmp.file("import") + " SCENES_PER_SHARD=4 bash " + scripts + "import.sbatch");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(shard_bytes(tmp.file("import")) == shard_bytes(tmp.file("one")));
  EXPECT_EQ(nlohmann::json::parse(testing::read_file(tmp.file("import") + "/run.json"))["mpi"]["ranks"], 2);
}

// reproduce under MPI: the evaluations run on every rank, training on rank 0
// while the others wait. A one-process study's folder, its evaluations and one
// retraining removed, is finished on 3 ranks: the same tables and evaluations.
TEST_F(Mpi, ReproduceRunsItsEvaluationsOnEveryRankAndTrainsOnRankZero) {
  TempDir tmp;
  const std::string study = tmp.file("study");
  for (auto [split, scenes, seed] : {std::tuple{"train", 12, 31}, {"val", 4, 32}, {"test", 5, 33}}) {
    const auto r = run_cli("generate --quiet --out " + study + "/" + split + " --scenes " + std::to_string(scenes) +
                           " --seed " + std::to_string(seed) + " --scenes-per-shard 2");
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  const std::string flags = "reproduce --quiet --no-plots --scale small --weights " + std::string(TRAJROBUST_SOURCE_DIR) +
                            "/models --data " + study + " --out ";
  const std::string one = tmp.file("one"), many = tmp.file("many");
  auto r = run_cli(flags + one);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  fs::copy(one, many, fs::copy_options::recursive);
  fs::remove_all(many + "/eval");
  int evaluations = 0;
  std::vector<fs::path> stamps;
  for (const auto& e : fs::directory_iterator(many + "/steps")) {
    const std::string name = e.path().filename().string();
    if (name.rfind("eval.", 0) != 0 && name != "train.noisy_heading.lstm.json") continue;
    evaluations += name[0] == 'e';
    stamps.push_back(e.path());
  }
  for (const auto& p : stamps) fs::remove(p);
  ASSERT_GE(evaluations, 5);
  fs::remove(many + "/table1.csv");
  r = run_command(mpirun(3) + kCli + " " + flags + many);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // The evaluations, the retraining and its quantisation (its weights came out
  // the same, so the rest is up to date), the tables and the report.
  EXPECT_NE(r.out.find("reproduce: " + std::to_string(evaluations + 4) + " steps run"), std::string::npos) << r.out;
  for (const char* f : {"table1.csv", "table2.csv", "by_type.csv", "cross_perturbation.csv", "ratio_sweep.csv", "density_stats.csv",
                        "densities.csv", "severity_heading_offset.csv", "example.json", "models/noisy_heading/lstm.int8.safetensors"})
    EXPECT_TRUE(testing::read_file(one + "/" + f) == testing::read_file(many + "/" + f)) << f;
  for (const auto& e : fs::directory_iterator(one + "/eval")) {
    const std::string name = e.path().filename().string();
    for (const char* f : {"per_trajectory.csv", "histograms.csv", "table.md"})
      EXPECT_TRUE(testing::read_file(e.path().string() + "/" + f) == testing::read_file(many + "/eval/" + name + "/" + f)) << name << "/" << f;
    // summary.json names the weights folder, which is under each run's own folder.
    std::string b = testing::read_file(many + "/eval/" + name + "/summary.json");
    for (std::size_t at; (at = b.find(many)) != std::string::npos;) b.replace(at, many.size(), one);
    EXPECT_EQ(testing::read_file(e.path().string() + "/summary.json"), b) << name;
    const auto run = nlohmann::json::parse(testing::read_file(many + "/eval/" + name + "/run.json"));
    ASSERT_TRUE(run.contains("mpi")) << name;
    EXPECT_EQ(run["mpi"]["ranks"], 3);
    for (const auto& p : run["mpi"]["plan"]) EXPECT_EQ(p["shards"].size(), 1u) << name << ": three test shards on three ranks";
  }
}

class NetnsHosts {
 public:
  NetnsHosts() : tag_("trh" + std::to_string(::getpid() % 100000)) {}
  ~NetnsHosts() {
    for (const char* h : {"a", "b"}) run("ip netns del " + tag_ + h);
    run("rm -rf /run/" + tag_);  // the empty mount points host.sh made
  }
  // "" when the hosts are up, else why they cannot be made here.
  std::string start(const std::string& shared) {
    if (::geteuid() != 0) return "network namespaces need root";
    if (std::system("command -v ip >/dev/null 2>&1 && command -v unshare >/dev/null 2>&1") != 0)
      return "ip (iproute2) or unshare (util-linux) is not installed";
    const std::string a = tag_ + "a", b = tag_ + "b";
    for (const std::string& ns : {a, b}) run("ip netns del " + ns);  // a killed run's, under a reused pid
    run("rm -rf /run/" + tag_);
    if (!run("ip netns add " + a) || !run("ip netns add " + b)) return "cannot create network namespaces (ip netns add)";
    if (!run("ip link add " + a + "0 type veth peer name " + b + "0") || !run("ip link set " + a + "0 netns " + a) ||
        !run("ip link set " + b + "0 netns " + b))
      return "cannot create a veth pair between the namespaces";
    for (const auto& [ns, addr] : {std::pair{a, std::string(kAddrA)}, std::pair{b, std::string(kAddrB)}})
      if (!run("ip netns exec " + ns + " ip addr add " + addr + "/30 dev " + ns + "0") || !run("ip netns exec " + ns + " ip link set lo up") ||
          !run("ip netns exec " + ns + " ip link set " + ns + "0 up"))
        return "cannot bring up the namespaces' interfaces";
    // host.sh NS NAME CMD...: CMD as if on host NAME; SHARED is bound back over the private /tmp.
    host_ = shared + "/host.sh";
    std::ofstream(host_) << "#!/bin/sh\nns=$1 name=$2; shift 2\n"
                            "exec ip netns exec \"$ns\" unshare -m -u sh -c '\n"
                            "  set -e\n"
                            "  i=0\n"
                            "  for d in " << roots_ << "; do mkdir -p /run/" << tag_ << "/$i; mount --rbind \"$d\" /run/" << tag_ << "/$i; i=$((i+1)); done\n"
                            "  mount -t tmpfs tmpfs /tmp\n"
                            "  mount -t tmpfs tmpfs /dev/shm\n"
                            "  i=0\n"
                            "  for d in " << roots_ << "; do mkdir -p \"$d\"; mount --move /run/" << tag_ << "/$i \"$d\"; i=$((i+1)); done\n"
                            "  hostname \"$1\"; shift\n"
                            "  exec sh -c \"$*\"' sh \"$name\" \"$@\"\n";
    agent_ = shared + "/agent.sh";  // Open MPI's plm_rsh_agent: "agent HOST CMD..."
    std::ofstream(agent_) << "#!/bin/sh\nhost=$1; shift\ncase $host in\n  " << kAddrA << ") exec " << host_ << " " << a
                          << " hosta \"$@\";;\n  " << kAddrB << ") exec " << host_ << " " << b << " hostb \"$@\";;\nesac\n"
                          << "echo \"agent.sh: no host $host\" >&2; exit 1\n";
    fs::permissions(host_, fs::perms::owner_all);
    fs::permissions(agent_, fs::perms::owner_all);
    std::ofstream(shared + "/hosts") << kAddrA << " slots=1\n" << kAddrB << " slots=1\n";
    hostfile_ = shared + "/hosts";
    if (!run(on_b("test \"$(hostname)\" = hostb"))) return "cannot enter a namespace with its own mounts and hostname (unshare -m -u)";
    return "";
  }
  void share(const std::string& root) { roots_ += " " + root; }
  std::string on_a(const std::string& cmd) const { return host_ + " " + tag_ + "a hosta '" + cmd + "'"; }
  std::string on_b(const std::string& cmd) const { return host_ + " " + tag_ + "b hostb '" + cmd + "'"; }
  // mpirun on host A, one rank per host, MPI's traffic on the veth pair only.
  std::string mpirun() const {
    return on_a("mpirun --allow-run-as-root --hostfile " + hostfile_ + " -n 2 --map-by node --mca plm_rsh_agent " + agent_ +
                " --mca btl tcp,self --mca btl_tcp_if_include 10.213.0.0/30 --mca oob_tcp_if_include 10.213.0.0/30 ");
  }
  // Bytes host B has sent on its side of the pair.
  uint64_t b_tx_bytes() const {
    const auto r = run_command("ip netns exec " + tag_ + "b cat /sys/class/net/" + tag_ + "b0/statistics/tx_bytes");
    return r.exit_code == 0 ? std::stoull(r.out) : 0;
  }

 private:
  static bool run(const std::string& cmd) { return std::system((cmd + " >/dev/null 2>&1").c_str()) == 0; }
  static constexpr const char* kAddrA = "10.213.0.1";
  static constexpr const char* kAddrB = "10.213.0.2";
  std::string tag_, roots_, host_, agent_, hostfile_;
};

TEST_F(Mpi, TwoHostsInNetworkNamespacesShareNoTmpAndGiveTheSameBytes) {
  const fs::path build = fs::path(kCli).parent_path().parent_path();
  const std::string shared = (build / ("mpi-hosts-" + std::to_string(::getpid()))).string();
  fs::remove_all(shared);
  fs::create_directories(shared);
  struct Cleanup {
    std::string dir;
    ~Cleanup() { fs::remove_all(dir); }
  } cleanup{shared};
  NetnsHosts hosts;
  hosts.share(TRAJROBUST_SOURCE_DIR);
  if (build.string().rfind(std::string(TRAJROBUST_SOURCE_DIR) + "/", 0) != 0) hosts.share(build.string());
  if (const std::string why = hosts.start(shared); !why.empty()) GTEST_SKIP() << "two hosts in network namespaces: " << why;

  // Host B sees neither this process's /tmp nor host A's.
  TempDir here;
  std::ofstream(here.file("marker")) << "x";
  EXPECT_EQ(run_command(hosts.on_b("test ! -e " + here.file("marker"))).exit_code, 0) << "host B shares this machine's /tmp";
  ASSERT_EQ(run_command(hosts.on_a("touch /tmp/on-a")).exit_code, 0);
  EXPECT_EQ(run_command(hosts.on_b("test ! -e /tmp/on-a")).exit_code, 0);

  const std::string data = shared + "/data", ref = shared + "/ref", out = shared + "/run";
  ASSERT_EQ(run_cli("generate --out " + data + " --scenes 21 --seed 12 --scenes-per-shard 5 --quiet").exit_code, 0);
  const std::string flags = "sweep --data " + data + " --models cv,multipath --perturbations original,missing_road,noisy_heading "
                            "--seed 3 --batch 16 --no-plots --quiet --threads 1 --out ";
  ASSERT_EQ(run_cli(flags + ref).exit_code, 0);
  const uint64_t before = hosts.b_tx_bytes();
  const auto r = run_command(hosts.mpirun() + kCli + " " + flags + out);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  expect_same_outputs(ref, out, "two hosts");
  const auto run = nlohmann::json::parse(testing::read_file(out + "/run.json"));
  ASSERT_EQ(run["mpi"]["plan"].size(), 2u);
  EXPECT_EQ(run["mpi"]["plan"][0]["host"], "hosta");
  EXPECT_EQ(run["mpi"]["plan"][1]["host"], "hostb");
  const uint64_t sent = run["mpi"]["plan"][1]["bytes_sent"].get<uint64_t>();
  EXPECT_GT(sent, 1000u);
  EXPECT_GE(hosts.b_tx_bytes() - before, sent) << "host B's rank sent less over the veth pair than its partial reduction";
}

// A process of this job (its command line names `marker`) with the given rank.
pid_t find_rank(const std::string& marker, int rank) {
  for (const auto& e : fs::directory_iterator("/proc")) {
    const std::string pid = e.path().filename().string();
    if (pid.find_first_not_of("0123456789") != std::string::npos) continue;
    std::string cmd = testing::read_file("/proc/" + pid + "/cmdline");
    if (cmd.rfind(kCli, 0) != 0 || cmd.find(marker) == std::string::npos) continue;
    const std::string env = testing::read_file("/proc/" + pid + "/environ");
    if (env.find(std::string("OMPI_COMM_WORLD_RANK=") + std::to_string(rank) + '\0') != std::string::npos)
      return static_cast<pid_t>(std::stol(pid));
  }
  return 0;
}

TEST_F(Mpi, AKilledRankEndsTheJobAndTheRerunGivesTheSameBytes) {
  TempDir tmp;
  const std::string out = tmp.file("run"), err = tmp.file("err");
  const std::string cmd = mpirun(3) + kCli + " " + sweep_flags(data(), out) + " 2>" + err + " >/dev/null";
  const pid_t job = ::fork();
  ASSERT_GE(job, 0);
  if (job == 0) {
    ::execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  pid_t victim = 0;
  for (int i = 0; i < 600 && victim == 0; ++i) {  // up to a minute for the ranks to start
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    victim = find_rank(out, 1);
  }
  ASSERT_NE(victim, 0) << "rank 1 never started";
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ::kill(victim, SIGKILL);
  int status = 0;
  ::waitpid(job, &status, 0);
  const std::string text = testing::read_file(err);
  EXPECT_FALSE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "the job went on without rank 1: " << text;
  // mpirun names the rank and the signal.
  EXPECT_NE(text.find("rank 1"), std::string::npos) << text;
  EXPECT_NE(text.find("signal 9"), std::string::npos) << text;
  EXPECT_FALSE(fs::exists(out)) << "a killed job left an output folder";
  const auto r = run_command(mpirun(3) + kCli + " " + sweep_flags(data(), out));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  expect_same_outputs(reference(), out, "the rerun after a kill");
}

TEST_F(Mpi, ABadShardOnOneRankIsOneLineNamingTheRankAndTheShardInASweepOrAnExport) {
  TempDir tmp;
  const std::string bad = tmp.file("bad"), out = tmp.file("run");
  fs::copy(data(), bad, fs::copy_options::recursive);
  // One byte of the last shard's last column: its checksum no longer matches,
  // which only the full check of its rank's share finds.
  std::vector<std::string> shards;
  for (const auto& e : fs::directory_iterator(bad))
    if (e.path().extension() == ".trs") shards.push_back(e.path().string());
  std::sort(shards.begin(), shards.end());
  ASSERT_EQ(shards.size(), 5u);
  {
    std::fstream f(shards.back(), std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(-100, std::ios::end);
    char c = 0;
    f.read(&c, 1);
    c ^= 0x10;
    f.seekp(-100, std::ios::end);
    f.write(&c, 1);
  }
  for (const std::string& command : {sweep_flags(bad, out), "export --quiet --data " + bad + " --out " + out}) {
    const auto r = run_command(mpirun(3) + kCli + " " + command);
    EXPECT_NE(r.exit_code, 0) << command;
    const auto lines = own_lines(r.err);
    ASSERT_EQ(lines.size(), 1u) << command << ": " << r.err;
    EXPECT_NE(lines[0].find("error: rank "), std::string::npos) << lines[0];
    EXPECT_NE(lines[0].find(" of 3: "), std::string::npos) << lines[0];
    EXPECT_NE(lines[0].find(shards.back()), std::string::npos) << lines[0];
    EXPECT_FALSE(fs::exists(out)) << command;
  }
  // One process refuses the shard too, by name.
  const auto one = run_cli("export --quiet --data " + bad + " --out " + out);
  EXPECT_EQ(one.exit_code, 1);
  EXPECT_EQ(testing::count_lines(one.err), 1) << one.err;
  EXPECT_NE(one.err.find(shards.back()), std::string::npos) << one.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(Mpi, RanksOnDifferentInputsAreRefusedBeforeAnyWork) {
  TempDir tmp;
  const std::string other = tmp.file("other"), out = tmp.file("run");
  ASSERT_EQ(run_cli("generate --out " + other + " --scenes 21 --seed 13 --scenes-per-shard 5 --quiet").exit_code, 0);
  // Another build: the same program with one byte more.
  const std::string exe = tmp.file("trajrobust");
  fs::copy_file(kCli, exe);
  std::ofstream(exe, std::ios::app | std::ios::binary) << '\0';
  fs::permissions(exe, fs::perms::owner_all);
  // Weights that differ: the multipath model in fp32 beside int8 is another file.
  struct Case {
    std::string second, expected;
  };
  const std::string flags = sweep_flags(data(), out);
  const std::vector<Case> cases = {
      {kCli + " " + sweep_flags(other, out), "rank 1 of 2 was started with a different dataset than rank 0"},
      {exe + " " + flags, "rank 1 of 2 was started with a different build than rank 0"},
      {kCli + " " + flags + " --precision fp32", "rank 1 of 2 was started with a different weights than rank 0"},
      {kCli + " " + flags + " --bin-width 0.1", "rank 1 of 2 was started with a different command than rank 0"},
  };
  for (const auto& c : cases) {
    const std::string mpmd = "mpirun --oversubscribe" + std::string(::geteuid() == 0 ? " --allow-run-as-root" : "") +
                             " --mca btl_vader_single_copy_mechanism none -n 1 " + kCli + " " + flags + " : -n 1 " +
                             c.second;
    const auto r = run_command(mpmd);
    EXPECT_NE(r.exit_code, 0) << c.expected;
    const auto lines = own_lines(r.err);
    ASSERT_EQ(lines.size(), 1u) << c.expected << ": " << r.err;
    EXPECT_NE(lines[0].find(c.expected), std::string::npos) << lines[0];
    EXPECT_FALSE(fs::exists(out)) << c.expected;
  }
}

TEST_F(Mpi, ErrorsEveryRankMeetsAreReportedOnce) {
  TempDir tmp;
  const std::string out = tmp.file("run");
  auto r = run_command(mpirun(3) + kCli + " sweep --data " + data() + " --batch 48 --out " + out);
  EXPECT_EQ(r.exit_code, 2);
  auto lines = own_lines(r.err);
  ASSERT_EQ(lines.size(), 1u) << r.err;
  EXPECT_EQ(lines[0], "trajrobust sweep: rank 0 of 3: --batch: 48 is not a power of two");
  r = run_command(mpirun(3) + kCli + " score --data " + data() + " --model m --predictions original=x --batch 3 --out " + out);
  EXPECT_EQ(r.exit_code, 2);
  lines = own_lines(r.err);
  ASSERT_EQ(lines.size(), 1u) << r.err;
  EXPECT_EQ(lines[0], "trajrobust score: rank 0 of 3: --batch: 3 is not a power of two");
  // A command that runs in one process only.
  r = run_command(mpirun(2) + kCli + " generate --out " + tmp.file("gen") + " --scenes 2 --quiet");
  EXPECT_EQ(r.exit_code, 2);
  lines = own_lines(r.err);
  ASSERT_EQ(lines.size(), 1u) << r.err;
  EXPECT_NE(lines[0].find("trajrobust generate: runs in one process, not on the 2 ranks of an MPI job"), std::string::npos)
      << lines[0];
  EXPECT_FALSE(fs::exists(tmp.file("gen")));
}

}  // namespace
}  // namespace trajrobust
