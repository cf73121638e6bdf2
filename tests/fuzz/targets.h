// The fuzz targets: one function per parser that takes arbitrary bytes. Each
// returns normally when the input is refused the documented way (an Error, a
// UsageError, a protobuf DecodeError); anything else that escapes (another
// exception, a crash, a sanitizer report) is a bug. The same functions run
// under libFuzzer (tests/fuzz/fuzz_main.cpp, `make -f Makefile.ci fuzz`) and
// replay tests/fuzz/regressions/<target>/ in the default test tier.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

namespace trajrobust::fuzz {

struct Target {
  std::string_view name;
  int (*run)(const uint8_t* data, std::size_t size);
  std::string_view dict;  // tests/fuzz/dicts/<dict>.dict, empty for none
};

// Every target, by name (the regression folders and the fuzz binaries use these names).
const std::vector<Target>& targets();
const Target* find_target(std::string_view name);

}  // namespace trajrobust::fuzz
