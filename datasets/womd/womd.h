// The Waymo Open Motion Dataset importer: TFRecord files of `Scenario`
// protobufs (WOMD v1.1 and later) into the project's Scene, decoded straight
// from the wire format with the public field numbers of scenario.proto and
// map.proto (no TensorFlow, no generated code).
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "trajrobust/cluster.h"
#include "trajrobust/error.h"
#include "trajrobust/scene.h"

namespace trajrobust::womd {

// A bad record: names the file and the record's index in it.
struct RecordError : Error {
  RecordError(const std::string& file, uint64_t record, const std::string& what)
      : Error(file + ": record " + std::to_string(record) + ": " + what), file(file), record(record) {}
  std::string file;
  uint64_t record;
};

// One record's bytes -> Scene, a Scenario or a tf.Example, detected.
Scene decode_record(const uint8_t* data, std::size_t size);
// One Scenario record's bytes -> Scene. Throws pb::DecodeError or Error
// (not a Scenario, arrays of disagreeing length, not 91 steps, ...).
Scene decode_scenario(const uint8_t* data, std::size_t size);

// Scene -> one Scenario record: decode_scenario's inverse (what the Scene does
// not hold, such as lane connectivity and objects_of_interest, is not written).
// The options break the record the way bad files are broken, for tests.
struct ScenarioEncodeOptions {
  bool unknown_fields = false;   // add fields this schema does not have (a reader must skip them)
  int drop_state_of_track = -1;  // this track gets kSteps - 1 states
  int extra_states_of_track = -1;  // this track gets `extra_states` more than kSteps
  int extra_states = 0;
};
std::vector<uint8_t> encode_scenario(const Scene& scene, const ScenarioEncodeOptions& options = {});

// Scene -> one tf.Example record in WOMD's fixed-size layout with
// `roadgraph_samples` map samples (kRoadgraphSamplesV10 or V12):
// example_to_scene's inverse (datasets/womd/example_encode.cpp says what is
// kept when the scene has more agents, map points or signals than slots).
inline constexpr int kRoadgraphSamplesV10 = 20000, kRoadgraphSamplesV12 = 30000;
std::vector<uint8_t> encode_example(const Scene& scene, int roadgraph_samples);

// A tf.Example's named lists (example.proto / feature.proto).
struct ExampleFeatures {
  struct List {
    std::vector<float> floats;
    std::vector<int64_t> ints;
    std::vector<std::string> bytes;
  };
  std::map<std::string, List> lists;
};
ExampleFeatures decode_example_features(const uint8_t* data, std::size_t size);
// Whether a record is a tf.Example (it decodes as one and has WOMD's keys); fills `out`.
bool is_example(const uint8_t* data, std::size_t size, ExampleFeatures& out);
// A v1.0 tf.Example -> Scene: agent slots with any valid step become tracks,
// consecutive roadgraph samples with one id become one map feature, traffic
// light slots become one signal per lane. Throws Error naming a missing key
// or arrays that disagree in length.
Scene example_to_scene(const ExampleFeatures& ex);

struct ImportOptions {
  std::string out;                  // dataset folder (shard-NNNNN.trs)
  uint32_t scenes_per_shard = 100;
  bool skip_bad = false;            // skip (and list) bad records instead of stopping
  std::string producer;
  std::function<void(uint64_t records, uint64_t bytes)> progress;
  // Under MPI (docs/distributed.md), the start-up agreement (agree_on_inputs
  // over input_digest and the rest), called on every rank once rank 0 holds
  // the output folder. Given, the import runs on the job's ranks.
  std::function<void()> agree;
};

struct ImportResult {
  uint64_t files = 0, records = 0, scenes = 0, shards = 0, bytes = 0;
  std::vector<std::string> skipped;  // "FILE: record N: problem"
};

// Streams every record of `files` (in order) into shards of `out`, decoding
// in parallel on the current TBB arena (a bounded number of records in
// flight). A framing error ends that file (with --skip-bad: listed, and the
// next file goes on). The shards hold the records in file order whatever the
// thread count. On an error, the scenes before the bad record are written
// (whole shards, temp file and rename) and the error is thrown.
//
// On the ranks of an MPI job (options.agree given) the ranks frame the files
// (each a contiguous run of them) into one index of records, then decode and
// write the shards by a plan balanced by bytes; the shards are one process's
// whatever the number of ranks, and rank 0 writes run.json (with "mpi") last.
ImportResult import_scenarios(const std::vector<std::string>& files, const ImportOptions& options);

// The input files' names and sizes, in order: what every rank of a
// distributed import must see alike.
InputDigest input_digest(const std::vector<std::string>& files);

}  // namespace trajrobust::womd
