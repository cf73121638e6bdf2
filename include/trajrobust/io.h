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

}  // namespace trajrobust
