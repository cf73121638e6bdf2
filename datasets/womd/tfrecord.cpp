#include "datasets/womd/tfrecord.h"

#include <array>
#include <cstring>
#include <filesystem>

#include "datasets/womd/womd.h"

namespace trajrobust::womd {

namespace {

// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), one table, byte at a time.
const std::array<uint32_t, 256>& crc_table() {
  static const std::array<uint32_t, 256> t = [] {
    std::array<uint32_t, 256> table{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = c & 1u ? (c >> 1) ^ 0x82F63B78u : c >> 1;
      table[i] = c;
    }
    return table;
  }();
  return t;
}

uint64_t load_u64(const uint8_t* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = v << 8 | p[i];
  return v;
}

uint32_t load_u32(const uint8_t* p) { return static_cast<uint32_t>(p[0]) | p[1] << 8 | p[2] << 16 | static_cast<uint32_t>(p[3]) << 24; }

void store_u32(std::vector<uint8_t>& out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<uint8_t>(v >> (8 * i)));
}

}  // namespace

uint32_t crc32c(const uint8_t* data, std::size_t n, uint32_t crc) {
  const auto& t = crc_table();
  crc = ~crc;
  for (std::size_t i = 0; i < n; ++i) crc = t[(crc ^ data[i]) & 0xFFu] ^ (crc >> 8);
  return ~crc;
}

void append_tfrecord(std::vector<uint8_t>& out, const std::vector<uint8_t>& payload) {
  uint8_t len[8];
  const uint64_t n = payload.size();
  for (int i = 0; i < 8; ++i) len[i] = static_cast<uint8_t>(n >> (8 * i));
  out.insert(out.end(), len, len + 8);
  store_u32(out, masked_crc32c(len, 8));
  out.insert(out.end(), payload.begin(), payload.end());
  store_u32(out, masked_crc32c(payload.data(), payload.size()));
}

TfRecordReader::TfRecordReader(const std::string& path) : path_(path), in_(path, std::ios::binary) {
  if (!in_) throw Error(path + ": cannot open");
  std::error_code ec;
  size_ = std::filesystem::file_size(path, ec);
  if (ec) throw Error(path + ": cannot read its size: " + ec.message());
}

uint64_t TfRecordReader::header() {
  const auto fail = [&](const std::string& what) { throw RecordError(path_, index_, what); };
  uint8_t head[12];
  if (size_ - offset_ < sizeof head) fail("truncated: " + std::to_string(size_ - offset_) + " bytes where a 12-byte header belongs");
  in_.read(reinterpret_cast<char*>(head), sizeof head);
  if (!in_) fail("read error");
  if (load_u32(head + 8) != masked_crc32c(head, 8)) fail("length CRC mismatch");
  const uint64_t n = load_u64(head);
  if (n > size_ - offset_ - sizeof head || size_ - offset_ - sizeof head - n < 4)
    fail("length " + std::to_string(n) + " runs past the end of the file");
  return n;
}

bool TfRecordReader::payload(uint64_t n, uint64_t index, std::vector<uint8_t>& out) {
  out.resize(n);
  in_.read(reinterpret_cast<char*>(out.data()), static_cast<std::streamsize>(n));
  uint8_t tail[4];
  in_.read(reinterpret_cast<char*>(tail), 4);
  if (!in_) throw RecordError(path_, index, "read error");
  return load_u32(tail) == masked_crc32c(out.data(), n);
}

bool TfRecordReader::next(std::vector<uint8_t>& out) {
  if (started_) ++index_;
  started_ = true;
  if (offset_ == size_) return false;
  const uint64_t n = header();
  const bool intact = payload(n, index_, out);
  offset_ += 16 + n;  // a CRC mismatch leaves the reader after the record
  if (!intact) throw RecordError(path_, index_, "payload CRC mismatch");
  return true;
}

bool TfRecordReader::skip(uint64_t& offset, uint64_t& length) {
  if (started_) ++index_;
  started_ = true;
  if (offset_ == size_) return false;
  length = header();
  offset = offset_;
  offset_ += 16 + length;
  in_.seekg(static_cast<std::streamoff>(offset_));
  if (!in_) throw RecordError(path_, index_, "read error");
  return true;
}

void TfRecordReader::read_at(uint64_t offset, uint64_t length, uint64_t index, std::vector<uint8_t>& out) {
  if (offset > size_ || length > size_ - offset || size_ - offset - length < 16)
    throw RecordError(path_, index, "no longer where the file's index put it (did the file change?)");
  in_.clear();
  in_.seekg(static_cast<std::streamoff>(offset + 12));
  const bool intact = payload(length, index, out);
  in_.clear();
  in_.seekg(static_cast<std::streamoff>(offset_));
  if (!intact) throw RecordError(path_, index, "payload CRC mismatch");
}

}  // namespace trajrobust::womd
