// Benchmarks print their peer side by side: each benchmark file registers
// pairs (ours, peer) and the runner prints peer_time / our_time after the table.
#pragma once

#include <string>

namespace trajrobust::bench {

// After the run, prints "ratio: <label> = time(peer) / time(ours)"; both names
// are full benchmark names as Google Benchmark prints them.
void add_ratio(const std::string& label, const std::string& ours, const std::string& peer);

}  // namespace trajrobust::bench
