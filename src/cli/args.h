// A small, strict command-line parser: every flag is declared, unknown flags
// and malformed values are errors that name the flag.
#pragma once

#include <cstdint>
#include <initializer_list>
#include <string_view>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace trajrobust::cli {

struct FlagSpec {
  std::string name;  // without the leading "--"
  std::string value_name;  // empty for a switch
  std::string help;
  std::string default_value;  // shown in --help; empty means required or no default
  bool repeatable = false;    // may be given more than once (Args::all)
};

struct CommandSpec {
  std::string name;
  std::string summary;
  std::string positional;  // e.g. "PATH...", empty if none are taken
  std::vector<FlagSpec> flags;
};

class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Args {
 public:
  // Throws UsageError; returns nullopt when --help was asked for (help already printed).
  static std::optional<Args> parse(const CommandSpec& spec, int argc, char** argv);

  bool has(const std::string& flag) const { return values_.count(flag) > 0; }
  std::string str(const std::string& flag) const;  // the value or the declared default
  std::string required(const std::string& flag) const;
  int64_t integer(const std::string& flag, int64_t min, int64_t max) const;
  // An integer in [1, max] that is a power of two (a batch size).
  int64_t power_of_two(const std::string& flag, int64_t max) const;
  uint64_t seed(const std::string& flag) const;
  // A finite number >= 0 (> 0 with `positive`), the value or the declared default.
  double number(const std::string& flag, bool positive) const;
  // The value (or the default) if it is one of `options`; UsageError listing them otherwise.
  std::string choice(const std::string& flag, std::initializer_list<std::string_view> options) const;
  const std::vector<std::string>& positional() const { return positional_; }
  // Every value of a repeatable flag, in the order given (none: empty).
  std::vector<std::string> all(const std::string& flag) const;

 private:
  const CommandSpec* spec_ = nullptr;
  std::map<std::string, std::string> values_;
  std::map<std::string, std::vector<std::string>> all_;
  std::vector<std::string> positional_;
};

std::string help_text(const CommandSpec& spec);

// "a,b,c" -> {"a", "b", "c"} (empty items kept, so callers can reject them).
std::vector<std::string> split_commas(const std::string& s);

// Every `--external NAME=CMD`, in the order given, each command checked to split
// into words (external.h); a malformed or repeated one is a UsageError.
std::vector<std::pair<std::string, std::string>> external_commands(const Args& args);

}  // namespace trajrobust::cli
