// TFRecord framing, read without TensorFlow: each record is
//   uint64 length (little-endian), uint32 masked CRC-32C of those 8 bytes,
//   length bytes of payload, uint32 masked CRC-32C of the payload,
// with mask(c) = ((c >> 15) | (c << 17)) + 0xa282ead8. Both CRCs are checked.
#pragma once

#include <cstdint>
#include <fstream>
#include <string>
#include <vector>

namespace trajrobust::womd {

uint32_t crc32c(const uint8_t* data, std::size_t n, uint32_t crc = 0);
inline uint32_t masked_crc32c(const uint8_t* data, std::size_t n) {
  const uint32_t c = crc32c(data, n);
  return ((c >> 15) | (c << 17)) + 0xa282ead8u;
}

// Appends one framed record to `out` (for tests and tools that write TFRecords).
void append_tfrecord(std::vector<uint8_t>& out, const std::vector<uint8_t>& payload);

// Streams the records of one file, one in memory at a time.
class TfRecordReader {
 public:
  explicit TfRecordReader(const std::string& path);  // throws Error naming the file
  // The next record's payload into `payload`; false at a clean end of file.
  // Throws RecordError (framing: truncated, bad length, CRC mismatch); after a
  // framing error the rest of the file cannot be trusted.
  bool next(std::vector<uint8_t>& payload);
  // The next record's framing only, for an index of the file: its header is
  // read and checked (the errors of next()), its payload skipped unread, so its
  // CRC is read_at's to check. `offset` is where the record starts.
  bool skip(uint64_t& offset, uint64_t& length);
  // The record that skip() found at `offset` with `length` payload bytes; errors
  // name it as record `index`. Leaves next() and skip() where they were.
  void read_at(uint64_t offset, uint64_t length, uint64_t index, std::vector<uint8_t>& payload);
  uint64_t index() const { return index_; }          // of the record last returned (or failed)
  uint64_t bytes_read() const { return offset_; }

 private:
  uint64_t header();  // the next record's checked length; throws RecordError
  bool payload(uint64_t length, uint64_t index, std::vector<uint8_t>& out);  // false: CRC mismatch
  std::string path_;
  std::ifstream in_;
  uint64_t size_ = 0, offset_ = 0, index_ = 0;
  bool started_ = false;
};

}  // namespace trajrobust::womd
