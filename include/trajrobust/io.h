// Writing result files so that a reader never sees a half-written one.
#pragma once

#include <cstddef>
#include <string>

namespace trajrobust {

// Writes `content` to a temporary file beside `path`, then renames it over `path`.
void write_file_atomic(const std::string& path, const void* data, std::size_t size);
inline void write_file_atomic(const std::string& path, const std::string& content) {
  write_file_atomic(path, content.data(), content.size());
}

// Runs `python3 SCRIPT RUN` (matplotlib on the Agg backend) for a run folder's
// figures: /usr/bin/python3, or $TRAJROBUST_PYTHON. Throws Error naming the run
// folder and the command when it fails.
void run_plot_script(const std::string& script, const std::string& run, const std::string& hint);

}  // namespace trajrobust
