// The robustness sweep: stream shards as batches, run every model on every
// perturbation of each batch, reduce per-trajectory metrics.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "trajrobust/perturbation.h"
#include "trajrobust/predictor.h"
#include "trajrobust/io.h"
#include "trajrobust/reducer.h"

namespace trajrobust {

// A model outside trajrobust (`--models ext:NAME --external NAME=CMD`): a
// command that reads exported WOMD records and writes Waymo-format predictions
// (src/external/, docs/external-models.md).
struct ExternalModel {
  std::string name;
  std::string command;  // a template with {in} and {out}, split into words without a shell
};

struct SweepConfig {
  std::vector<std::string> shards;
  std::vector<std::string> data_labels;  // what the user named (folders or files), for summary.json
  std::vector<std::string> models;
  ModelOptions model_options;  // weights folder, engine or torch backend
  std::vector<Perturbation> perturbations;  // "original" is added first if missing
  uint64_t seed = 0;
  int batch_size = kDefaultBatchSize;
  MetricCompat compat = MetricCompat::kStandard;
  ReducerOptions reducer;
  // Called from one thread with (targets done, total) as batches finish.
  std::function<void(uint64_t, uint64_t)> progress;
  // External models, scored after the built-in ones and joined to their rows.
  std::vector<ExternalModel> external;
  std::string external_format = "scenario";  // what their commands read: scenario or tf_example
  double external_timeout_seconds = 0;       // per command run; 0: none
  // One rank's share of a distributed sweep (docs/distributed.md): no shards,
  // or none with a track to predict, is an empty reduction, not an error.
  bool share_of_job = false;
  // A model's results on a perturbed input that changes nothing it reads
  // (Predictor::uses() against Perturbation::touches(), for targets whose last
  // observed step the perturbation leaves alone) are the original input's,
  // copied rather than recomputed. False recomputes every pair: the tests
  // check the copies against it.
  bool reuse_unaffected = true;
};

// Runs on the threads TBB may use (tbb::global_control limits them). The result
// does not depend on the number of threads.
Reducer run_sweep(const SweepConfig& config);

// The configuration that determines a sweep's results (summary.json's "config").
std::string describe_sweep(const SweepConfig& config, const Reducer& reducer);
// Writes summary.json, per_trajectory.csv, histograms.csv and table.md into the
// run's folder (OutputDir::path(), which commit() then puts in place with run.json);
// returns the rendered outputs but per_trajectory.csv, which goes straight to its file.
RunOutputs write_sweep_outputs(const SweepConfig& config, const Reducer& reducer, const OutputDir& out);
// The same files for any reducer (`trajrobust score`): `config_json` becomes summary.json's "config".
RunOutputs write_run_outputs(const Reducer& reducer, const std::string& config_json, const OutputDir& out);
// run.json's fields besides the files: threads, ISA, timing (none of which changes a result).
nlohmann::ordered_json run_record(const Reducer& reducer, double seconds);
// A sweep's whole output folder: write_sweep_outputs, then commit with run_record
// (and run.json's "mpi", describe_job's, when the sweep ran on an MPI job's ranks).
RunOutputs write_sweep_folder(const SweepConfig& config, const Reducer& reducer, double seconds, OutputDir& out,
                              nlohmann::ordered_json mpi = nullptr);

// Runs `check(i)` for every shard index in parallel; it returns an error text
// or "" (an Error it throws becomes its text and `thrown_note`). The error of the
// first bad shard in list order is thrown, whatever finished first, with `note` after it.
void check_each_shard(std::size_t n, const char* thrown_note, const char* note,
                      const std::function<std::string(std::size_t)>& check);
// Fully verifies every shard (checksums and values) and counts its tracks to
// predict; `fingerprints`, when given, gets each shard's shard_fingerprint.
uint64_t verify_and_count_targets(const std::vector<std::string>& shards, std::vector<uint32_t>* fingerprints = nullptr);
// After a run: every shard still holds, byte for byte, what it held when verified
// (full verification again, against `fingerprints`); an Error names the first that does not.
void check_unchanged(const std::vector<std::string>& shards, const std::vector<uint32_t>& fingerprints);

}  // namespace trajrobust
