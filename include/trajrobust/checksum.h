// Column checksums: CRC-32 (the zlib / PNG polynomial), so a Python reader can
// check a column with zlib.crc32 and nothing else.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace trajrobust {

uint32_t crc32(const void* data, std::size_t size, uint32_t seed = 0);
// A CRC-32 (or any 32-bit fingerprint) as the 8 lowercase hex digits every
// file and message of the project writes it as.
std::string crc_hex(uint32_t crc);

}  // namespace trajrobust
