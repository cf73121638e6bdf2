// The fault tier (ctest -L faults, make -f Makefile.ci test-faults; docs/reliability.md):
// every command that writes outputs is SIGKILLed at seeded moments, and its output
// must then be the previous complete set, the new complete set or nothing; a rerun
// must give the bytes of an uninterrupted run. Then full disks, read-only outputs,
// a dataset changed under a running sweep, and bit flips in every format read.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "datasets/womd/tfrecord.h"
#include "datasets/womd/womd.h"
#include "tests/sumo_fixture.h"
#include "tests/test_util.h"
#include "trajrobust/error.h"
#include "trajrobust/io.h"
#include "trajrobust/safetensors.h"
#include "trajrobust/shard.h"

namespace trajrobust {
namespace {

namespace fs = std::filesystem;
using testing::read_file;
using testing::run_cli;
using testing::TempDir;

// What a folder holds: every file's SIZE:CRC32 by its path inside it. run.json
// files are left out (their timings differ from run to run; their file lists are
// checked against this), and so are the caches run.json leaves out (external/).
// For a file: one entry, "".
using Files = std::map<std::string, std::string>;
Files holding(const fs::path& p) {
  Files out;
  if (fs::is_regular_file(p)) {
    out[""] = file_fingerprint(p.string());
    return out;
  }
  for (auto it = fs::recursive_directory_iterator(p); it != fs::recursive_directory_iterator(); ++it) {
    const std::string rel = fs::relative(it->path(), p).generic_string();
    if (it->is_directory() && it->path().filename() == "external") it.disable_recursion_pending();
    else if (it->is_regular_file() && it->path().filename() != "run.json") out[rel] = file_fingerprint(it->path().string());
  }
  return out;
}

// The seed of every kill moment: TRAJROBUST_FAULT_SEED, or the tier's own.
uint64_t fault_seed() {
  const char* s = std::getenv("TRAJROBUST_FAULT_SEED");
  return s != nullptr && *s != '\0' ? std::strtoull(s, nullptr, 10) : 20261216;
}
constexpr int kKills = 20;

pid_t start(const std::string& args, const std::string& log) {
  std::vector<std::string> words = {TRAJROBUST_CLI_PATH};
  std::istringstream in(args);
  for (std::string w; in >> w;) words.push_back(w);
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int null = ::open("/dev/null", O_RDONLY);
    const int out = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(null, 0);
    ::dup2(out, 1);
    ::dup2(out, 2);
    std::vector<char*> argv;
    for (auto& w : words) argv.push_back(w.data());
    argv.push_back(nullptr);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  return pid;
}

int wait_exit(pid_t pid) {
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
}

void sleep_seconds(double s) {
  timespec t{static_cast<time_t>(s), static_cast<long>((s - static_cast<double>(static_cast<time_t>(s))) * 1e9)};
  while (::nanosleep(&t, &t) != 0) {
  }
}

// Runs to the end; the wall time in seconds.
double run_through(const std::string& args, const std::string& log) {
  const auto t0 = std::chrono::steady_clock::now();
  const int code = wait_exit(start(args, log));
  EXPECT_EQ(code, 0) << args << "\n" << read_file(log);
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Hidden siblings of `out` that a run left behind (partial folders, temp files).
std::vector<std::string> leftovers(const fs::path& out) {
  std::vector<std::string> found;
  const std::string name = out.filename().string();
  for (const auto& e : fs::directory_iterator(out.parent_path())) {
    const std::string n = e.path().filename().string();
    if (n.rfind("." + name + ".", 0) == 0 || n.rfind(name + ".tmp.", 0) == 0) found.push_back(n);
  }
  return found;
}

// A folder's run.json lists exactly the files it holds.
::testing::AssertionResult lists_its_files(const fs::path& out) {
  const auto run = nlohmann::json::parse(read_file((out / "run.json").string()), nullptr, false);
  if (run.is_discarded() || !run.contains("files") || !run.contains("run"))
    return ::testing::AssertionFailure() << out << ": no readable run.json";
  Files listed;
  for (const auto& [k, v] : run["files"].items()) listed[k] = v.get<std::string>();
  if (listed != holding(out)) return ::testing::AssertionFailure() << out << ": run.json does not list what the folder holds";
  return ::testing::AssertionSuccess();
}

// One command that writes outputs, killed at kKills seeded moments.
struct KillCase {
  std::string name;
  std::string previous, next;  // the arguments of two different runs into OUT (the word OUT is replaced)
  bool file = false;           // OUT is one file (quantize), not a folder
};

std::string with_out(std::string args, const std::string& out) {
  const auto at = args.find("OUT");
  return args.replace(at, 3, out);
}

void kill_test(const KillCase& c, TempDir& dir) {
  const fs::path out = dir.file("out-" + c.name);
  const std::string log = dir.file(c.name + ".log");
  // The two complete references, made uninterrupted.
  const std::string prev_ref = dir.file("prev-" + c.name), next_ref = dir.file("next-" + c.name);
  run_through(with_out(c.previous, prev_ref), log);
  const double seconds = run_through(with_out(c.next, next_ref), log);
  const Files prev = holding(prev_ref), next = holding(next_ref);
  ASSERT_NE(prev, next) << c.name << ": the two runs must differ for a mix to show";
  if (!c.file) {
    ASSERT_TRUE(lists_its_files(prev_ref));
    ASSERT_TRUE(lists_its_files(next_ref));
  }

  std::mt19937_64 rng(fault_seed() ^ std::hash<std::string>{}(c.name));
  std::uniform_real_distribution<double> moment(0.0, 1.2 * seconds);
  std::map<std::string, int> outcomes;
  std::string moments;
  for (int k = 0; k < kKills; ++k) {
    // Half the kills start from the previous complete outputs, half from none.
    fs::remove_all(out);
    if (k % 2 == 0) fs::copy(prev_ref, out, fs::copy_options::recursive);
    const double at = moment(rng);
    char t[32];
    std::snprintf(t, sizeof t, "%s%.3f", k ? ", " : "", at);
    moments += t;
    const pid_t pid = start(with_out(c.next, out.string()), log);
    sleep_seconds(at);
    ::kill(pid, SIGKILL);
    const int code = wait_exit(pid);
    const std::string where = c.name + ": kill " + std::to_string(k) + " at " + t + " s";
    if (!fs::exists(out)) {
      ++outcomes["none"];
      continue;
    }
    if (!c.file) {
      EXPECT_TRUE(lists_its_files(out)) << where;
    }
    const Files now = holding(out);
    if (now == prev) ++outcomes["previous"];
    else if (now == next) ++outcomes[code == 0 ? "new (finished first)" : "new"];
    else ADD_FAILURE() << where << ": the output is neither the previous run's, the new run's nor absent";
  }
  std::string summary;
  for (const auto& [k, v] : outcomes) summary += " " + k + " " + std::to_string(v);
  std::cout << c.name << ": " << kKills << " SIGKILLs (seed " << fault_seed() << ", run " << seconds
            << " s) at " << moments << " s:" << summary << "\n";
  // The rerun after the last kill gives the uninterrupted run's bytes and leaves nothing behind.
  run_through(with_out(c.next, out.string()), log);
  EXPECT_EQ(holding(out), next) << c.name;
  EXPECT_EQ(leftovers(out), std::vector<std::string>{}) << c.name;
}

class Faults : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir;
    auto r = run_cli("generate --quiet --out " + data() + " --scenes 120 --seed 41 --scenes-per-shard 12");
    ASSERT_EQ(r.exit_code, 0) << r.err;
    r = run_cli("export --quiet --data " + data() + " --perturbations original --out " + dir_->file("records"));
    ASSERT_EQ(r.exit_code, 0) << r.err;
    std::ofstream(dir_->file("n.net.xml")) << testing::kNet;
    std::ofstream(dir_->file("short.fcd.xml")) << testing::fcd(0.1, 200);
    std::ofstream(dir_->file("long.fcd.xml")) << testing::fcd(0.1, 6000);
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  static std::string data() { return dir_->file("data"); }
  static std::string records() { return dir_->file("records") + "/original"; }
  static TempDir* dir_;
};
TempDir* Faults::dir_ = nullptr;

TEST_F(Faults, KilledGenerateLeavesThePreviousDatasetOrNone) {
  kill_test({"generate", "generate --quiet --out OUT --scenes 40 --seed 5 --scenes-per-shard 10",
             "generate --quiet --out OUT --scenes 160 --seed 6 --scenes-per-shard 10"},
            *dir_);
}

TEST_F(Faults, KilledSweepLeavesThePreviousRunOrNone) {
  kill_test({"sweep", "sweep --quiet --data " + data() + " --models cv --perturbations original,missing_road --no-plots --out OUT",
             "sweep --quiet --data " + data() + " --models cv,lstm,multipath --perturbations original,noisy_heading --out OUT"},
            *dir_);
}

TEST_F(Faults, KilledImportWomdLeavesThePreviousDatasetOrNone) {
  kill_test({"import-womd", "import-womd --quiet --scenes-per-shard 5 --out OUT " + records() + "/scenario.tfrecord-00000-of-00010",
             "import-womd --quiet --scenes-per-shard 5 --out OUT " + records()},
            *dir_);
}

TEST_F(Faults, KilledImportSumoLeavesThePreviousDatasetOrNone) {
  const std::string net = " --net " + dir_->file("n.net.xml");
  kill_test({"import-sumo", "import-sumo --quiet --stride 1 --scenes-per-shard 10" + net + " --fcd " + dir_->file("short.fcd.xml") + " --out OUT",
             "import-sumo --quiet --stride 1 --scenes-per-shard 10" + net + " --fcd " + dir_->file("long.fcd.xml") + " --out OUT"},
            *dir_);
}

TEST_F(Faults, KilledQuantizeLeavesThePreviousWeightsOrNone) {
  const std::string q = "quantize --model multipath --weights " + std::string(TRAJROBUST_SOURCE_DIR) +
                        "/models/multipath.safetensors --data " + data() + " --out OUT";
  kill_test({"quantize", q + " --agents 64", q + " --agents 512", true}, *dir_);
}

TEST_F(Faults, KilledExportLeavesThePreviousExportOrNone) {
  kill_test({"export", "export --quiet --data " + data() + " --perturbations original --out OUT",
             "export --quiet --data " + data() + " --perturbations original,missing_road --format tf_example --out OUT"},
            *dir_);
}


// A study folder without what differs between two uninterrupted runs: the step
// stamps and run.json files (seconds), logs, and the report's "Time per step".
// The folder's own path, which summaries and stamps record, reads as "RUN".
Files study_files(const fs::path& run) {
  Files out = holding(run);
  for (auto it = out.begin(); it != out.end();)
    it = it->first.rfind("steps/", 0) == 0 || it->first.ends_with(".log") || it->first == "report.md" ? out.erase(it) : std::next(it);
  for (auto& [rel, fp] : out) {
    const bool weights = rel.ends_with(".safetensors");
    if (!rel.ends_with(".json") && !rel.ends_with(".md") && !rel.ends_with(".csv") && !weights) continue;
    std::string text;
    if (weights) {  // the tensors and the metadata (whose checksum covers the path too)
      const TensorFile f = read_safetensors((run / rel).string());
      for (const auto& [k, v] : f.metadata) text += k + "=" + v + ";";
      for (const auto& [k, t] : f.tensors) text += k + std::string(reinterpret_cast<const char*>(t.data.data()), t.data.size());
    } else {
      text = read_file((run / rel).string());
    }
    for (std::size_t at; (at = text.find(run.string())) != std::string::npos;) text.replace(at, run.string().size(), "RUN");
    fp = std::to_string(text.size()) + ":" + std::to_string(std::hash<std::string>{}(text));
  }
  std::string report = read_file((run / "report.md").string());
  report = report.substr(0, report.find("## Time per step"));
  for (std::size_t at; (at = report.find(run.string())) != std::string::npos;) report.replace(at, run.string().size(), "RUN");
  out["report.md (without Time per step)"] = std::to_string(report.size()) + ":" + std::to_string(std::hash<std::string>{}(report));
  return out;
}

// After a kill inside a study: every step stamp matches the outputs it names, and
// every evaluation folder is whole.
void expect_study_whole(const fs::path& run, const std::string& where) {
  if (fs::exists(run / "steps"))
    for (const auto& stamp : fs::directory_iterator(run / "steps")) {
      if (stamp.path().extension() != ".json") continue;
      const auto j = nlohmann::json::parse(read_file(stamp.path().string()), nullptr, false);
      ASSERT_FALSE(j.is_discarded()) << where << ": " << stamp.path();
      for (const auto& [rel, fp] : j["outputs"].items())
        EXPECT_EQ(file_fingerprint((run / rel).string()), fp.get<std::string>()) << where << ": " << stamp.path() << " names " << rel;
    }
  if (fs::exists(run / "eval"))
    for (const auto& e : fs::directory_iterator(run / "eval"))
      if (e.is_directory() && e.path().filename().string()[0] != '.') {
        EXPECT_TRUE(lists_its_files(e.path())) << where;
      }
}

TEST_F(Faults, KilledReproduceResumesToTheUninterruptedBytes) {
  const std::string study = dir_->file("study-data");
  for (auto [split, scenes, seed] : {std::tuple{"train", 12, 31}, {"val", 4, 32}, {"test", 5, 33}}) {
    const auto r = run_cli("generate --quiet --out " + study + "/" + split + " --scenes " + std::to_string(scenes) +
                           " --seed " + std::to_string(seed));
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  const std::string cmd = "reproduce --quiet --scale small --data " + study + " --out ";
  const std::string ref = dir_->file("study-ref"), out = dir_->file("study-out"), log = dir_->file("study.log");
  const double seconds = run_through(cmd + ref, log);
  // Kills spread over about one run's length, each rerun resuming where the last stopped.
  std::mt19937_64 rng(fault_seed() ^ 0x5eedULL);
  std::uniform_real_distribution<double> moment(0.0, seconds / 5);
  std::string moments;
  int steps_done = 0;
  for (int k = 0; k < kKills; ++k) {
    const double at = moment(rng);
    char t[32];
    std::snprintf(t, sizeof t, "%s%.3f", k ? ", " : "", at);
    moments += t;
    const pid_t pid = start(cmd + out, log);
    sleep_seconds(at);
    ::kill(pid, SIGKILL);
    wait_exit(pid);
    expect_study_whole(out, "reproduce: kill " + std::to_string(k) + " at " + t + " s");
  }
  if (fs::exists(fs::path(out) / "steps"))
    for (const auto& e : fs::directory_iterator(fs::path(out) / "steps")) steps_done += e.path().extension() == ".json";
  std::cout << "reproduce: " << kKills << " SIGKILLs (seed " << fault_seed() << ", run " << seconds << " s) at " << moments
            << " s; " << steps_done << " steps were done before the last rerun\n";
  run_through(cmd + out, log);
  const Files got = study_files(out), want = study_files(ref);
  for (const auto& [rel, fp] : want)
    EXPECT_EQ(got.count(rel) ? got.at(rel) : "(missing)", fp) << rel << " differs from the uninterrupted run's";
  EXPECT_EQ(got.size(), want.size());
}

// ---- Full disks and read-only outputs: a tmpfs the test mounts (root only) ----

class Tmpfs {
 public:
  Tmpfs(const std::string& path, uint64_t bytes) : path_(path) {
    fs::create_directories(path_);
    const std::string opts = "size=" + std::to_string(bytes);
    if (::mount("tmpfs", path_.c_str(), "tmpfs", 0, opts.c_str()) != 0) error_ = std::strerror(errno);
  }
  ~Tmpfs() {
    if (error_.empty()) ::umount2(path_.c_str(), MNT_DETACH);
  }
  bool mounted() const { return error_.empty(); }
  const std::string& error() const { return error_; }
  bool make_read_only() { return ::mount(nullptr, path_.c_str(), nullptr, MS_REMOUNT | MS_RDONLY, nullptr) == 0; }
  std::string file(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_, error_;
};

// Bytes a run's output takes on a tmpfs: its files, each rounded up to pages.
uint64_t pages_of(const fs::path& p) {
  uint64_t bytes = 0;
  const auto add = [&](const fs::path& f) { bytes += (fs::file_size(f) + 4095) / 4096 * 4096 + 4096; };
  if (fs::is_regular_file(p)) add(p);
  else
    for (const auto& e : fs::recursive_directory_iterator(p))
      if (e.is_regular_file()) add(e.path());
  return bytes;
}

// Anything a run left on the file system besides the previous outputs.
std::vector<std::string> temporaries(const fs::path& root) {
  std::vector<std::string> found;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    const std::string n = e.path().filename().string();
    if (n.find(".tmp") != std::string::npos || n.find(".partial-") != std::string::npos || n.find(".old-") != std::string::npos)
      found.push_back(fs::relative(e.path(), root).string());
  }
  return found;
}

int line_count(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

// The commands of the kill tests, as (name, previous, next, is one file).
std::vector<KillCase> disk_cases(const std::string& data, const std::string& records, const std::string& net,
                                 const std::string& fcd_short, const std::string& fcd_long) {
  const std::string q = "quantize --model multipath --weights " + std::string(TRAJROBUST_SOURCE_DIR) +
                        "/models/multipath.safetensors --data " + data + " --out OUT";
  return {
      {"generate", "generate --quiet --out OUT --scenes 20 --seed 5", "generate --quiet --out OUT --scenes 160 --seed 6"},
      {"sweep", "sweep --quiet --no-plots --data " + data + " --models cv --perturbations original --out OUT",
       "sweep --quiet --data " + data + " --models cv,lstm --perturbations original,noisy_heading,missing_road --out OUT"},
      {"import-womd", "import-womd --quiet --out OUT " + records + "/scenario.tfrecord-00000-of-00010",
       "import-womd --quiet --out OUT " + records},
      {"import-sumo", "import-sumo --quiet --stride 1 --net " + net + " --fcd " + fcd_short + " --out OUT",
       "import-sumo --quiet --stride 1 --net " + net + " --fcd " + fcd_long + " --out OUT"},
      {"quantize", q + " --agents 64", q + " --agents 512", true},
      {"export", "export --quiet --data " + data + " --perturbations original --out OUT",
       "export --quiet --data " + data + " --perturbations original,missing_road,noisy_heading --out OUT"},
  };
}

TEST_F(Faults, AFullDiskIsOneLineNamingTheFileAndLosesNothing) {
  for (const auto& c : disk_cases(data(), records(), dir_->file("n.net.xml"), dir_->file("short.fcd.xml"), dir_->file("long.fcd.xml"))) {
    // The sizes from runs on the ordinary disk: the previous outputs fit, the new ones do not.
    const std::string prev_ref = dir_->file("disk-prev-" + c.name), next_ref = dir_->file("disk-next-" + c.name);
    const std::string log = dir_->file("disk.log");
    run_through(with_out(c.previous, prev_ref), log);
    run_through(with_out(c.next, next_ref), log);
    const uint64_t size = pages_of(prev_ref) + pages_of(next_ref) / 2;
    Tmpfs disk(dir_->file("disk-" + c.name), size);
    if (!disk.mounted()) GTEST_SKIP() << "mounting a tmpfs needs root (CAP_SYS_ADMIN): " << disk.error();
    const std::string out = disk.file("out");
    run_through(with_out(c.previous, out), log);
    const Files before = holding(out);
    const auto r = run_cli(with_out(c.next, out));
    EXPECT_NE(r.exit_code, 0) << c.name << ": filled a " << size << "-byte disk and said nothing\n" << r.out;
    EXPECT_EQ(line_count(r.err), 1) << c.name << ":\n" << r.err;
    EXPECT_NE(r.err.find("No space left on device"), std::string::npos) << c.name << ": " << r.err;
    EXPECT_NE(r.err.find(disk.file("")), std::string::npos) << c.name << ": the error names no file: " << r.err;
    EXPECT_EQ(r.err.find(".partial-"), std::string::npos) << c.name << ": name the output, not the run's hidden folder: " << r.err;
    EXPECT_EQ(holding(out), before) << c.name << ": the previous outputs changed";
    EXPECT_EQ(temporaries(disk.file("")), std::vector<std::string>{}) << c.name;
    std::cout << c.name << " on a " << size << "-byte tmpfs: " << r.err;
  }
}

TEST_F(Faults, ReadOnlyOutputsAreOneLineAndStayAsTheyWere) {
  for (const auto& c : disk_cases(data(), records(), dir_->file("n.net.xml"), dir_->file("short.fcd.xml"), dir_->file("long.fcd.xml"))) {
    Tmpfs disk(dir_->file("ro-" + c.name), 64 << 20);
    if (!disk.mounted()) GTEST_SKIP() << "mounting a tmpfs needs root (CAP_SYS_ADMIN): " << disk.error();
    const std::string out = disk.file("out"), log = dir_->file("ro.log");
    run_through(with_out(c.previous, out), log);
    const Files before = holding(out);
    ASSERT_TRUE(disk.make_read_only()) << std::strerror(errno);
    const auto r = run_cli(with_out(c.next, out));
    EXPECT_NE(r.exit_code, 0) << c.name;
    EXPECT_EQ(line_count(r.err), 1) << c.name << ":\n" << r.err;
    EXPECT_NE(r.err.find("Read-only file system"), std::string::npos) << c.name << ": " << r.err;
    EXPECT_NE(r.err.find(disk.file("")), std::string::npos) << c.name << ": " << r.err;
    EXPECT_EQ(holding(out), before) << c.name;
  }
}

// ---- A dataset changed under a running sweep ----

TEST_F(Faults, AShardReplacedOrRewrittenDuringASweepIsNamed) {
  const std::string d = dir_->file("changing");
  const std::string log = dir_->file("changing.log");
  const std::string args = "sweep --quiet --no-plots --threads 1 --data " + d +
                           " --models cv,lstm,motioncnn,multipath --perturbations original,noisy_heading --out ";
  fs::copy(data(), d, fs::copy_options::recursive);
  // The change lands 40% into reading the data (after the start-up and the up-front
  // verification, which run.json's "seconds" leaves out), before shard 7 of 10 is read.
  const double wall = run_through(args + dir_->file("changing-ref"), log);
  const double seconds = nlohmann::json::parse(read_file(dir_->file("changing-ref") + "/run.json"))["seconds"].get<double>();
  const double change_at = (wall - seconds) + 0.4 * seconds;
  const std::string victim = d + "/shard-00007.trs";
  const auto original = testing::read_bytes(victim);
  // Replaced: another valid shard renamed over it (what a writer does).
  for (int variant = 0; variant < 2; ++variant) {
    const std::string out = dir_->file("changing-" + std::to_string(variant));
    const pid_t pid = start(args + out, log);
    sleep_seconds(change_at);
    if (variant == 0) {
      fs::copy_file(d + "/shard-00001.trs", victim + ".new", fs::copy_options::overwrite_existing);
      fs::rename(victim + ".new", victim);
    } else {
      // Rewritten in place, same size: bytes in the middle of the file change under the mapping.
      auto bytes = original;
      for (std::size_t i = bytes.size() / 2; i < bytes.size() / 2 + 64; ++i) bytes[i] = static_cast<char>(bytes[i] ^ 0x5a);
      std::fstream f(victim, std::ios::in | std::ios::out | std::ios::binary);
      f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    }
    const int code = wait_exit(pid);
    const std::string err = read_file(log);
    EXPECT_EQ(code, 1) << (variant ? "rewritten" : "replaced") << ": " << err;
    EXPECT_NE(err.find("shard-00007.trs"), std::string::npos) << err;
    EXPECT_EQ(line_count(err), 1) << err;
    EXPECT_FALSE(fs::exists(out)) << "outputs were written from changed data";
    testing::write_bytes(victim, original);
    std::cout << (variant ? "rewritten in place: " : "replaced: ") << err;
  }
}

// ---- Bit flips ----

// Flips one bit at each of 1,000 seeded positions of `bytes`; `load` must refuse the
// file with an Error (one line, naming it) or return what the unflipped file gives.
void flip_test(const std::string& what, const std::string& path, const std::vector<char>& bytes,
               const std::function<std::string(const std::string&)>& load) {
  const std::string want = load(path + ".orig");
  std::mt19937_64 rng(fault_seed() ^ std::hash<std::string>{}(what));
  std::uniform_int_distribution<std::size_t> at(0, bytes.size() - 1);
  std::uniform_int_distribution<int> bit(0, 7);
  int refused = 0, same = 0;
  for (int k = 0; k < 1000; ++k) {
    auto flipped = bytes;
    const std::size_t i = at(rng);
    const int b = bit(rng);
    flipped[i] = static_cast<char>(flipped[i] ^ (1 << b));
    testing::write_bytes(path, flipped);
    try {
      const std::string got = load(path);
      EXPECT_EQ(got, want) << what << ": byte " << i << " bit " << b << " loaded into something else";
      ++same;
    } catch (const Error& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find(path), std::string::npos) << what << ": byte " << i << ": " << m;
      EXPECT_EQ(m.find('\n'), std::string::npos) << m;
      ++refused;
    }
  }
  std::cout << what << " (" << bytes.size() << " bytes): 1000 bit flips, " << refused << " refused, " << same
            << " loaded the same (a byte no check covers changes nothing)\n";
}

TEST_F(Faults, ABitFlipAnywhereIsRefusedOrChangesNothing) {
  // A shard, fully verified as sweep and validate do; what it loads is its scenes' bytes.
  {
    const std::string src = data() + "/shard-00000.trs", path = dir_->file("flip.trs");
    fs::copy_file(src, path + ".orig", fs::copy_options::overwrite_existing);
    flip_test("shard", path, testing::read_bytes(src), [](const std::string& p) {
      const auto shard = Shard::open(p, Verify::kFull);
      std::vector<std::byte> all;
      for (uint32_t s = 0; s < shard->num_scenes(); ++s) {
        const Scene scene = shard->materialize(s);
        const auto enc = encode_shard(std::span(&scene, 1));
        all.insert(all.end(), enc.begin(), enc.end());
      }
      return std::string(reinterpret_cast<const char*>(all.data()), all.size());
    });
  }
  // A TFRecord file of Scenarios, decoded as import-womd does.
  {
    const std::string src = records() + "/scenario.tfrecord-00000-of-00010", path = dir_->file("flip.tfrecord");
    fs::copy_file(src, path + ".orig", fs::copy_options::overwrite_existing);
    flip_test("tfrecord", path, testing::read_bytes(src), [](const std::string& p) {
      womd::TfRecordReader reader(p);
      std::vector<uint8_t> payload;
      std::string out;
      try {
        while (reader.next(payload)) {
          const Scene scene = womd::decode_record(payload.data(), payload.size());
          const auto enc = encode_shard(std::span(&scene, 1));
          out.append(reinterpret_cast<const char*>(enc.data()), enc.size());
        }
      } catch (const std::exception& e) {
        throw Error(p + ": " + e.what());
      }
      return out;
    });
  }
  // The shipped fp32 and int8 weights, read as the models read them.
  for (const char* name : {"multipath.safetensors", "multipath.int8.safetensors"}) {
    const std::string src = std::string(TRAJROBUST_SOURCE_DIR) + "/models/" + name, path = dir_->file(std::string("flip-") + name);
    fs::copy_file(src, path + ".orig", fs::copy_options::overwrite_existing);
    flip_test(name, path, testing::read_bytes(src), [](const std::string& p) {
      const TensorFile f = read_safetensors(p);
      std::string out;
      for (const auto& [k, v] : f.metadata) out += k + "=" + v + ";";
      for (const auto& [k, t] : f.tensors) out += k + t.dtype + std::string(reinterpret_cast<const char*>(t.data.data()), t.data.size());
      return out;
    });
  }
}

}  // namespace
}  // namespace trajrobust
