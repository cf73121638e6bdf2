// Resumable steps of `trajrobust reproduce`: each step records what it was made
// from (its recipe, with the fingerprints of its input files) and what it made
// (the fingerprints of its outputs) in RUN/steps/<name>.json. A rerun skips a
// step whose stamp has the same recipe and whose outputs are unchanged.
#pragma once

#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace trajrobust::study {

// "<bytes>:<crc32 hex>" of a file's contents; throws Error naming the file.
std::string fingerprint(const std::string& path);

struct StepRecord {
  std::string name;
  double seconds = 0;  // how long the step took when it ran
  bool skipped = false;
};

class Steps {
 public:
  Steps(std::string run_dir, std::function<void(const std::string&)> log);
  // Fingerprints of shard files, memoised (the data is read once per run).
  nlohmann::ordered_json files(const std::vector<std::string>& paths);
  // Runs `work` unless the stamp matches; `outputs` are paths relative to the
  // run folder that `work` must create. Returns true when the work ran.
  bool run(const std::string& name, const nlohmann::ordered_json& recipe, const std::vector<std::string>& outputs,
           const std::function<void()>& work);
  const std::vector<StepRecord>& records() const { return records_; }
  const std::string& dir() const { return run_dir_; }

 private:
  std::string run_dir_;
  std::function<void(const std::string&)> log_;
  std::map<std::string, std::string> memo_;
  std::vector<StepRecord> records_;
};

}  // namespace trajrobust::study
