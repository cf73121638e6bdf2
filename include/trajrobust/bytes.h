// The byte layout of the messages the ranks of a distributed command send one
// another (a partial reduction, a score's check): values as the build lays
// them out, strings after a 32-bit length. Both ends run the same build, which
// a distributed command checks before any work (agree_on_inputs).
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <type_traits>

#include "trajrobust/error.h"

namespace trajrobust {

struct ByteWriter {
  std::string out;
  template <class T>
  void put(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    out.append(reinterpret_cast<const char*>(&v), sizeof v);
  }
  void put_string(const std::string& s) {
    put(static_cast<uint32_t>(s.size()));
    out += s;
  }
};

// Reads what a ByteWriter wrote; `where` and `what` name the message in the
// Error a short message throws ("WHERE: WHAT cut short at byte N").
struct ByteReader {
  const std::string& in;
  const std::string& where;
  const char* what;
  std::size_t at = 0;
  void need(std::size_t n) const {
    if (n > in.size() - at) throw Error(where + ": " + what + " cut short at byte " + std::to_string(at));
  }
  template <class T>
  T get() {
    static_assert(std::is_trivially_copyable_v<T>);
    need(sizeof(T));
    T v;
    std::memcpy(&v, in.data() + at, sizeof v);
    at += sizeof v;
    return v;
  }
  std::string get_string() {
    const auto n = get<uint32_t>();
    need(n);
    std::string s = in.substr(at, n);
    at += n;
    return s;
  }
};

}  // namespace trajrobust
