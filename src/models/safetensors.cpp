#include "trajrobust/safetensors.h"

#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string_view>

#include "trajrobust/checksum.h"
#include "trajrobust/error.h"
#include "trajrobust/io.h"

namespace trajrobust {

namespace {

std::size_t dtype_bytes(const std::string& d) {
  if (d == "F32" || d == "I32") return 4;
  if (d == "I8" || d == "U8") return 1;
  if (d == "F64" || d == "I64") return 8;
  if (d == "F16" || d == "BF16" || d == "I16") return 2;
  return 0;
}

std::string shape_text(const std::vector<int64_t>& s) {
  std::string out = "[";
  for (std::size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
  return out + "]";
}

}  // namespace

int64_t Tensor::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

Tensor Tensor::f32(std::vector<int64_t> shape, const std::vector<float>& values) {
  Tensor t;
  t.shape = std::move(shape);
  if (t.numel() != static_cast<int64_t>(values.size())) throw Error("internal: tensor values do not match its shape");
  t.data.resize(values.size() * sizeof(float));
  std::memcpy(t.data.data(), values.data(), t.data.size());
  return t;
}

const float* Tensor::f32_data() const {
  if (dtype != "F32") throw Error("internal: tensor is " + dtype + ", not F32");
  return reinterpret_cast<const float*>(data.data());
}

namespace {

// The checksum trajrobust writes into __metadata__: the CRC-32 of the whole file
// with its own 8 hex digits read as "00000000", so it covers every byte.
constexpr const char* kCrcKey = "trajrobust_crc32";

// Where the checksum's 8 hex digits are in `header` (npos without one).
std::size_t crc_digits_at(const std::string& header) {
  const std::string key = std::string("\"") + kCrcKey + "\"";
  const std::size_t k = header.find(key);
  if (k == std::string::npos) return std::string::npos;
  const std::size_t q = header.find('"', k + key.size());
  return q == std::string::npos || q + 9 > header.size() ? std::string::npos : q + 1;
}

uint32_t content_crc(std::string_view bytes, std::size_t digits_at) {
  static const char zeros[8] = {'0', '0', '0', '0', '0', '0', '0', '0'};
  uint32_t c = crc32(bytes.data(), digits_at, 0);
  c = crc32(zeros, 8, c);
  return crc32(bytes.data() + digits_at + 8, bytes.size() - digits_at - 8, c);
}

}  // namespace

TensorFile read_safetensors(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) fail(path, "cannot open");
  f.seekg(0, std::ios::end);
  const auto size = static_cast<uint64_t>(f.tellg());
  f.seekg(0);
  uint64_t header_len = 0;
  if (size < 8 || !f.read(reinterpret_cast<char*>(&header_len), 8)) fail(path, "truncated: no safetensors header");
  if (header_len > size - 8) fail(path, "truncated: the header runs past the end of the file");
  // The header length is bounded by the file's size, so this reads what is there, never more.
  std::string bytes(size, '\0');
  f.seekg(0);
  if (!f.read(bytes.data(), static_cast<std::streamsize>(size))) fail(path, "read error");
  const std::string header = bytes.substr(8, header_len);
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(header);
  } catch (const std::exception& e) {
    fail(path, std::string("header is not valid JSON: ") + e.what());
  }
  if (!j.is_object()) fail(path, "header is not a JSON object");
  const uint64_t data_start = 8 + header_len, data_size = size - data_start;
  TensorFile out;
  for (const auto& [name, v] : j.items()) {
    if (name == "__metadata__") {
      if (!v.is_object()) fail(path, "__metadata__ is not an object");
      for (const auto& [k, s] : v.items()) {
        if (!s.is_string()) fail(path, "metadata '" + k + "' is not a string");
        out.metadata[k] = s.get<std::string>();
      }
      continue;
    }
    const std::string ctx = "tensor '" + name + "': ";
    if (!v.is_object() || !v.contains("dtype") || !v.contains("shape") || !v.contains("data_offsets"))
      fail(path, ctx + "needs dtype, shape and data_offsets");
    if (!v["dtype"].is_string() || !v["shape"].is_array()) fail(path, ctx + "bad dtype or shape");
    Tensor t;
    t.dtype = v["dtype"].get<std::string>();
    if (dtype_bytes(t.dtype) == 0) fail(path, ctx + "unknown dtype " + t.dtype);
    uint64_t elements = 1;
    for (const auto& d : v["shape"]) {
      if (!d.is_number_integer() || d.get<int64_t>() < 0) fail(path, ctx + "bad shape");
      const auto dim = static_cast<uint64_t>(d.get<int64_t>());
      if (dim != 0 && elements > data_size / dim) fail(path, ctx + "shape is larger than the file");
      elements *= dim;
      t.shape.push_back(d.get<int64_t>());
    }
    const auto& off = v["data_offsets"];
    if (!off.is_array() || off.size() != 2 || !off[0].is_number_unsigned() || !off[1].is_number_unsigned())
      fail(path, ctx + "bad data_offsets");
    const uint64_t b = off[0].get<uint64_t>(), e = off[1].get<uint64_t>();
    if (b > e || e > data_size) fail(path, ctx + "data lies outside the file");
    if (e - b != elements * dtype_bytes(t.dtype)) fail(path, ctx + "byte size does not match its shape");
    t.data.resize(e - b);
    if (!t.data.empty()) std::memcpy(t.data.data(), bytes.data() + data_start + b, t.data.size());  // a 0-element tensor has no data()
    if (t.dtype == "F32")
      for (int64_t i = 0; i < t.numel(); ++i)
        if (!std::isfinite(t.f32_data()[i])) fail(path, ctx + "non-finite value");
    out.tensors.emplace(name, std::move(t));
  }
  // Files from trajrobust carry a checksum over every byte; other tools' files
  // (no "provenance") are read as they are.
  const auto crc = out.metadata.find(kCrcKey);
  if (crc != out.metadata.end()) {
    const std::size_t at = crc_digits_at(header);
    if (at == std::string::npos) fail(path, "its checksum cannot be found in the header");
    const std::string want = crc_hex(content_crc(bytes, 8 + at));
#ifndef FUZZING_BUILD_MODE_UNSAFE_FOR_PRODUCTION  // the fuzz build reads past it (docs/reliability.md)
    if (crc->second != want) fail(path, "checksum mismatch (the file is damaged): " + std::string(kCrcKey) + " says " + crc->second + ", the bytes give " + want);
#endif
    out.metadata.erase(crc);
  } else if (out.metadata.count("provenance")) {
    // trajrobust writes both: one missing (a flipped bit in its key) is damage.
    fail(path, "has no " + std::string(kCrcKey) + " checksum though trajrobust wrote it (damaged, or written before "
               "weights had checksums: tools/add_weights_checksum.py adds one)");
  }
  return out;
}

void write_safetensors(const std::string& path, const TensorFile& file) {
  nlohmann::ordered_json j;
  {
    nlohmann::ordered_json m;
    for (const auto& [k, v] : file.metadata)
      if (k != kCrcKey) m[k] = v;
    m[kCrcKey] = "00000000";  // filled in below, once every other byte is known
    j["__metadata__"] = m;
  }
  uint64_t at = 0;
  for (const auto& [name, t] : file.tensors) {
    if (static_cast<uint64_t>(t.numel()) * dtype_bytes(t.dtype) != t.data.size())
      fail(path, "tensor '" + name + "' has the wrong number of bytes");
    j[name] = {{"dtype", t.dtype}, {"shape", t.shape}, {"data_offsets", {at, at + t.data.size()}}};
    at += t.data.size();
  }
  std::string header = j.dump();
  header.resize((header.size() + 7) / 8 * 8, ' ');  // keep the data 8-byte aligned
  std::string content(8, '\0');
  const uint64_t n = header.size();
  std::memcpy(content.data(), &n, 8);
  content += header;
  for (const auto& [name, t] : file.tensors) content.append(reinterpret_cast<const char*>(t.data.data()), t.data.size());
  const std::size_t digits_at = 8 + crc_digits_at(header);
  const std::string digits = crc_hex(content_crc(content, digits_at));
  std::memcpy(content.data() + digits_at, digits.data(), 8);
  write_file_atomic(path, content);
}

void check_tensors(const TensorFile& file, const std::map<std::string, TensorSpec>& expected, const std::string& where) {
  std::vector<std::string> problems;
  for (const auto& [name, spec] : expected) {
    const auto it = file.tensors.find(name);
    if (it == file.tensors.end()) {
      problems.push_back("missing tensor '" + name + "'");
      continue;
    }
    if (it->second.dtype != spec.dtype)
      problems.push_back("tensor '" + name + "' is " + it->second.dtype + ", expected " + spec.dtype);
    if (it->second.shape != spec.shape)
      problems.push_back("tensor '" + name + "' has shape " + shape_text(it->second.shape) + ", expected " + shape_text(spec.shape));
  }
  for (const auto& [name, t] : file.tensors)
    if (!expected.count(name)) problems.push_back("unexpected tensor '" + name + "'");
  if (problems.empty()) return;
  std::string msg = problems.front();
  for (std::size_t i = 1; i < problems.size() && i < 4; ++i) msg += "; " + problems[i];
  if (problems.size() > 4) msg += "; and " + std::to_string(problems.size() - 4) + " more";
  fail(where, msg);
}

}  // namespace trajrobust
