// `trajrobust export`: a dataset's scenes, perturbed in the world frame
// (perturb_scene, the sweep's draws for the same seed), written as Waymo Open
// Motion Dataset records that another model's own pipeline reads. One folder
// per perturbation label, one TFRecord file per input shard, and a
// manifest.json naming the source, the perturbations, the seed and every file
// with its SHA-256. docs/external-models.md says what each perturbation
// changes in the records.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "trajrobust/perturbation.h"

namespace trajrobust {

// scenario: scenario.proto's Scenario; tf_example: WOMD's fixed-size tf.Example layout.
enum class ExportFormat { kScenario, kTfExample };
ExportFormat parse_export_format(std::string_view text, std::string_view what);
// The roadgraph samples of a tf.Example version ("1.0" or "1.2"); an Error naming `what` otherwise.
int roadgraph_samples_of_version(std::string_view version, std::string_view what);
std::string_view export_format_name(ExportFormat f);

struct ExportOptions {
  std::string data;                         // as the user gave it (the manifest records it)
  std::vector<std::string> shards;          // list_shards(data)
  std::vector<Perturbation> perturbations;  // one folder each, named by the canonical label
  std::vector<std::string> folders;         // or these names (relative to out), one per perturbation
  std::string out;
  ExportFormat format = ExportFormat::kScenario;
  std::string tf_example_version = "1.0";   // 1.0: 20,000 roadgraph samples; 1.2: 30,000
  uint64_t seed = 0;
  std::function<void(uint64_t files_done, uint64_t files)> progress;  // called from worker threads, serialised
  // out is an OutputDir (replaced whole, with run.json) unless false: the external
  // models' step folders, which their own stamps guard, write in place.
  bool whole_folder = true;
  // Under MPI (docs/distributed.md): called on every rank once rank 0 has made
  // the output folder and before any work; agrees on the inputs and returns
  // the indices into `shards` this rank exports. Rank 0 then writes the
  // manifest of every rank's files. Unset: one process exports every shard.
  std::function<std::vector<std::size_t>()> share;
};

struct ExportResult {
  uint64_t scenes = 0, records = 0, files = 0, bytes = 0;  // records and bytes over every perturbation
};

// Writes every (perturbation, shard) file on the current TBB arena, then the
// manifest, into a folder that replaces `out` whole when complete (OutputDir).
// The bytes are the same whatever the thread count. Throws Error naming the
// shard or file; `out` then stays as it was.
ExportResult export_dataset(const ExportOptions& options);

// Where a perturbation's file for input shard `index` of `count` goes, relative
// to the output folder (`folder`: the perturbation's folder, by default its label).
std::string export_file_name(const std::string& folder, ExportFormat format, std::size_t index, std::size_t count);
inline std::string export_file_name(const Perturbation& p, ExportFormat format, std::size_t index, std::size_t count) {
  return export_file_name(p.label, format, index, count);
}
inline constexpr const char* kExportManifest = "manifest.json";

}  // namespace trajrobust
