// Writing result files so that a reader never sees a half-written one.
#pragma once

#include <string>

namespace trajrobust {

// Writes `content` to a temporary file beside `path`, then renames it over `path`.
void write_file_atomic(const std::string& path, const std::string& content);

}  // namespace trajrobust
