#include "src/cli/args.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <sstream>

#include "trajrobust/error.h"
#include "trajrobust/external.h"

namespace trajrobust::cli {

std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (start <= s.size()) {
    const auto comma = std::min(s.find(',', start), s.size());
    out.push_back(s.substr(start, comma - start));
    start = comma + 1;
  }
  return out;
}

std::string help_text(const CommandSpec& spec) {
  std::ostringstream os;
  os << "usage: trajrobust " << spec.name;
  if (!spec.positional.empty()) os << " " << spec.positional;
  os << " [flags]\n\n" << spec.summary << "\n\nflags:\n";
  for (const auto& f : spec.flags) {
    std::string left = "  --" + f.name + (f.value_name.empty() ? "" : " " + f.value_name);
    if (left.size() < 28) left.resize(28, ' ');
    os << left << " " << f.help;
    if (!f.default_value.empty()) os << " (default " << f.default_value << ")";
    os << "\n";
  }
  os << "  --help                     this text\n";
  return os.str();
}

std::optional<Args> Args::parse(const CommandSpec& spec, int argc, char** argv) {
  Args a;
  a.spec_ = &spec;
  for (int i = 0; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::cout << help_text(spec);
      return std::nullopt;
    }
    if (arg.rfind("--", 0) != 0) {
      if (spec.positional.empty()) throw UsageError("unexpected argument '" + arg + "'");
      a.positional_.push_back(arg);
      continue;
    }
    std::string name = arg.substr(2), value;
    bool inline_value = false;
    if (const auto eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
      inline_value = true;
    }
    const FlagSpec* f = nullptr;
    for (const auto& cand : spec.flags)
      if (cand.name == name) f = &cand;
    if (f == nullptr) throw UsageError("unknown flag --" + name + " (see trajrobust " + spec.name + " --help)");
    if (a.values_.count(name) && !f->repeatable) throw UsageError("--" + name + " given twice");
    if (f->value_name.empty()) {
      if (inline_value) throw UsageError("--" + name + " takes no value");
      a.values_[name] = "1";
      continue;
    }
    if (!inline_value) {
      if (i + 1 >= argc) throw UsageError("--" + name + " needs a value (" + f->value_name + ")");
      value = argv[++i];
    }
    if (value.empty()) throw UsageError("--" + name + ": empty value");
    a.values_[name] = value;
    a.all_[name].push_back(value);
  }
  return a;
}

std::vector<std::string> Args::all(const std::string& flag) const {
  const auto it = all_.find(flag);
  return it == all_.end() ? std::vector<std::string>{} : it->second;
}

std::string Args::str(const std::string& flag) const {
  if (auto it = values_.find(flag); it != values_.end()) return it->second;
  for (const auto& f : spec_->flags)
    if (f.name == flag) return f.default_value;
  return {};
}

std::string Args::required(const std::string& flag) const {
  if (!has(flag)) throw UsageError("--" + flag + " is required (see trajrobust " + spec_->name + " --help)");
  return values_.at(flag);
}

namespace {

// The one number parser: the whole text is a T (from_chars: no locale, no
// leading space or '+'), or nothing.
template <class T>
std::optional<T> parse_number(const std::string& s) {
  T v{};
  const auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (s.empty() || ec != std::errc() || p != s.data() + s.size()) return std::nullopt;
  return v;
}

}  // namespace

int64_t Args::integer(const std::string& flag, int64_t min, int64_t max) const {
  const std::string s = str(flag);
  if (s.empty()) throw UsageError("--" + flag + " is required");
  const auto v = parse_number<int64_t>(s);
  if (!v) throw UsageError("--" + flag + ": '" + s + "' is not an integer");
  if (*v < min || *v > max)
    throw UsageError("--" + flag + ": " + s + " is out of range [" + std::to_string(min) + ", " + std::to_string(max) + "]");
  return *v;
}

int64_t Args::power_of_two(const std::string& flag, int64_t max) const {
  const int64_t v = integer(flag, 1, max);
  if ((v & (v - 1)) != 0) throw UsageError("--" + flag + ": " + str(flag) + " is not a power of two");
  return v;
}

double Args::number(const std::string& flag, bool positive) const {
  const std::string s = str(flag);
  const auto v = parse_number<double>(s);
  if (!v || !std::isfinite(*v) || (positive ? *v <= 0 : *v < 0))
    throw UsageError("--" + flag + ": '" + s + "' is not a " + (positive ? "positive" : "non-negative") + " number");
  return *v;
}

uint64_t Args::seed(const std::string& flag) const {
  const std::string s = str(flag);
  const auto v = parse_number<uint64_t>(s);
  if (!v) throw UsageError("--" + flag + ": '" + s + "' is not a non-negative integer");
  return *v;
}

std::string Args::choice(const std::string& flag, std::initializer_list<std::string_view> options) const {
  const std::string s = str(flag);
  std::string list;
  std::size_t i = 0;
  for (const auto o : options) {
    if (o == s) return s;
    list += (i == 0 ? "" : i + 1 == options.size() ? " or " : ", ") + std::string(o);
    ++i;
  }
  throw UsageError("--" + flag + ": '" + s + "' is not " + list);
}

std::vector<std::pair<std::string, std::string>> external_commands(const Args& args) {
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& e : args.all("external")) {
    const auto eq = e.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == e.size()) throw UsageError("--external: '" + e + "' is not NAME=CMD");
    const std::string name = e.substr(0, eq);
    for (const auto& [n, c] : out)
      if (n == name) throw UsageError("--external: '" + name + "' given twice");
    try {
      split_command(e.substr(eq + 1), "--external " + name);
    } catch (const Error& err) {
      throw UsageError(err.what());
    }
    out.emplace_back(name, e.substr(eq + 1));
  }
  return out;
}

}  // namespace trajrobust::cli
