// The job of one process, the start-up agreement of a distributed command and
// the shard plan (include/trajrobust/cluster.h). No MPI here.
#include "trajrobust/cluster.h"

#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <numeric>
#include <nlohmann/json.hpp>

#include "trajrobust/io.h"

namespace trajrobust {

namespace {

class SingleProcess final : public Cluster {
 public:
  int rank() const override { return 0; }
  int size() const override { return 1; }
  std::string host() const override {
    char name[256] = {};
    return ::gethostname(name, sizeof name - 1) == 0 ? std::string(name) : std::string("localhost");
  }
  std::vector<std::string> all_gather(const std::string& mine) override { return {mine}; }
  std::vector<std::string> gather(const std::string& mine) override { return {mine}; }
  std::string broadcast(const std::string& value) override { return value; }
  std::string broadcast_idle(const std::string& value) override { return value; }
  void barrier() override {}
  [[noreturn]] void abort(int code) override { std::_Exit(code); }
  uint64_t bytes_sent() const override { return 0; }
};

std::unique_ptr<Cluster>& installed() {
  static std::unique_ptr<Cluster> c = std::make_unique<SingleProcess>();
  return c;
}

}  // namespace

Cluster& cluster() { return *installed(); }

void install_cluster(std::unique_ptr<Cluster> c) {
  installed() = c ? std::move(c) : std::make_unique<SingleProcess>();
}

void agree_on_inputs(const std::string& error, bool usage, const std::vector<InputDigest>& inputs) {
  Cluster& c = cluster();
  if (!c.distributed()) {
    if (!error.empty()) throw JobError(error, usage ? 2 : 1);
    c.set_agreed();
    return;
  }
  nlohmann::json mine;
  if (!error.empty()) {
    mine = {{"error", error}, {"usage", usage}};
  } else {
    mine["inputs"] = nlohmann::json::array();
    for (const auto& d : inputs) mine["inputs"].push_back({d.what, d.digest, d.detail});
  }
  const auto all = c.all_gather(mine.dump());
  std::vector<nlohmann::json> ranks;
  for (const auto& text : all) ranks.push_back(nlohmann::json::parse(text));
  const std::string of = " of " + std::to_string(c.size());
  for (std::size_t r = 0; r < ranks.size(); ++r)
    if (ranks[r].contains("error"))
      throw JobError("rank " + std::to_string(r) + of + ": " + ranks[r]["error"].get<std::string>(),
                     ranks[r]["usage"].get<bool>() ? 2 : 1);
  const auto& root = ranks[0]["inputs"];
  for (std::size_t r = 1; r < ranks.size(); ++r) {
    const auto& theirs = ranks[r]["inputs"];
    for (std::size_t i = 0; i < root.size(); ++i) {
      const auto& a = root[i];
      const auto& b = i < theirs.size() ? theirs[i] : nlohmann::json();
      if (b.is_array() && b[0] == a[0] && b[1] == a[1]) continue;
      const std::string what = a[0].get<std::string>();
      throw JobError("rank " + std::to_string(r) + of + " was started with a different " + what + " than rank 0 (" +
                         (b.is_array() ? b[2].get<std::string>() : std::string("none")) + ", against " +
                         a[2].get<std::string>() + "); every rank must run the same build on the same inputs",
                     1);
    }
  }
  c.set_agreed();
}

InputDigest build_digest() {
  const std::string exe = "/proc/self/exe";
  const std::string fp = file_fingerprint(exe);
  return {"build", fp, "program " + fp + " (size:crc32)"};
}

std::vector<std::vector<std::size_t>> plan_shards(const std::vector<uint64_t>& targets, int ranks) {
  if (ranks < 1) throw Error("plan_shards: no ranks");
  std::vector<std::size_t> order(targets.size());
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return targets[a] > targets[b]; });
  std::vector<uint64_t> load(static_cast<std::size_t>(ranks), 0);
  std::vector<std::vector<std::size_t>> plan(static_cast<std::size_t>(ranks));
  for (std::size_t s : order) {
    const std::size_t r = static_cast<std::size_t>(std::min_element(load.begin(), load.end()) - load.begin());
    load[r] += targets[s];
    plan[r].push_back(s);
  }
  for (auto& p : plan) std::sort(p.begin(), p.end());
  return plan;
}

}  // namespace trajrobust
