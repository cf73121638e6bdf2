// The reducer: per-trajectory metrics of every (model, perturbation) pair in,
// averages, deltas, percentiles and density histograms out. Results depend
// only on the set of trajectories, not on the order they arrive in, so partial
// reductions of disjoint shard sets merge into exactly the result of one run.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "trajrobust/metrics.h"

namespace trajrobust {

class CellStore;  // src/reducer/cell_store.h

struct TrajectoryKey {
  std::string scenario_id;
  int32_t agent_id = 0;
  uint8_t type = 0;
  uint8_t trajectory_type = kUnclassified;  // classify_track of the ground truth (waymo_metrics.h)
};

struct ReducerOptions {
  double bin_width = 0.05;  // metres, density histograms of the per-trajectory delta
  double hist_lo = -2.0, hist_hi = 2.0;
  // Per-trajectory cells held in memory; past this they spill to an unlinked
  // file in `spill_dir` (empty: $TMPDIR, else /tmp). Outputs are the same bytes.
  std::size_t memory_budget = std::size_t{4} << 20;
  std::string spill_dir;
};

struct ReducerColumn {
  std::string name;
  uint32_t bits = 0;  // a model's InputBits used, or a perturbation's InputBits touched
};

// The distribution of per-trajectory changes (docs/metrics.md), the one
// definition the sweep and the study use: numpy-style linear percentiles, the
// share improved (a change below -kNoChangeTolerance), and a histogram of bins
// [lo + i w, lo + (i+1) w) with under- and overflow counts.
// A per-trajectory change smaller than this (0.1 mm) is float rounding, not an
// improvement: the frame transform and its inverse round differently.
inline constexpr double kNoChangeTolerance = 1e-4;
struct DeltaStats {
  std::size_t count = 0, improved = 0, underflow = 0, overflow = 0;
  double median = 0, p25 = 0, p75 = 0, share_improved = 0;  // NaN without values
  std::vector<uint64_t> counts;                              // histogram_bins(options) bins
};
// Throws Error for a bin width that is not positive or wider than the range.
void check_histogram(const ReducerOptions& options);
int histogram_bins(const ReducerOptions& options);
DeltaStats delta_stats(const std::vector<double>& deltas, const ReducerOptions& options);
// One histogram in histograms.csv's layout (docs/outputs.md): the `prefix`
// fields then bin_lo, bin_hi, count for the underflow, every bin and the overflow.
std::string histogram_csv_rows(const std::vector<std::string>& prefix, const ReducerOptions& options, uint64_t underflow,
                               const std::vector<uint64_t>& counts, uint64_t overflow);
// per_trajectory.csv's columns, in order (docs/outputs.md); readers find them by name.
const std::vector<std::string>& per_trajectory_columns();
// numpy's default ("linear") percentile of sorted values; NaN when empty.
double percentile(const std::vector<double>& sorted, double q);

// The rendered outputs of a run (docs/outputs.md), as file contents.
struct RunOutputs {
  std::string summary_json, per_trajectory_csv, histograms_csv, table_md;
};

class Reducer {
 public:
  // perturbations[0] must be "original": every delta is against it.
  Reducer(std::vector<ReducerColumn> models, std::vector<ReducerColumn> perturbations, ReducerOptions options = {});
  Reducer(Reducer&&) noexcept;
  Reducer& operator=(Reducer&&) noexcept;
  ~Reducer();

  // metrics: [model][perturbation], models.size() * perturbations.size() entries.
  void add(TrajectoryKey key, std::span<const TrajectoryMetrics> metrics);
  // Appends another reducer's trajectories (same models, perturbations and options).
  void merge(const Reducer& other);
  // A partial reduction as bytes, for another process of the same build to
  // merge (a distributed sweep's ranks send theirs to rank 0), and back.
  // from_bytes throws Error naming `where` when the bytes are not one.
  std::string to_bytes() const;
  static Reducer from_bytes(const std::string& bytes, const std::string& where);
  // Adds another reducer's models, for the same trajectories and perturbations
  // (an external model's scores beside the built-in models'), joined by
  // (scenario, agent). Throws Error when the trajectories or columns differ.
  void add_models(const Reducer& other);

  std::size_t size() const { return keys_.size(); }
  // Whether the cells went to the spill file (ReducerOptions::memory_budget).
  bool spilled() const;
  const std::vector<ReducerColumn>& models() const { return models_; }
  const std::vector<ReducerColumn>& perturbations() const { return perts_; }
  int histogram_bins() const;

  // `config_json` (a JSON object) is copied into summary.json as "config".
  // Without `with_per_trajectory`, per_trajectory_csv stays empty: a large run
  // streams it with write_per_trajectory_csv instead of holding it.
  RunOutputs render(const std::string& config_json, bool with_per_trajectory = true) const;
  // per_trajectory.csv's bytes, exactly render()'s, handed to `sink` in pieces.
  void write_per_trajectory_csv(const std::function<void(const std::string&)>& sink) const;

 private:
  // A trajectory's key, its scenario id interned (a scenario's targets arrive together).
  struct Key {
    uint32_t scenario = 0;
    int32_t agent_id = 0;
    uint8_t type = 0, trajectory_type = 0;
  };
  struct Order;  // the canonical order and its inverse
  uint32_t intern(const std::string& scenario_id);
  const std::string& scenario(const Key& k) const { return scenarios_[k.scenario]; }
  Order canonical_order() const;
  // Cell (model, pert) of every trajectory, in canonical order.
  std::vector<TrajectoryMetrics> column(std::size_t model, std::size_t pert, const Order& order) const;
  // fn(model, pert, original, perturbed) for every pair, model-major, both
  // columns in canonical order (for the original itself, perturbed is original).
  using PairFn = std::function<void(std::size_t, std::size_t, const std::vector<TrajectoryMetrics>&,
                                    const std::vector<TrajectoryMetrics>&)>;
  void for_each_pair(const Order& order, const PairFn& fn) const;
  void write_per_trajectory_csv(const Order& order, const std::function<void(const std::string&)>& sink) const;

  std::vector<ReducerColumn> models_, perts_;
  ReducerOptions options_;
  std::vector<std::string> scenarios_;
  std::vector<Key> keys_;
  std::unique_ptr<CellStore> cells_;  // a row of models x perturbations cells per key
};

}  // namespace trajrobust
