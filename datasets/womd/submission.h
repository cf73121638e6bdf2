// Waymo's motion-prediction submission format (motion_submission.proto's
// MotionChallengeSubmission), read from the wire with the public field
// numbers: one serialized submission file, a folder or glob of the sharded
// files a submission is made of, or the .tar.gz Waymo's instructions make.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace trajrobust::womd {

struct PredictedTrajectory {
  float confidence = 0;
  std::vector<float> x, y;  // 16 points (steps 15, 20, ..., 90) or 80 (steps 11 ... 90)
};

// A submission may hold any number of trajectories per object; the decoder keeps
// the first kKeptTrajectories (the challenge allows 6) and counts them all, so a
// hostile file cannot make it hold millions.
inline constexpr std::size_t kKeptTrajectories = 16;
struct ObjectPrediction {
  int32_t object_id = 0;
  std::vector<PredictedTrajectory> trajectories;  // the first kKeptTrajectories
  uint64_t trajectory_count = 0;                  // every one in the file
};

struct ScenarioPrediction {
  std::string scenario_id;
  std::string file;  // where it was read (a path, or ARCHIVE:MEMBER)
  std::vector<ObjectPrediction> objects;
};

// One serialized MotionChallengeSubmission's scenarios. `where` names it in
// errors. Throws Error("WHERE: ...") for bytes that are not a motion
// submission (a joint, interaction-challenge prediction included).
std::vector<ScenarioPrediction> decode_submission(const uint8_t* data, std::size_t size, const std::string& where);

// Every scenario of the submission at `path`: a file (a .tar.gz is unpacked
// in memory and each regular member decoded), a folder (each regular file in
// name order) or a glob pattern. Throws Error naming the file.
std::vector<ScenarioPrediction> read_submission(const std::string& path);

}  // namespace trajrobust::womd
