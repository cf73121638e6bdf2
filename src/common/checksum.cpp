#include "trajrobust/checksum.h"

#include <zlib.h>

#include <algorithm>

namespace trajrobust {

uint32_t crc32(const void* data, std::size_t size, uint32_t seed) {
  // zlib takes a 32-bit length; feed large columns in chunks.
  constexpr std::size_t kChunk = std::size_t{1} << 30;
  auto crc = static_cast<uLong>(seed);
  const auto* p = static_cast<const Bytef*>(data);
  while (size > 0) {
    const std::size_t n = std::min(size, kChunk);
    crc = ::crc32(crc, p, static_cast<uInt>(n));
    p += n;
    size -= n;
  }
  return static_cast<uint32_t>(crc);
}

std::string crc_hex(uint32_t crc) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string out(8, '0');
  for (int i = 7; i >= 0; --i, crc >>= 4) out[static_cast<std::size_t>(i)] = kDigits[crc & 0xf];
  return out;
}

}  // namespace trajrobust
