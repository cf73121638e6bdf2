// A distributed command's shared steps (include/trajrobust/distributed.h).
#include "trajrobust/distributed.h"

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "trajrobust/checksum.h"
#include "trajrobust/io.h"
#include "trajrobust/shard.h"
#include "trajrobust/sweep.h"

namespace trajrobust {

namespace {

std::string file_name(const std::string& path) { return std::filesystem::path(path).filename().string(); }

}  // namespace

ShardCensus census_shards(const std::vector<std::string>& shards) {
  ShardCensus c;
  c.shards = shards;
  c.targets.assign(shards.size(), 0);
  c.scenes.assign(shards.size(), 0);
  std::vector<uint32_t> prints(shards.size(), 0);
  check_each_shard(shards.size(), "", "", [&](std::size_t i) {
    const auto s = Shard::open(shards[i], Verify::kStructure);
    c.targets[i] = s->target_agents().size();
    c.scenes[i] = s->num_scenes();
    prints[i] = shard_fingerprint(*s);
    return std::string();
  });
  // The shards' file names, target counts and stored checksums, in list order:
  // the same dataset wherever it is mounted.
  uint32_t h = 0;
  for (std::size_t i = 0; i < shards.size(); ++i) {
    const std::string name = file_name(shards[i]);
    h = crc32(name.data(), name.size(), h);
    h = crc32(&c.targets[i], sizeof c.targets[i], h);
    h = crc32(&prints[i], sizeof prints[i], h);
    c.total_targets += c.targets[i];
  }
  c.digest = {"dataset", crc_hex(h),
              std::to_string(shards.size()) + " shards, " + std::to_string(c.total_targets) + " targets, fingerprint " + crc_hex(h)};
  return c;
}

InputDigest weights_digest(const std::vector<std::string>& models, const ModelOptions& options) {
  std::string digest, detail;
  for (const auto& m : models) {
    if (!is_learned(m)) continue;
    const std::string path = weights_path(m, options);
    const std::string fp = file_fingerprint(path);
    digest += m + "=" + fp + ";";
    detail += (detail.empty() ? "" : ", ") + file_name(path) + " " + fp;
  }
  return {"weights", digest, detail.empty() ? std::string("no weights") : detail + " (size:crc32)"};
}

InputDigest command_digest(int argc, char** argv) {
  std::string line;
  for (int i = 0; i < argc; ++i) line += std::string(i ? " " : "") + argv[i];
  const std::string h = crc_hex(crc32(line.data(), line.size()));
  return {"command", line, "flags with crc32 " + h};
}

ShardShare share_shards(const ShardCensus& census) { return share_shards(census, census.targets); }

ShardShare share_shards(const ShardCensus& census, const std::vector<uint64_t>& weights) {
  ShardShare s;
  s.plan = plan_shards(weights, cluster().size());
  s.hosts = cluster().all_gather(cluster().host());
  for (std::size_t i : s.plan[static_cast<std::size_t>(cluster().rank())]) s.mine.push_back(census.shards[i]);
  return s;
}

Reducer merge_at_root(Reducer mine, double seconds, MergeRecord* record) {
  Cluster& job = cluster();
  std::string payload(sizeof seconds, '\0');
  std::memcpy(payload.data(), &seconds, sizeof seconds);
  const auto start = std::chrono::steady_clock::now();
  payload += mine.to_bytes();
  const auto all = job.gather(payload);
  if (!job.root()) return mine;
  const auto received = std::chrono::steady_clock::now();
  for (std::size_t r = 0; r < all.size(); ++r) {
    const std::string where = "rank " + std::to_string(r) + "'s partial reduction";
    if (all[r].size() < sizeof(double)) throw Error(where + ": cut short");
    double s = 0;
    std::memcpy(&s, all[r].data(), sizeof s);
    if (record) {
      record->rank_seconds.push_back(s);
      record->rank_bytes.push_back(all[r].size());
    }
    if (r > 0) mine.merge(Reducer::from_bytes(all[r].substr(sizeof(double)), where));
  }
  if (record) {
    record->wait_seconds = std::chrono::duration<double>(received - start).count();
    record->merge_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - received).count();
  }
  return mine;
}

nlohmann::ordered_json describe_job(const ShardCensus& census, const ShardShare& share, const MergeRecord& record) {
  Cluster& job = cluster();
  const auto& hosts = share.hosts;
  nlohmann::ordered_json j;
  j["ranks"] = job.size();
  nlohmann::ordered_json plan = nlohmann::ordered_json::array();
  for (std::size_t r = 0; r < share.plan.size(); ++r) {
    nlohmann::ordered_json p;
    p["rank"] = r;
    p["host"] = r < hosts.size() ? hosts[r] : std::string();
    uint64_t targets = 0;
    std::vector<std::string> names;
    for (std::size_t i : share.plan[r]) {
      targets += census.targets[i];
      names.push_back(file_name(census.shards[i]));
    }
    p["targets"] = targets;
    p["shards"] = names;
    if (r < record.rank_seconds.size()) p["seconds"] = record.rank_seconds[r];
    if (r < record.rank_bytes.size()) p["bytes_sent"] = record.rank_bytes[r];
    plan.push_back(std::move(p));
  }
  j["plan"] = std::move(plan);
  j["wait_seconds"] = record.wait_seconds;
  j["merge_seconds"] = record.merge_seconds;
  return j;
}

}  // namespace trajrobust
