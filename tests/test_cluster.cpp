// The job's pieces that need no MPI: the shard plan and a single process's
// agreement (tests/test_mpi.cpp runs the program under mpirun).
#include <gtest/gtest.h>

#include <numeric>

#include "trajrobust/cluster.h"

namespace trajrobust {
namespace {

TEST(Cluster, APlanGivesEveryShardToOneRankBalancedByTargets) {
  const std::vector<uint64_t> targets = {40, 8, 40, 40, 8, 0, 16};
  for (int k = 1; k <= 9; ++k) {
    const auto plan = plan_shards(targets, k);
    ASSERT_EQ(plan.size(), static_cast<std::size_t>(k));
    std::vector<int> seen(targets.size(), 0);
    uint64_t most = 0, least = UINT64_MAX;
    for (const auto& p : plan) {
      EXPECT_TRUE(std::is_sorted(p.begin(), p.end())) << "a rank's shards keep their list order";
      uint64_t load = 0;
      for (std::size_t s : p) {
        ++seen[s];
        load += targets[s];
      }
      most = std::max(most, load);
      least = std::min(least, load);
    }
    for (int n : seen) EXPECT_EQ(n, 1) << k << " ranks";
    // Largest first to the least loaded: no rank carries more than the ideal share plus the largest shard.
    const uint64_t total = std::accumulate(targets.begin(), targets.end(), uint64_t{0});
    EXPECT_LE(most, total / k + 40) << k;
    EXPECT_EQ(plan, plan_shards(targets, k)) << "the plan depends on the counts and K only";
  }
  // By hand: three ranks take the three 40s, then 16, 8, 8 and 0 go to the least loaded, lowest rank first.
  const std::vector<std::vector<std::size_t>> three = {{0, 6}, {1, 2, 5}, {3, 4}};
  EXPECT_EQ(plan_shards(targets, 3), three);
  EXPECT_THROW(plan_shards(targets, 0), Error);
}

TEST(Cluster, OneProcessIsRankZeroOfOneAndAgreesWithItself) {
  Cluster& c = cluster();
  EXPECT_EQ(c.rank(), 0);
  EXPECT_EQ(c.size(), 1);
  EXPECT_FALSE(c.distributed());
  EXPECT_EQ(c.all_gather("x"), std::vector<std::string>{"x"});
  EXPECT_EQ(c.broadcast("y"), "y");
  agree_on_inputs("", false, {build_digest()});
  EXPECT_TRUE(c.agreed());
  try {
    agree_on_inputs("--batch: 3 is not a power of two", true, {});
    ADD_FAILURE() << "an error was agreed to";
  } catch (const JobError& e) {
    EXPECT_EQ(e.exit_code(), 2);
    EXPECT_STREQ(e.what(), "--batch: 3 is not a power of two");
  }
  const InputDigest b = build_digest();
  EXPECT_EQ(b.what, "build");
  EXPECT_EQ(b.digest, build_digest().digest);
}

}  // namespace
}  // namespace trajrobust
