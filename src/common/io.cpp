#include "trajrobust/io.h"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include "trajrobust/checksum.h"
#include "trajrobust/error.h"
#include "trajrobust/process.h"

namespace trajrobust {

namespace {

namespace fs = std::filesystem;

// PREFIX + PID, where PID is a process that no longer runs (one killed mid-write).
bool dead_pid_suffix(const std::string& entry, const std::string& prefix) {
  if (entry.rfind(prefix, 0) != 0) return false;
  const std::string pid = entry.substr(prefix.size());
  if (pid.empty() || pid.size() > 9 || pid.find_first_not_of("0123456789") != std::string::npos) return false;
  const long p = std::strtol(pid.c_str(), nullptr, 10);
  return p != ::getpid() && ::kill(static_cast<pid_t>(p), 0) != 0 && errno == ESRCH;
}

// An OutputDir's siblings while it is written and replaced: ".NAME.partial-PID"
// holds the run being written, ".NAME.old-PID" the previous run being moved out.
// The one place these names are spelled.
const char* const kPartialTag = ".partial-";
const char* const kOldTag = ".old-";
std::string sibling_prefix(const std::string& name, const char* tag) { return "." + name + tag; }
std::string own_sibling(const std::string& name, const char* tag) {
  return sibling_prefix(name, tag) + std::to_string(::getpid());
}

// A sibling left by a killed run.
bool stale_sibling(const std::string& entry, const std::string& name) {
  return dead_pid_suffix(entry, sibling_prefix(name, kPartialTag)) || dead_pid_suffix(entry, sibling_prefix(name, kOldTag));
}

// PATH.tmp.PID files of killed writers. An OutputDir's partial folder of this
// process was made empty by it and holds none: it is not listed for every file.
void remove_stale_temporaries(const std::string& path) {
  const fs::path p(path);
  const fs::path parent = p.has_parent_path() ? p.parent_path() : fs::path(".");
  const std::string folder = parent.filename().string(), own = kPartialTag + std::to_string(::getpid());
  if (folder.size() > own.size() + 1 && folder[0] == '.' && folder.compare(folder.size() - own.size(), own.size(), own) == 0)
    return;
  const std::string prefix = p.filename().string() + ".tmp.";
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(parent, ec))
    if (dead_pid_suffix(e.path().filename().string(), prefix)) {
      std::error_code ec2;
      fs::remove(e.path(), ec2);
    }
}

std::string new_run_id() {
  std::random_device rd;
  char id[24];
  std::snprintf(id, sizeof id, "%08x%08x", rd(), rd());
  return id;
}

}  // namespace

AtomicFile::AtomicFile(std::string path) : path_(std::move(path)), tmp_(path_ + ".tmp." + std::to_string(::getpid())) {
  remove_stale_temporaries(path_);
  f_ = std::fopen(tmp_.c_str(), "wb");
  if (!f_) fail(path_, std::string("cannot create its temporary file: ") + std::strerror(errno));
}

AtomicFile::~AtomicFile() {
  if (!f_) return;
  std::fclose(f_);
  std::remove(tmp_.c_str());
}

void AtomicFile::write(const void* data, std::size_t size) {
  if (!f_) fail(path_, "written after commit");
  if (size > 0 && std::fwrite(data, 1, size, f_) != size) fail(path_, std::string("write failed: ") + std::strerror(errno));
  bytes_ += size;
}

void AtomicFile::commit() {
  if (!f_) fail(path_, "committed twice");
  bool ok = std::fflush(f_) == 0;
  int err = ok ? 0 : errno;
  if (std::fclose(f_) != 0 && ok) {
    ok = false;
    err = errno;
  }
  f_ = nullptr;
  if (!ok) {
    std::remove(tmp_.c_str());
    fail(path_, std::string("write failed: ") + std::strerror(err));
  }
  std::error_code ec;
  std::filesystem::rename(tmp_, path_, ec);
  if (ec) {
    std::remove(tmp_.c_str());
    fail(path_, "cannot rename temporary file: " + ec.message());
  }
}

OutputDir::OutputDir(std::string out, std::string command, Owned owned)
    : out_(std::move(out)), command_(std::move(command)), run_id_(new_run_id()) {
  while (out_.size() > 1 && out_.back() == '/') out_.pop_back();
  const fs::path p(out_);
  const std::string name = p.filename().string();
  if (name.empty() || name == "." || name == "..") fail(out_, "not a folder name to write a run into");
  std::error_code ec;
  const auto st = fs::status(p, ec);
  if (fs::exists(st)) {
    if (!fs::is_directory(st)) fail(out_, "exists and is not a folder");
    for (const auto& e : fs::directory_iterator(p, ec)) {
      const std::string n = e.path().filename().string();
      std::error_code ec2;
      if (n != "run.json" && n.find(".tmp.") == std::string::npos && !owned(n, e.is_directory(ec2)))
        fail(out_, "holds " + n + ", which a " + command_ + " run does not write; give an empty or new folder " +
                       "(the whole folder is replaced when the run completes)");
    }
    if (ec) fail(out_, "cannot list folder: " + ec.message());
  }
  const fs::path parent = p.has_parent_path() ? p.parent_path() : fs::path(".");
  fs::create_directories(parent, ec);
  if (ec) fail(parent.string(), "cannot create folder: " + ec.message());
  for (const auto& e : fs::directory_iterator(parent, ec))
    if (stale_sibling(e.path().filename().string(), name)) {
      std::error_code ec2;
      fs::remove_all(e.path(), ec2);
    }
  partial_ = (parent / own_sibling(name, kPartialTag)).string();
  fs::remove_all(partial_, ec);
  if (!fs::create_directory(partial_, ec) || ec)
    fail(partial_, "cannot create the run's folder: " + (ec ? ec.message() : std::string("exists")));
}

OutputDir::~OutputDir() {
  if (committed_ || partial_.empty()) return;
  std::error_code ec;
  fs::remove_all(partial_, ec);
}

void OutputDir::carry(const std::string& rel) {
  const fs::path from = fs::path(out_) / rel;
  std::error_code ec;
  if (!fs::exists(from, ec)) return;
  const fs::path to = fs::path(partial_) / rel;
  fs::create_directories(to.parent_path(), ec);
  const auto link_or_copy = [](const fs::path& src, const fs::path& dst) {
    std::error_code e;
    fs::create_hard_link(src, dst, e);
    if (e) fs::copy_file(src, dst, fs::copy_options::overwrite_existing, e);
    if (e) fail(dst.string(), "cannot carry over from the previous run: " + e.message());
  };
  if (!fs::is_directory(from, ec)) return link_or_copy(from, to);
  for (auto it = fs::recursive_directory_iterator(from, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    const fs::path dst = to / fs::relative(it->path(), from);
    std::error_code ec2;
    if (it->is_directory(ec2)) fs::create_directories(dst, ec2);
    else if (it->is_regular_file(ec2)) link_or_copy(it->path(), dst);
  }
  if (ec) fail(to.string(), "cannot carry over from the previous run: " + ec.message());
}

void OutputDir::commit(nlohmann::ordered_json run) {
  if (committed_) fail(out_, "committed twice");
  for (const auto& c : caches_) carry(c);
  std::vector<std::string> files;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(partial_, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    std::error_code ec2;
    const std::string rel = fs::relative(it->path(), partial_).generic_string();
    if (it->is_directory(ec2) && std::find(caches_.begin(), caches_.end(), rel) != caches_.end()) it.disable_recursion_pending();
    else if (it->is_regular_file(ec2)) files.push_back(rel);
  }
  if (ec) fail(partial_, "cannot list folder: " + ec.message());
  std::sort(files.begin(), files.end());
  run["run"] = run_id_;
  run["command"] = command_;
  nlohmann::ordered_json listed = nlohmann::ordered_json::object();
  for (const auto& f : files)
    if (f != "run.json") listed[f] = file_fingerprint(partial_ + "/" + f);
  run["files"] = listed;
  write_file_atomic(partial_ + "/run.json", run.dump(2) + "\n");
  // The swap: one renameat2(RENAME_EXCHANGE) where the file system has it, else
  // two renames with a moment of no OUT at all (never a mixed one).
  if (::rename(partial_.c_str(), out_.c_str()) != 0) {
    const int err = errno;
    if (err != ENOTEMPTY && err != EEXIST) fail(out_, std::string("cannot put the run's folder in place: ") + std::strerror(err));
    if (::renameat2(AT_FDCWD, partial_.c_str(), AT_FDCWD, out_.c_str(), RENAME_EXCHANGE) != 0) {
      const int err2 = errno;
      if (err2 != EINVAL && err2 != ENOSYS && err2 != ENOTSUP)
        fail(out_, std::string("cannot put the run's folder in place: ") + std::strerror(err2));
      const std::string old =
          (fs::path(partial_).parent_path() / own_sibling(fs::path(out_).filename().string(), kOldTag)).string();
      if (::rename(out_.c_str(), old.c_str()) != 0 || ::rename(partial_.c_str(), out_.c_str()) != 0)
        fail(out_, std::string("cannot put the run's folder in place: ") + std::strerror(errno));
      fs::remove_all(old, ec);
    } else {
      fs::remove_all(partial_, ec);  // now the previous run's folder
    }
  }
  committed_ = true;
}

bool is_run_output(const std::string& name, bool is_folder) {
  if (is_folder) return name == "external";
  for (const char* n : {"summary.json", "per_trajectory.csv", "histograms.csv", "table.md", kPlotLog, "error.log"})
    if (name == n) return true;
  return name.size() > 4 && name.compare(name.size() - 4, 4, ".png") == 0;
}

std::string file_fingerprint(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw Error(path + ": cannot open");
  std::vector<char> buf(1 << 20);
  uint32_t crc = 0;
  uint64_t bytes = 0;
  while (f) {
    f.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    const auto n = static_cast<std::size_t>(f.gcount());
    if (n == 0) break;
    crc = crc32(buf.data(), n, crc);
    bytes += n;
  }
  if (f.bad()) throw Error(path + ": read error");
  return std::to_string(bytes) + ":" + crc_hex(crc);
}

void write_file_atomic(const std::string& path, const void* data, std::size_t size) {
  AtomicFile f(path);
  f.write(data, size);
  f.commit();
}

void run_plot_script(const std::string& script, const std::string& run, const std::string& hint,
                     const std::vector<std::string>& extra_args, const std::string& shown_as) {
  const std::string shown = shown_as.empty() ? run : shown_as;
  const char* py = std::getenv("TRAJROBUST_PYTHON");
  const std::string python = py != nullptr && *py != '\0' ? py : "/usr/bin/python3";
  const std::string log = run + "/" + kPlotLog;
  std::remove(log.c_str());  // the log of this run only
  std::vector<std::string> argv = {python, script, run};
  argv.insert(argv.end(), extra_args.begin(), extra_args.end());
  const int status = run_logged(argv, {"MPLBACKEND=Agg"}, log);
  std::error_code ec;
  if (status == 0 && std::filesystem::file_size(log, ec) == 0) std::filesystem::remove(log, ec);  // nothing to read
  if (status != 0)
    throw Error(shown + ": the figures failed (" + python + " " + script + " exited " + std::to_string(status) +
                "; its output is in " + shown + "/" + kPlotLog + "); " + hint);
}

void commit_with_plots(OutputDir& dir, nlohmann::ordered_json run, const std::string& script) {
  std::string failed;
  if (!script.empty()) {
    try {
      run_plot_script(script, dir.path(), "the other outputs are written; install python3-matplotlib or pass --no-plots",
                      {}, dir.out());
    } catch (const Error& e) {
      failed = e.what();
    }
  }
  dir.commit(std::move(run));
  if (!failed.empty()) throw Error(failed);
}

}  // namespace trajrobust
