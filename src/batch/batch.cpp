// Gathering targets from mapped shards into agent-centric batches.
#include "trajrobust/batch.h"

#include <algorithm>
#include <cstring>

#include "trajrobust/error.h"

namespace trajrobust {

using shard::Column;

AgentBatch::AgentBatch(int capacity) : capacity_(capacity) {
  if (capacity <= 0 || (capacity & (capacity - 1)) != 0)
    throw Error("batch size " + std::to_string(capacity) + " is not a power of two");
  const auto n = static_cast<std::size_t>(capacity);
  for (auto* v : {&slot_valid, &type}) v->assign(n, 0);
  for (auto* v : {&width, &length, &height}) v->assign(n, 0.f);
  for (auto* v : {&x, &y, &z, &heading, &vx, &vy}) v->assign(n * kSteps, 0.f);
  valid.assign(n * kSteps, 0);
  refs.reserve(n);
}

void AgentBatch::clear() {
  // Padding slots must read as empty: zero what the last batch filled.
  const auto filled = static_cast<std::size_t>(size_);
  std::fill_n(slot_valid.begin(), filled, 0);
  std::fill_n(type.begin(), filled, 0);
  for (auto* v : {&width, &length, &height}) std::fill_n(v->begin(), filled, 0.f);
  for (auto* v : {&x, &y, &z, &heading, &vx, &vy}) std::fill_n(v->begin(), filled * kSteps, 0.f);
  std::fill_n(valid.begin(), filled * kSteps, 0);
  refs.clear();
  shards.clear();
  size_ = 0;
}

void AgentBatch::push(const std::shared_ptr<const Shard>& shard, uint32_t agent) {
  if (size_ >= capacity_) throw Error("internal: batch is full");
  if (shards.empty() || shards.back() != shard) shards.push_back(shard);
  const auto shard_index = static_cast<uint32_t>(shards.size() - 1);
  const auto offsets = shard->column<uint32_t>(shard::kSceneAgentOffsets);
  // The scene whose agent range holds `agent`.
  const auto it = std::upper_bound(offsets.begin(), offsets.end(), agent);
  const auto scene = static_cast<uint32_t>(it - offsets.begin() - 1);
  refs.push_back({shard_index, scene, agent});

  const int slot = size_++;
  slot_valid[slot] = 1;
  type[slot] = shard->column<uint8_t>(shard::kAgentType)[agent];
  width[slot] = shard->column<float>(shard::kAgentWidth)[agent];
  length[slot] = shard->column<float>(shard::kAgentLength)[agent];
  height[slot] = shard->column<float>(shard::kAgentHeight)[agent];
  auto copy = [&](auto& dst, Column c) {
    using T = typename std::decay_t<decltype(dst)>::value_type;
    std::memcpy(dst.data() + at(slot, 0), shard->steps<T>(c, agent), sizeof(T) * kSteps);
  };
  copy(x, shard::kAgentX);
  copy(y, shard::kAgentY);
  copy(z, shard::kAgentZ);
  copy(heading, shard::kAgentHeading);
  copy(vx, shard::kAgentVx);
  copy(vy, shard::kAgentVy);
  copy(valid, shard::kAgentValid);
}

SceneView AgentBatch::scene(int slot) const {
  const TargetRef& r = refs.at(static_cast<std::size_t>(slot));
  return shards[r.shard]->scene(r.scene);
}

int32_t AgentBatch::agent_id(int slot) const {
  const TargetRef& r = refs.at(static_cast<std::size_t>(slot));
  return shards[r.shard]->column<int32_t>(shard::kAgentId)[r.agent];
}

uint8_t AgentBatch::difficulty(int slot) const {
  const TargetRef& r = refs.at(static_cast<std::size_t>(slot));
  return shards[r.shard]->column<uint8_t>(shard::kAgentDifficulty)[r.agent];
}

BatchReader::BatchReader(std::vector<std::string> shard_paths, int batch_size, Verify verify)
    : paths_(std::move(shard_paths)), batch_size_(batch_size), verify_(verify) {
  if (batch_size <= 0 || (batch_size & (batch_size - 1)) != 0)
    throw Error("--batch: " + std::to_string(batch_size) + " is not a power of two");
}

bool BatchReader::advance_shard() {
  while (next_path_ < paths_.size()) {
    const std::size_t i = next_path_++;
    current_ = Shard::open(paths_[i], verify_);
    if (i < fingerprints_.size() && shard_fingerprint(*current_) != fingerprints_[i])
      fail(paths_[i], "changed while the run read the data: its checksums differ from the ones verified at the start");
    targets_ = current_->target_agents();
    next_target_ = 0;
    if (!targets_.empty()) return true;
  }
  current_.reset();
  return false;
}

bool BatchReader::next(AgentBatch& out) {
  if (out.capacity() != batch_size_) throw Error("internal: batch capacity differs from the reader's batch size");
  out.clear();
  while (out.size() < out.capacity()) {
    if (!current_ || next_target_ == targets_.size()) {
      if (!advance_shard()) break;
    }
    out.push(current_, targets_[next_target_++]);
  }
  return out.size() > 0;
}

}  // namespace trajrobust
