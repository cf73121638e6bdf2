// The Cluster of an MPI job (include/trajrobust/mpi_cluster.h): MPI_COMM_WORLD,
// called from the command's main thread only (MPI_THREAD_FUNNELED; TBB's
// workers never touch MPI). Large messages go in pieces of at most 1 GiB,
// since MPI's counts are ints.
#include "trajrobust/mpi_cluster.h"

#include <mpi.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <thread>

#include "trajrobust/cluster.h"

namespace trajrobust {

namespace {

constexpr std::size_t kPiece = std::size_t{1} << 30;
constexpr int kGatherTag = 7;

class MpiCluster final : public Cluster {
 public:
  MpiCluster() {
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
  }
  ~MpiCluster() override {
    int finalized = 0;
    MPI_Finalized(&finalized);
    if (!finalized) MPI_Finalize();
  }
  int rank() const override { return rank_; }
  int size() const override { return size_; }
  std::string host() const override {
    char name[MPI_MAX_PROCESSOR_NAME] = {};
    int n = 0;
    MPI_Get_processor_name(name, &n);
    return std::string(name, static_cast<std::size_t>(n));
  }

  std::vector<std::string> all_gather(const std::string& mine) override {
    if (mine.size() > kPiece) throw Error("MPI: a start-up message of " + std::to_string(mine.size()) + " bytes");
    const int n = static_cast<int>(mine.size());
    std::vector<int> sizes(static_cast<std::size_t>(size_)), offsets(static_cast<std::size_t>(size_));
    MPI_Allgather(&n, 1, MPI_INT, sizes.data(), 1, MPI_INT, MPI_COMM_WORLD);
    long total = 0;
    for (int r = 0; r < size_; ++r) {
      offsets[r] = static_cast<int>(total);
      total += sizes[r];
    }
    if (total > static_cast<long>(kPiece)) throw Error("MPI: start-up messages of " + std::to_string(total) + " bytes");
    std::string all(static_cast<std::size_t>(total), '\0');
    MPI_Allgatherv(mine.data(), n, MPI_CHAR, all.data(), sizes.data(), offsets.data(), MPI_CHAR, MPI_COMM_WORLD);
    sent_ += mine.size() * static_cast<uint64_t>(size_ - 1);
    std::vector<std::string> out;
    for (int r = 0; r < size_; ++r) out.push_back(all.substr(static_cast<std::size_t>(offsets[r]), static_cast<std::size_t>(sizes[r])));
    return out;
  }

  std::vector<std::string> gather(const std::string& mine) override {
    if (rank_ != 0) {
      const uint64_t n = mine.size();
      MPI_Send(&n, 1, MPI_UINT64_T, 0, kGatherTag, MPI_COMM_WORLD);
      for (std::size_t at = 0; at < mine.size(); at += kPiece)
        MPI_Send(mine.data() + at, static_cast<int>(std::min(kPiece, mine.size() - at)), MPI_CHAR, 0, kGatherTag,
                 MPI_COMM_WORLD);
      sent_ += sizeof n + mine.size();
      return {};
    }
    std::vector<std::string> out(static_cast<std::size_t>(size_));
    out[0] = mine;
    for (int r = 1; r < size_; ++r) {  // in rank order: the result never depends on who finished first
      uint64_t n = 0;
      MPI_Recv(&n, 1, MPI_UINT64_T, r, kGatherTag, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
      std::string& s = out[static_cast<std::size_t>(r)];
      s.resize(static_cast<std::size_t>(n));
      for (std::size_t at = 0; at < s.size(); at += kPiece)
        MPI_Recv(s.data() + at, static_cast<int>(std::min(kPiece, s.size() - at)), MPI_CHAR, r, kGatherTag,
                 MPI_COMM_WORLD, MPI_STATUS_IGNORE);
    }
    return out;
  }

  std::string broadcast(const std::string& value) override {
    uint64_t n = value.size();
    MPI_Bcast(&n, 1, MPI_UINT64_T, 0, MPI_COMM_WORLD);
    return broadcast_bytes(value, n);
  }

  std::string broadcast_idle(const std::string& value) override {
    // Only the length waits asleep: once it is here, the bytes follow at once.
    uint64_t n = value.size();
    MPI_Request request;
    MPI_Ibcast(&n, 1, MPI_UINT64_T, 0, MPI_COMM_WORLD, &request);
    for (int done = 0;;) {
      MPI_Test(&request, &done, MPI_STATUS_IGNORE);
      if (done) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return broadcast_bytes(value, n);
  }

  void barrier() override { MPI_Barrier(MPI_COMM_WORLD); }
  [[noreturn]] void abort(int code) override {
    MPI_Abort(MPI_COMM_WORLD, code);
    std::_Exit(code);
  }
  uint64_t bytes_sent() const override { return sent_; }

 private:
  // A broadcast's `n` bytes, once every rank knows n.
  std::string broadcast_bytes(const std::string& value, uint64_t n) {
    std::string s = rank_ == 0 ? value : std::string(static_cast<std::size_t>(n), '\0');
    for (std::size_t at = 0; at < s.size(); at += kPiece)
      MPI_Bcast(s.data() + at, static_cast<int>(std::min(kPiece, s.size() - at)), MPI_CHAR, 0, MPI_COMM_WORLD);
    if (rank_ == 0) sent_ += (sizeof n + s.size()) * static_cast<uint64_t>(size_ - 1);
    return s;
  }

  int rank_ = 0, size_ = 1;
  uint64_t sent_ = 0;
};

// Variables the launchers set in every rank's environment: mpirun (Open MPI),
// and srun through PMIx or PMI-2.
bool launched() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_SIZE"})
    if (const char* s = std::getenv(v); s != nullptr && *s != '\0') return true;
  return false;
}

}  // namespace

bool start_mpi_if_launched(int* argc, char*** argv) {
  if (!launched()) return false;
  int provided = 0;
  if (MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS) return false;
  install_cluster(std::make_unique<MpiCluster>());
  return true;
}

void finish_mpi() { install_cluster(nullptr); }

}  // namespace trajrobust
