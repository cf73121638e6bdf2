// The reducer's per-trajectory cells: rows of `row_cells` TrajectoryMetrics,
// one row per trajectory in the order they were added. Up to a memory budget
// they stay in memory; past it they are appended to an unlinked temporary file
// (DuckDB-style spilling), so a sweep's memory does not grow with the dataset.
// Readers get the same cells either way: a scan in row order, or one row.
#pragma once

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "trajrobust/metrics.h"

namespace trajrobust {

class CellStore {
 public:
  // `budget_bytes`: cells held in memory before they go to a file in `spill_dir`.
  CellStore(std::size_t row_cells, std::size_t budget_bytes, std::string spill_dir);
  CellStore(const CellStore&) = delete;
  CellStore& operator=(const CellStore&) = delete;
  ~CellStore();

  std::size_t row_cells() const { return row_cells_; }
  bool spilled() const { return fd_ >= 0; }

  // Throws Error naming the spill directory when the file cannot take the rows;
  // the store is then unusable (every later call throws), never silently short.
  void append(const TrajectoryMetrics* rows, std::size_t n_rows);
  // Every row in order, handed to `fn(first_row, cells, n_rows)` a block at a time.
  void scan(const std::function<void(std::size_t, const TrajectoryMetrics*, std::size_t)>& fn) const;
  // Row `row`'s cells into out[0, row_cells).
  void read_row(std::size_t row, TrajectoryMetrics* out) const;

 private:
  void spill();
  void check_usable() const;  // throws after a failed spill

  std::size_t row_cells_, budget_bytes_;
  std::string spill_dir_;
  std::vector<TrajectoryMetrics> mem_;  // the rows after disk_rows_
  std::size_t disk_rows_ = 0;
  int fd_ = -1;
  bool failed_ = false;  // a spill failed: every later use throws
};

}  // namespace trajrobust
