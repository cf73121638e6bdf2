// What the two paths of the WOMD import share: one process's streaming
// pipeline (import.cpp) and the ranks of an MPI job (import_ranks.cpp).
#pragma once

#include <exception>
#include <string>
#include <vector>

#include "datasets/womd/womd.h"

namespace trajrobust::womd {

// A framed record that is not a scene, as the error names it.
std::string decode_error(const std::string& file, uint64_t record, const std::exception& e);
// After a framing error in the list of skipped records.
inline constexpr const char* kRestSkipped = " (the rest of the file is skipped)";

// import_scenarios on the ranks of an MPI job (docs/distributed.md): the same
// shards, run.json aside, as one process for any number of ranks.
ImportResult import_on_ranks(const std::vector<std::string>& files, const ImportOptions& options);

}  // namespace trajrobust::womd
