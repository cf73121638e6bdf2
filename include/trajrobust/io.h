// Writing result files so that a reader never sees a half-written one.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace trajrobust {

// A file written in pieces that appears under its name only when complete:
// the bytes go to a temporary file beside `path` (PATH.tmp.PID), which
// commit() renames over `path`. Destroyed uncommitted (an error on the way),
// it removes the temporary file and leaves `path` as it was. Errors name `path`.
class AtomicFile {
 public:
  explicit AtomicFile(std::string path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  void write(const void* data, std::size_t size);
  void commit();
  const std::string& path() const { return path_; }
  uint64_t bytes() const { return bytes_; }

 private:
  std::string path_, tmp_;
  std::FILE* f_ = nullptr;
  uint64_t bytes_ = 0;
};

// A folder of outputs that appears complete or not at all (docs/reliability.md).
// A run writes into a hidden sibling, PARENT/.NAME.partial-PID (path()); commit()
// adds NAME/run.json, which says which run made the folder and holds every file's
// SIZE:CRC32, then puts the new folder in OUT's place in one rename (Linux's
// RENAME_EXCHANGE) and removes the previous one. Killed at any moment, OUT holds the
// previous complete folder or none; destroyed uncommitted (an error), the partial
// folder goes and OUT stays as it was. Partial folders of killed runs are removed
// by the next run into the same OUT.
//
// Because OUT is replaced as a whole, an existing OUT must hold only what a run of
// this kind writes: `owned(name, is_folder)` says so for each entry, anything else
// refuses the run with a one-line error (so --out $HOME never deletes anything).
class OutputDir {
 public:
  using Owned = std::function<bool(const std::string& name, bool is_folder)>;
  OutputDir(std::string out, std::string command, Owned owned);
  ~OutputDir();
  OutputDir(const OutputDir&) = delete;
  OutputDir& operator=(const OutputDir&) = delete;

  const std::string& path() const { return partial_; }  // write here
  std::string file(const std::string& rel) const { return partial_ + "/" + rel; }
  const std::string& out() const { return out_; }
  const std::string& run_id() const { return run_id_; }
  // OUT/rel is a cache the run updates in place, under its own stamps (the
  // external models' exports): commit() hard-links (or copies) it into the new
  // folder and leaves it out of run.json's files.
  void cache(const std::string& rel) { caches_.push_back(rel); }
  // Writes run.json: `run`, then "run" (this run's id), "command" and "files".
  void commit(nlohmann::ordered_json run = nlohmann::ordered_json::object());

 private:
  void carry(const std::string& rel);
  std::string out_, partial_, command_, run_id_;
  std::vector<std::string> caches_;
  bool committed_ = false;
};

// The entries a run folder of sweep or score holds (summary.json, ..., density_delta.png, external/).
bool is_run_output(const std::string& name, bool is_folder);

// "SIZE:CRC32" (8 hex digits) of a file's bytes; throws Error naming the file.
std::string file_fingerprint(const std::string& path);

// Writes `content` to a temporary file beside `path`, then renames it over `path`.
void write_file_atomic(const std::string& path, const void* data, std::size_t size);
inline void write_file_atomic(const std::string& path, const std::string& content) {
  write_file_atomic(path, content.data(), content.size());
}

// Runs `python3 SCRIPT RUN` (matplotlib on the Agg backend, no shell) for a run
// folder's figures: /usr/bin/python3, or $TRAJROBUST_PYTHON. Its output goes to
// RUN/plots.log (kept when not empty); when it fails, the Error names the run
// folder and that log.
inline constexpr const char* kPlotLog = "plots.log";
// `shown_as` is the folder the messages name (the run's final place, when `run`
// is an OutputDir's partial folder).
void run_plot_script(const std::string& script, const std::string& run, const std::string& hint,
                     const std::vector<std::string>& extra_args = {}, const std::string& shown_as = "");

// Runs `script` (none when empty) on the run's folder, then commits it. A failed
// figure is an Error after the commit: the other outputs are complete without it.
void commit_with_plots(OutputDir& dir, nlohmann::ordered_json run, const std::string& script);

}  // namespace trajrobust
