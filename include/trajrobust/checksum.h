// Column checksums: CRC-32 (the zlib / PNG polynomial), so a Python reader can
// check a column with zlib.crc32 and nothing else.
#pragma once

#include <cstddef>
#include <cstdint>

namespace trajrobust {

uint32_t crc32(const void* data, std::size_t size, uint32_t seed = 0);

}  // namespace trajrobust
