// safetensors files (the format PyTorch's `safetensors` package reads): an
// 8-byte little-endian header length, a JSON header naming every tensor's
// dtype, shape and byte range, then the raw little-endian data. Metadata is a
// string-to-string map under "__metadata__". trajrobust adds one entry there,
// "trajrobust_crc32": the CRC-32 of the whole file with those 8 hex digits read as
// "00000000", so a flipped bit anywhere is refused; read_safetensors checks it
// (required when the file has trajrobust's "provenance") and leaves it out of `metadata`.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace trajrobust {

struct Tensor {
  std::string dtype = "F32";  // F32, I8, I32, U8 (what this project writes)
  std::vector<int64_t> shape;
  std::vector<std::byte> data;

  int64_t numel() const;
  static Tensor f32(std::vector<int64_t> shape, const std::vector<float>& values);
  const float* f32_data() const;  // throws unless dtype is F32
};

struct TensorFile {
  std::map<std::string, Tensor> tensors;
  std::map<std::string, std::string> metadata;
};

// Throws Error("PATH: problem") on a malformed or damaged file. Reads at most the
// file's own size, whatever its header claims.
TensorFile read_safetensors(const std::string& path);
// Written to a temp file and renamed. Tensors in name order.
void write_safetensors(const std::string& path, const TensorFile& file);

// What a model expects: name -> (dtype, shape).
struct TensorSpec {
  std::string dtype;
  std::vector<int64_t> shape;
};
// Checks that `file` holds exactly `expected`; the message names every missing,
// unexpected, mis-shaped or mis-typed tensor. `where` prefixes it (the path).
void check_tensors(const TensorFile& file, const std::map<std::string, TensorSpec>& expected, const std::string& where);

}  // namespace trajrobust
