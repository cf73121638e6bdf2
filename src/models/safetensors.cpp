#include "trajrobust/safetensors.h"

#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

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

TensorFile read_safetensors(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) fail(path, "cannot open");
  f.seekg(0, std::ios::end);
  const auto size = static_cast<uint64_t>(f.tellg());
  f.seekg(0);
  uint64_t header_len = 0;
  if (size < 8 || !f.read(reinterpret_cast<char*>(&header_len), 8)) fail(path, "truncated: no safetensors header");
  if (header_len > size - 8) fail(path, "truncated: the header runs past the end of the file");
  std::string header(header_len, '\0');
  f.read(header.data(), static_cast<std::streamsize>(header_len));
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
    Tensor t;
    t.dtype = v["dtype"].get<std::string>();
    if (dtype_bytes(t.dtype) == 0) fail(path, ctx + "unknown dtype " + t.dtype);
    for (const auto& d : v["shape"]) {
      if (!d.is_number_integer() || d.get<int64_t>() < 0) fail(path, ctx + "bad shape");
      t.shape.push_back(d.get<int64_t>());
    }
    const auto& off = v["data_offsets"];
    if (!off.is_array() || off.size() != 2 || !off[0].is_number_unsigned() || !off[1].is_number_unsigned())
      fail(path, ctx + "bad data_offsets");
    const uint64_t b = off[0].get<uint64_t>(), e = off[1].get<uint64_t>();
    if (b > e || e > data_size) fail(path, ctx + "data lies outside the file");
    if (e - b != static_cast<uint64_t>(t.numel()) * dtype_bytes(t.dtype)) fail(path, ctx + "byte size does not match its shape");
    t.data.resize(e - b);
    f.seekg(static_cast<std::streamoff>(data_start + b));
    if (!f.read(reinterpret_cast<char*>(t.data.data()), static_cast<std::streamsize>(t.data.size())))
      fail(path, ctx + "truncated data");
    if (t.dtype == "F32")
      for (int64_t i = 0; i < t.numel(); ++i)
        if (!std::isfinite(t.f32_data()[i])) fail(path, ctx + "non-finite value");
    out.tensors.emplace(name, std::move(t));
  }
  return out;
}

void write_safetensors(const std::string& path, const TensorFile& file) {
  nlohmann::ordered_json j;
  if (!file.metadata.empty()) {
    nlohmann::ordered_json m;
    for (const auto& [k, v] : file.metadata) m[k] = v;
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
