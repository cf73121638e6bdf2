// The steps a command shares when it runs on the ranks of an MPI job
// (docs/distributed.md): count the shards, agree on the inputs, split the
// shards by a plan every rank computes alike, reduce each share, and merge
// the partial reductions on rank 0, which alone writes the outputs.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "trajrobust/cluster.h"
#include "trajrobust/predictor.h"
#include "trajrobust/reducer.h"

namespace trajrobust {

// Every shard's targets and the dataset's digest, from the shards' structure
// (their directories and stored checksums; the full check is each rank's, on
// its own share).
struct ShardCensus {
  std::vector<std::string> shards;
  std::vector<uint64_t> targets, scenes;
  uint64_t total_targets = 0;
  InputDigest digest;
};
ShardCensus census_shards(const std::vector<std::string>& shards);

// The weights files the learned models among `models` load (none for cv).
InputDigest weights_digest(const std::vector<std::string>& models, const ModelOptions& options);
// The command line after the command's name.
InputDigest command_digest(int argc, char** argv);

// This job's share of the shards: plan_shards over the census.
struct ShardShare {
  std::vector<std::vector<std::size_t>> plan;  // [rank] -> shard indices
  std::vector<std::string> mine;               // this rank's shards, in list order
  std::vector<std::string> hosts;              // [rank] -> its host's name
};
// On every rank together (it exchanges the host names). The plan balances
// `weights` (one per shard; the census's targets unless given: an export
// balances scenes).
ShardShare share_shards(const ShardCensus& census);
ShardShare share_shards(const ShardCensus& census, const std::vector<uint64_t>& weights);

// What rank 0 learnt merging: for run.json.
struct MergeRecord {
  double wait_seconds = 0;   // rank 0's time from its own reduction's end to the last partial's arrival
  double merge_seconds = 0;  // then rank 0's time decoding and merging them
  std::vector<double> rank_seconds;         // each rank's own reduction
  std::vector<uint64_t> rank_bytes;         // each rank's partial reduction, as sent
};

// Every rank's reduction merged on rank 0 (rank order; the result does not
// depend on it). Elsewhere the result is `mine` unchanged and `record` empty.
Reducer merge_at_root(Reducer mine, double seconds, MergeRecord* record);

// run.json's "mpi": ranks, hosts, the plan (shard file names and targets per
// rank) and the merge record.
nlohmann::ordered_json describe_job(const ShardCensus& census, const ShardShare& share, const MergeRecord& record);

}  // namespace trajrobust
