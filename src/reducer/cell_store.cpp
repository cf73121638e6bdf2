#include "cell_store.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <type_traits>
#include <utility>

#include "trajrobust/error.h"

namespace trajrobust {

namespace {

static_assert(std::is_trivially_copyable_v<TrajectoryMetrics>);
constexpr std::size_t kScanBytes = 1 << 20;  // a scan's read block
constexpr std::size_t kReserveAtMost = std::size_t{64} << 20;  // larger budgets grow as needed

// `err`: the errno of the failed call, 0 when it moved no bytes, -1 for no call.
std::string spill_error(const std::string& dir, const char* what, int err = -1) {
  const std::string head = "the reducer's spill file in " + dir + ": " + what;
  if (err < 0) return head;
  return head + ": " + (err ? std::strerror(err) : "no bytes moved");
}

}  // namespace

CellStore::CellStore(std::size_t row_cells, std::size_t budget_bytes, std::string spill_dir)
    : row_cells_(row_cells), budget_bytes_(budget_bytes), spill_dir_(std::move(spill_dir)) {}

CellStore::~CellStore() {
  if (fd_ >= 0) ::close(fd_);
}

// The memory rows are one allocation of the budget's size, reserved up front
// (pages count only once written), so it never doubles on the way to the budget.
void CellStore::append(const TrajectoryMetrics* rows, std::size_t n_rows) {
  check_usable();
  if (row_cells_ == 0) return;
  const std::size_t budget_rows = std::max<std::size_t>(1, budget_bytes_ / (row_cells_ * sizeof(TrajectoryMetrics)));
  if (mem_.capacity() == 0 && budget_bytes_ <= kReserveAtMost) mem_.reserve(budget_rows * row_cells_);
  while (n_rows > 0) {
    const std::size_t held = mem_.size() / row_cells_;
    if (held >= budget_rows) {
      spill();
      continue;
    }
    const std::size_t take = std::min(n_rows, budget_rows - held);
    mem_.insert(mem_.end(), rows, rows + take * row_cells_);
    rows += take * row_cells_;
    n_rows -= take;
  }
}

// The in-memory rows go to the end of the file, which is opened unlinked the
// first time: it vanishes with the process however that ends.
void CellStore::spill() {
  if (fd_ < 0) {
    fd_ = ::open(spill_dir_.c_str(), O_TMPFILE | O_RDWR | O_CLOEXEC, 0600);
    if (fd_ < 0) {  // a file system without O_TMPFILE
      std::string name = spill_dir_ + "/trajrobust-reducer-XXXXXX";
      fd_ = ::mkostemp(name.data(), O_CLOEXEC);
      if (fd_ < 0) {
        failed_ = true;
        throw Error(spill_error(spill_dir_, "cannot create it", errno));
      }
      ::unlink(name.c_str());
    }
  }
  const char* p = reinterpret_cast<const char*>(mem_.data());
  std::size_t left = mem_.size() * sizeof(TrajectoryMetrics);
  off_t at = static_cast<off_t>(disk_rows_ * row_cells_ * sizeof(TrajectoryMetrics));
  while (left > 0) {
    const ssize_t n = ::pwrite(fd_, p, left, at);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = n < 0 ? errno : 0;
      failed_ = true;  // the rows in memory and on disk no longer make the whole
      throw Error(spill_error(spill_dir_, "cannot write it", err));
    }
    p += n;
    at += n;
    left -= static_cast<std::size_t>(n);
  }
  disk_rows_ += mem_.size() / row_cells_;
  mem_.clear();
}

namespace {

void read_exactly(int fd, char* p, std::size_t size, off_t at, const std::string& dir) {
  while (size > 0) {
    const ssize_t n = ::pread(fd, p, size, at);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw Error(spill_error(dir, "cannot read it back", n < 0 ? errno : 0));
    p += n;
    at += n;
    size -= static_cast<std::size_t>(n);
  }
}

}  // namespace

void CellStore::check_usable() const {
  if (failed_) throw Error(spill_error(spill_dir_, "an earlier write failed, so its cells are incomplete"));
}

void CellStore::scan(const std::function<void(std::size_t, const TrajectoryMetrics*, std::size_t)>& fn) const {
  check_usable();
  const std::size_t row_bytes = row_cells_ * sizeof(TrajectoryMetrics);
  if (row_bytes == 0) return;
  if (disk_rows_ > 0) {
    const std::size_t block = std::max<std::size_t>(1, kScanBytes / row_bytes);
    std::vector<TrajectoryMetrics> buf(block * row_cells_);
    for (std::size_t first = 0; first < disk_rows_; first += block) {
      const std::size_t n = std::min(block, disk_rows_ - first);
      read_exactly(fd_, reinterpret_cast<char*>(buf.data()), n * row_bytes, static_cast<off_t>(first * row_bytes), spill_dir_);
      fn(first, buf.data(), n);
    }
  }
  if (!mem_.empty()) fn(disk_rows_, mem_.data(), mem_.size() / row_cells_);
}

void CellStore::read_row(std::size_t row, TrajectoryMetrics* out) const {
  check_usable();
  if (row >= disk_rows_) {
    std::copy_n(mem_.begin() + static_cast<std::ptrdiff_t>((row - disk_rows_) * row_cells_), row_cells_, out);
    return;
  }
  const std::size_t row_bytes = row_cells_ * sizeof(TrajectoryMetrics);
  read_exactly(fd_, reinterpret_cast<char*>(out), row_bytes, static_cast<off_t>(row * row_bytes), spill_dir_);
}

}  // namespace trajrobust
