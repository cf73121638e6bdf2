// MotionChallengeSubmission { 1 scenario_predictions: ChallengeScenarioPredictions {
//   1 scenario_id, 2 single_predictions: PredictionSet { 1 predictions: SingleObjectPrediction {
//     1 object_id, 2 trajectories: ScoredTrajectory { 1 trajectory: Trajectory { 2 center_x, 3 center_y },
//     2 confidence } } }, 3 joint_prediction } }
// and the tar format (POSIX ustar) of a .tar.gz, read with zlib.
#include "datasets/womd/submission.h"

#include <glob.h>
#include <zlib.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "datasets/womd/protowire.h"
#include "trajrobust/error.h"

namespace trajrobust::womd {

namespace {

using pb::Field;
using pb::Reader;

PredictedTrajectory scored_trajectory(const Field& f) {
  PredictedTrajectory t;
  Reader r(f);
  Field g;
  while (r.next(g)) {
    if (g.number == 2) {
      t.confidence = g.as_float();
    } else if (g.number == 1) {
      Reader tr(g);
      Field h;
      while (tr.next(h)) {
        if (h.number == 2) pb::for_each_repeated<float>(h, [&](float v) { t.x.push_back(v); });
        else if (h.number == 3) pb::for_each_repeated<float>(h, [&](float v) { t.y.push_back(v); });
      }
    }
  }
  return t;
}

ObjectPrediction object_prediction(const Field& f) {
  ObjectPrediction o;
  Reader r(f);
  Field g;
  while (r.next(g)) {
    if (g.number == 1) o.object_id = static_cast<int32_t>(g.as_int());
    else if (g.number == 2 && ++o.trajectory_count <= kKeptTrajectories) o.trajectories.push_back(scored_trajectory(g));
  }
  return o;
}

std::vector<uint8_t> read_bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw Error(path + ": cannot open");
  std::vector<uint8_t> b((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  if (f.bad()) throw Error(path + ": read error");
  return b;
}

bool ends_with(const std::string& s, const char* tail) {
  const std::size_t n = std::strlen(tail);
  return s.size() >= n && s.compare(s.size() - n, n, tail) == 0;
}

// A .tar.gz's regular members, decompressed in memory.
std::vector<std::pair<std::string, std::vector<uint8_t>>> untar_gz(const std::string& path) {
  gzFile gz = gzopen(path.c_str(), "rb");
  if (!gz) throw Error(path + ": cannot open");
  std::vector<uint8_t> tar;
  uint8_t buf[1 << 16];
  int n = 0;
  while ((n = gzread(gz, buf, sizeof buf)) > 0) tar.insert(tar.end(), buf, buf + n);
  int err = 0;
  const char* msg = gzerror(gz, &err);
  const std::string what = err != Z_OK && err != Z_STREAM_END ? msg : "";
  gzclose(gz);
  if (n < 0 || !what.empty()) throw Error(path + ": not a valid gzip stream (" + what + ")");
  std::vector<std::pair<std::string, std::vector<uint8_t>>> members;
  for (std::size_t off = 0; off + 512 <= tar.size();) {
    const uint8_t* h = tar.data() + off;
    if (std::all_of(h, h + 512, [](uint8_t c) { return c == 0; })) break;  // the end-of-archive blocks
    unsigned sum = 0;
    for (int i = 0; i < 512; ++i) sum += (i >= 148 && i < 156) ? ' ' : h[i];
    const unsigned recorded = static_cast<unsigned>(std::strtoul(std::string(reinterpret_cast<const char*>(h + 148), 8).c_str(), nullptr, 8));
    if (sum != recorded) throw Error(path + ": not a tar archive (bad header checksum at byte " + std::to_string(off) + ")");
    const std::string name(reinterpret_cast<const char*>(h), strnlen(reinterpret_cast<const char*>(h), 100));
    const std::string prefix(reinterpret_cast<const char*>(h + 345), strnlen(reinterpret_cast<const char*>(h + 345), 155));
    const uint64_t size = std::strtoull(std::string(reinterpret_cast<const char*>(h + 124), 12).c_str(), nullptr, 8);
    const char type = static_cast<char>(h[156]);
    off += 512;
    if (off + size > tar.size()) throw Error(path + ": truncated tar member '" + name + "'");
    if (type == '0' || type == '\0') members.emplace_back(prefix.empty() ? name : prefix + "/" + name,
                                                          std::vector<uint8_t>(tar.begin() + static_cast<std::ptrdiff_t>(off),
                                                                               tar.begin() + static_cast<std::ptrdiff_t>(off + size)));
    off += (size + 511) / 512 * 512;
  }
  std::sort(members.begin(), members.end());
  return members;
}

void append(std::vector<ScenarioPrediction>& out, std::vector<ScenarioPrediction> more) {
  out.insert(out.end(), std::make_move_iterator(more.begin()), std::make_move_iterator(more.end()));
}

}  // namespace

std::vector<ScenarioPrediction> decode_submission(const uint8_t* data, std::size_t size, const std::string& where) {
  std::vector<ScenarioPrediction> out;
  try {
    Reader r(data, size);
    Field f;
    bool any = false;
    while (r.next(f)) {
      any = true;
      if (f.number != 1) continue;  // account, method, authors, ...: not needed to score
      ScenarioPrediction sp;
      sp.file = where;
      Reader c(f);
      Field g;
      while (c.next(g)) {
        if (g.number == 1) {
          sp.scenario_id = g.as_string();
        } else if (g.number == 2) {
          Reader set(g);
          Field h;
          while (set.next(h))
            if (h.number == 1) sp.objects.push_back(object_prediction(h));
        } else if (g.number == 3) {
          throw Error(where + ": scenario " + sp.scenario_id +
                      " holds a joint (interaction challenge) prediction; only single-object motion predictions are scored");
        }
      }
      out.push_back(std::move(sp));
    }
    if (!any && size > 0) throw Error(where + ": not a motion submission");
  } catch (const pb::DecodeError& e) {
    throw Error(where + ": not a valid MotionChallengeSubmission (" + e.what() + ")");
  }
  return out;
}

std::vector<ScenarioPrediction> read_submission(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  std::vector<ScenarioPrediction> out;
  if (fs::is_directory(path, ec)) {
    std::vector<std::string> files;
    for (const auto& e : fs::directory_iterator(path, ec))
      if (e.is_regular_file()) files.push_back(e.path().string());
    if (ec) throw Error(path + ": cannot list: " + ec.message());
    std::sort(files.begin(), files.end());
    if (files.empty()) throw Error(path + ": no files in the folder");
    for (const auto& f : files) append(out, read_submission(f));
    return out;
  }
  if (fs::is_regular_file(path, ec)) {
    if (ends_with(path, ".tar.gz") || ends_with(path, ".tgz")) {
      const auto members = untar_gz(path);
      if (members.empty()) throw Error(path + ": the archive holds no files");
      for (const auto& [name, bytes] : members) append(out, decode_submission(bytes.data(), bytes.size(), path + ":" + name));
      return out;
    }
    const auto bytes = read_bytes(path);
    return decode_submission(bytes.data(), bytes.size(), path);
  }
  if (path.find_first_of("*?[") != std::string::npos) {
    glob_t g{};
    const int rc = ::glob(path.c_str(), 0, nullptr, &g);
    std::vector<std::string> files;
    if (rc == 0)
      for (std::size_t i = 0; i < g.gl_pathc; ++i) files.emplace_back(g.gl_pathv[i]);
    globfree(&g);
    if (files.empty()) throw Error(path + ": no file matches");
    for (const auto& f : files) append(out, read_submission(f));
    return out;
  }
  throw Error(path + ": no such file or folder");
}

}  // namespace trajrobust::womd
