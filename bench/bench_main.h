// Benchmarks print their peer side by side: each benchmark file registers
// pairs (ours, peer) and the runner prints peer_time / our_time after the table.
#pragma once

#include <string>
#include <vector>

#include "trajrobust/batch.h"

namespace trajrobust::bench {

// 40 generated scenes (seed 21) in batches of 32: the scenes the model and
// raster benchmarks share, so their times compare per target.
inline constexpr int kGeneratedBatch = 32;
const std::vector<AgentBatch>& generated_batches();

// After the run, prints "ratio: <label> = time(peer) / time(ours)"; both names
// are full benchmark names as Google Benchmark prints them.
void add_ratio(const std::string& label, const std::string& ours, const std::string& peer);

}  // namespace trajrobust::bench
