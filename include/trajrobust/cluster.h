// The job a command runs in: one process, or the ranks of an MPI job started
// by mpirun or srun (docs/distributed.md). The core sees only this interface;
// the MPI implementation is the library trajrobust_mpi
// (src/cluster/mpi_cluster.cpp), which the program installs at start-up when a
// launcher started it. TBB runs inside a rank, MPI only between ranks, and only
// a command's main thread calls into a Cluster.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "trajrobust/error.h"

namespace trajrobust {

class Cluster {
 public:
  virtual ~Cluster() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;
  virtual std::string host() const = 0;
  bool root() const { return rank() == 0; }
  bool distributed() const { return size() > 1; }

  // Every rank's `mine`, in rank order, on every rank (small messages: digests, status).
  virtual std::vector<std::string> all_gather(const std::string& mine) = 0;
  // Every rank's `mine`, in rank order, on rank 0 (empty elsewhere); any size.
  virtual std::vector<std::string> gather(const std::string& mine) = 0;
  // Rank 0's `value`, on every rank.
  virtual std::string broadcast(const std::string& value) = 0;
  // The same, but the other ranks wait for it asleep (polling a few times a
  // second) rather than spinning on a core: for waits as long as training.
  virtual std::string broadcast_idle(const std::string& value) = 0;
  virtual void barrier() = 0;
  // Ends every rank of the job now, with `code` (after this rank printed why).
  [[noreturn]] virtual void abort(int code) = 0;
  // Bytes this rank has sent so far.
  virtual uint64_t bytes_sent() const = 0;

  // The inputs every rank must share were compared (agree_on_inputs): from
  // here on a failure is one rank's own, and ends the job.
  bool agreed() const { return agreed_; }
  void set_agreed() { agreed_ = true; }

 private:
  bool agreed_ = false;
};

// The process's job: a single process unless install_cluster() gave it another
// (null: a single process again).
Cluster& cluster();
void install_cluster(std::unique_ptr<Cluster> c);

// A failure every rank knows of (a usage error or refused inputs): rank 0
// reports it, once, and every rank exits with `exit_code`.
class JobError : public Error {
 public:
  JobError(const std::string& what, int exit_code) : Error(what), exit_code_(exit_code) {}
  int exit_code() const { return exit_code_; }

 private:
  int exit_code_;
};

// What a rank must share with rank 0 before any work starts, each part a
// digest and a description for the error.
struct InputDigest {
  std::string what;    // "build", "dataset", "weights", "command"
  std::string digest;  // compared byte for byte
  std::string detail;  // said in the error ("3 shards, fingerprint ...")
};

// The start-up exchange of a distributed command, on every rank: `error` is
// this rank's failure so far ("" if none; `usage` when it is a usage error),
// `inputs` its digests. Throws JobError on every rank if any rank failed
// (the lowest such rank is named) or any rank's inputs differ from rank 0's;
// otherwise marks the cluster agreed. A single process only marks it.
void agree_on_inputs(const std::string& error, bool usage, const std::vector<InputDigest>& inputs);

// The digest of the running program's own file (/proc/self/exe): two ranks
// run the same build only if they run the same bytes.
InputDigest build_digest();

// The shards' assignment to ranks: balanced by target count (the largest
// shard first to the least loaded rank, ties to the lower rank and the earlier
// shard), each rank's shards in list order. Depends only on the counts and K.
std::vector<std::vector<std::size_t>> plan_shards(const std::vector<uint64_t>& targets, int ranks);

}  // namespace trajrobust
