// Turning the paths a user gives (shard files or folders of them) into shards.
#include <algorithm>
#include <filesystem>

#include "trajrobust/error.h"
#include "trajrobust/checksum.h"
#include "trajrobust/shard.h"

namespace trajrobust {

namespace fs = std::filesystem;

uint32_t shard_fingerprint(const Shard& shard, uint32_t h) {
  const uint64_t size = shard.file_size();
  h = crc32(&size, sizeof size, h);
  for (int c = 0; c < shard::kColumnCount; ++c) {
    const uint32_t crc = shard.column_info(static_cast<shard::Column>(c)).crc32;
    h = crc32(&crc, sizeof crc, h);
  }
  return h;
}

std::vector<std::string> list_shards(const std::vector<std::string>& paths) {
  if (paths.empty()) throw Error("no data path given");
  std::vector<std::string> out;
  for (const std::string& p : paths) {
    std::error_code ec;
    const auto status = fs::status(p, ec);
    if (ec || !fs::exists(status)) fail(p, "no such file or folder");
    if (fs::is_directory(status)) {
      std::vector<std::string> found;
      // Hidden entries are skipped: among them the partial folders of runs in progress (OutputDir).
      for (auto it = fs::recursive_directory_iterator(p, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
        if (it->path().filename().string().rfind('.', 0) == 0) {
          it.disable_recursion_pending();
          continue;
        }
        if (it->is_regular_file() && it->path().extension() == shard::kShardExtension) found.push_back(it->path().string());
      }
      if (ec) fail(p, "cannot list folder: " + ec.message());
      if (found.empty()) fail(p, "folder holds no shards (*" + std::string(shard::kShardExtension) + ")");
      std::sort(found.begin(), found.end());
      out.insert(out.end(), found.begin(), found.end());
    } else {
      out.push_back(p);
    }
  }
  return out;
}

}  // namespace trajrobust
