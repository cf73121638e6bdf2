// Agent-centric batches: the one unit every stage after the shards takes and
// returns. A batch holds a fixed, power-of-two number of target agents (tracks
// to predict) gathered across scenes and shards, as flat column arrays plus a
// slot mask, with a reference back to each target's scene for the context
// (other agents, map) that models read in place from the mapped shard.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "trajrobust/aligned.h"
#include "trajrobust/shard.h"

namespace trajrobust {

inline constexpr int kDefaultBatchSize = 64;

struct TargetRef {
  uint32_t shard = 0;  // index into AgentBatch::shards
  uint32_t scene = 0;  // scene index within the shard
  uint32_t agent = 0;  // shard-global agent row
};

class AgentBatch {
 public:
  explicit AgentBatch(int capacity = kDefaultBatchSize);

  int capacity() const { return capacity_; }
  int size() const { return size_; }  // filled slots; slots [size, capacity) are padding
  void clear();

  // Per target: [capacity].
  AlignedVector<uint8_t> slot_valid;  // 1 for a filled slot
  AlignedVector<uint8_t> type;        // AgentType
  AlignedVector<float> width, length, height;
  // Per target and step, row-major [capacity][kSteps]: history, current and future ground truth.
  AlignedVector<float> x, y, z, heading, vx, vy;
  AlignedVector<uint8_t> valid;

  std::vector<TargetRef> refs;                          // [size]
  std::vector<std::shared_ptr<const Shard>> shards;     // the shards the targets come from

  std::size_t at(int slot, int step) const { return static_cast<std::size_t>(slot) * kSteps + step; }
  SceneView scene(int slot) const;
  std::string_view scenario_id(int slot) const { return scene(slot).scenario_id(); }
  int32_t agent_id(int slot) const;
  uint8_t difficulty(int slot) const;

  // Appends one target; the caller guarantees size() < capacity().
  void push(const std::shared_ptr<const Shard>& shard, uint32_t agent);

 private:
  int capacity_;
  int size_ = 0;
};

// Streams every track to predict of a list of shards, in file order, as batches.
// At most one shard is mapped at a time besides those the current batch refers to,
// so memory stays flat whatever the dataset size.
class BatchReader {
 public:
  BatchReader(std::vector<std::string> shard_paths, int batch_size = kDefaultBatchSize,
              Verify verify = Verify::kStructure);
  // Each shard, when opened, must have this shard_fingerprint (the one verified
  // before the run): a shard replaced since is an Error naming it.
  void expect_fingerprints(std::vector<uint32_t> fingerprints) { fingerprints_ = std::move(fingerprints); }
  // Fills `out` with the next batch; false when every target has been handed out.
  bool next(AgentBatch& out);
  int batch_size() const { return batch_size_; }

 private:
  bool advance_shard();

  std::vector<std::string> paths_;
  std::vector<uint32_t> fingerprints_;
  int batch_size_;
  Verify verify_;
  std::size_t next_path_ = 0;
  std::shared_ptr<const Shard> current_;
  std::vector<uint32_t> targets_;
  std::size_t next_target_ = 0;
};

}  // namespace trajrobust
