// Scenes -> columns -> one shard file (docs/shard-format.md).
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "trajrobust/checksum.h"
#include "trajrobust/error.h"
#include "trajrobust/io.h"
#include "trajrobust/shard.h"

namespace trajrobust {

namespace {

using shard::Column;
using shard::kColumns;

// Growing byte buffers, one per column, filled scene by scene.
class ColumnBuilder {
 public:
  // Sizes every buffer for its final row count, then pushes write at a cursor.
  explicit ColumnBuilder(const std::array<uint64_t, shard::kTableCount>& counts) {
    for (int c = 0; c < shard::kColumnCount; ++c) {
      const auto& spec = kColumns[c];
      const uint64_t rows = counts[static_cast<int>(spec.table)] + (spec.offsets ? 1 : 0);
      buffers_[c].resize(rows * static_cast<uint64_t>(spec.inner) * shard::dtype_size(spec.dtype));
    }
  }
  template <class T>
  void push(Column c, T value) {
    std::memcpy(slot(c, sizeof(T)), &value, sizeof(T));
  }
  template <class T, std::size_t N>
  void push_steps(Column c, const std::array<T, N>& values) {
    std::memcpy(slot(c, sizeof(T) * N), values.data(), sizeof(T) * N);
  }
  // Room for n values of T, to fill in place (buffers hold whole rows, so T-aligned).
  template <class T>
  T* take(Column c, std::size_t n) {
    return reinterpret_cast<T*>(slot(c, sizeof(T) * n));
  }
  const std::vector<std::byte>& bytes(int c) const { return buffers_[c]; }
  bool complete() const {
    for (int c = 0; c < shard::kColumnCount; ++c)
      if (cursor_[c] != buffers_[c].size()) return false;
    return true;
  }

 private:
  std::byte* slot(Column c, std::size_t n) {
    if (cursor_[c] + n > buffers_[c].size()) throw Error("internal: shard column overflow");
    std::byte* p = buffers_[c].data() + cursor_[c];
    cursor_[c] += n;
    return p;
  }
  std::array<std::vector<std::byte>, shard::kColumnCount> buffers_;
  std::array<std::size_t, shard::kColumnCount> cursor_{};
};

uint64_t align_up(uint64_t v) { return (v + kColumnAlignment - 1) / kColumnAlignment * kColumnAlignment; }

void check_scene(const Scene& s) {
  const std::string where = "scene '" + s.scenario_id + "'";
  if (s.scenario_id.empty()) throw Error("scene with an empty scenario id");
  if (s.current_step < 0 || s.current_step >= kSteps) fail(where, "current_step out of range");
  if (s.sdc_index < -1 || s.sdc_index >= static_cast<int32_t>(s.agents.size())) fail(where, "sdc_index out of range");
  for (double t : s.timestamps)
    if (!std::isfinite(t)) fail(where, "non-finite timestamp");
  for (const auto& a : s.agents) {
    if (static_cast<int>(a.type) >= kAgentTypeCount) fail(where, "agent " + std::to_string(a.id) + " has an invalid type");
    for (int t = 0; t < kSteps; ++t) {
      if (!a.valid[t]) continue;
      if (!std::isfinite(a.x[t]) || !std::isfinite(a.y[t]) || !std::isfinite(a.z[t]) || !std::isfinite(a.heading[t]) ||
          !std::isfinite(a.vx[t]) || !std::isfinite(a.vy[t]))
        fail(where, "agent " + std::to_string(a.id) + " has a non-finite state at step " + std::to_string(t));
    }
  }
  for (const auto& f : s.map) {
    if (static_cast<int>(f.kind) >= kMapKindCount) fail(where, "map feature " + std::to_string(f.id) + " has an invalid kind");
    for (const auto& p : f.points)
      if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z))
        fail(where, "map feature " + std::to_string(f.id) + " has a non-finite point");
  }
}

}  // namespace

std::vector<std::byte> encode_shard(std::span<const Scene> scenes, const std::string& producer) {
  if (scenes.empty()) throw Error("refusing to write a shard with no scenes");
  std::array<uint64_t, shard::kTableCount> counts{};
  auto& n_agents = counts[static_cast<int>(shard::Table::kAgents)];
  auto& n_features = counts[static_cast<int>(shard::Table::kFeatures)];
  auto& n_points = counts[static_cast<int>(shard::Table::kPoints)];
  auto& n_signals = counts[static_cast<int>(shard::Table::kSignals)];
  auto& n_id_bytes = counts[static_cast<int>(shard::Table::kIdBytes)];
  counts[static_cast<int>(shard::Table::kScenes)] = scenes.size();
  std::array<uint64_t, shard::kTableCount> final_counts = counts;
  for (const Scene& s : scenes) {
    final_counts[static_cast<int>(shard::Table::kAgents)] += s.agents.size();
    final_counts[static_cast<int>(shard::Table::kFeatures)] += s.map.size();
    final_counts[static_cast<int>(shard::Table::kSignals)] += s.signals.size();
    final_counts[static_cast<int>(shard::Table::kIdBytes)] += s.scenario_id.size();
    for (const auto& f : s.map) final_counts[static_cast<int>(shard::Table::kPoints)] += f.points.size();
  }
  ColumnBuilder b(final_counts);

  auto push_u32_offset = [&](Column c, uint64_t v) {
    if (v > UINT32_MAX) throw Error("shard too large: more than 2^32 rows in a table; use fewer scenes per shard");
    b.push<uint32_t>(c, static_cast<uint32_t>(v));
  };
  for (Column c : {shard::kSceneIdOffsets, shard::kSceneAgentOffsets, shard::kSceneFeatureOffsets,
                   shard::kSceneSignalOffsets, shard::kFeaturePointOffsets})
    push_u32_offset(c, 0);

  for (const Scene& s : scenes) {
    check_scene(s);
    for (char ch : s.scenario_id) b.push<uint8_t>(shard::kSceneIdBytes, static_cast<uint8_t>(ch));
    n_id_bytes += s.scenario_id.size();
    push_u32_offset(shard::kSceneIdOffsets, n_id_bytes);
    b.push_steps(shard::kSceneTimestamps, s.timestamps);
    b.push<int32_t>(shard::kSceneCurrentStep, s.current_step);
    b.push<int32_t>(shard::kSceneSdcIndex, s.sdc_index);

    for (const AgentTrack& a : s.agents) {
      b.push<int32_t>(shard::kAgentId, a.id);
      b.push<uint8_t>(shard::kAgentType, static_cast<uint8_t>(a.type));
      b.push<float>(shard::kAgentWidth, a.width);
      b.push<float>(shard::kAgentLength, a.length);
      b.push<float>(shard::kAgentHeight, a.height);
      b.push<uint8_t>(shard::kAgentPredict, a.predict ? 1 : 0);
      b.push<uint8_t>(shard::kAgentDifficulty, a.difficulty);
      b.push_steps(shard::kAgentX, a.x);
      b.push_steps(shard::kAgentY, a.y);
      b.push_steps(shard::kAgentZ, a.z);
      b.push_steps(shard::kAgentHeading, a.heading);
      b.push_steps(shard::kAgentVx, a.vx);
      b.push_steps(shard::kAgentVy, a.vy);
      b.push_steps(shard::kAgentValid, a.valid);
    }
    n_agents += s.agents.size();
    push_u32_offset(shard::kSceneAgentOffsets, n_agents);

    for (const MapFeature& f : s.map) {
      b.push<int64_t>(shard::kFeatureId, f.id);
      b.push<uint8_t>(shard::kFeatureKind, static_cast<uint8_t>(f.kind));
      b.push<uint8_t>(shard::kFeatureSubtype, f.subtype);
      b.push<float>(shard::kFeatureSpeedLimit, f.speed_limit_mph);
      float* px = b.take<float>(shard::kPointX, f.points.size());
      float* py = b.take<float>(shard::kPointY, f.points.size());
      float* pz = b.take<float>(shard::kPointZ, f.points.size());
      for (std::size_t i = 0; i < f.points.size(); ++i) {
        px[i] = f.points[i].x;
        py[i] = f.points[i].y;
        pz[i] = f.points[i].z;
      }
      n_points += f.points.size();
      push_u32_offset(shard::kFeaturePointOffsets, n_points);
    }
    n_features += s.map.size();
    push_u32_offset(shard::kSceneFeatureOffsets, n_features);

    for (const TrafficSignal& g : s.signals) {
      // Resolve the controlled lane to a feature index once, here, so readers never search by id.
      int32_t feature = -1;
      for (std::size_t i = 0; i < s.map.size(); ++i)
        if (s.map[i].kind == MapKind::kLane && s.map[i].id == g.lane_id) {
          feature = static_cast<int32_t>(i);
          break;
        }
      b.push<int64_t>(shard::kSignalLaneId, g.lane_id);
      b.push<int32_t>(shard::kSignalFeature, feature);
      b.push_steps(shard::kSignalState, g.state);
      b.push<float>(shard::kSignalStopX, g.stop_point.x);
      b.push<float>(shard::kSignalStopY, g.stop_point.y);
      b.push<float>(shard::kSignalStopZ, g.stop_point.z);
    }
    n_signals += s.signals.size();
    push_u32_offset(shard::kSceneSignalOffsets, n_signals);
  }

  if (!b.complete() || counts != final_counts) throw Error("internal: shard columns were not filled exactly");

  // Directory: every column's name, dtype, shape, offset, size and CRC-32.
  // Offsets are filled in after the directory's own size is known; each
  // column starts on a 64-byte boundary.
  nlohmann::ordered_json dir;
  dir["format"] = "trajrobust-shard";
  dir["version"] = shard::kFormatVersion;
  dir["byte_order"] = "little";
  dir["alignment"] = kColumnAlignment;
  dir["steps"] = kSteps;
  nlohmann::ordered_json jcounts;
  for (int t = 0; t < shard::kTableCount; ++t) jcounts[std::string(shard::kTableNames[t])] = counts[t];
  dir["counts"] = jcounts;
  dir["producer"] = producer;
  nlohmann::ordered_json cols = nlohmann::ordered_json::array();
  for (int c = 0; c < shard::kColumnCount; ++c) {
    const auto& spec = kColumns[c];
    const uint64_t rows = counts[static_cast<int>(spec.table)] + (spec.offsets ? 1 : 0);
    nlohmann::ordered_json col;
    col["name"] = spec.name;
    col["dtype"] = std::string("<") + std::string(shard::dtype_name(spec.dtype));
    col["shape"] = spec.inner == 1 ? nlohmann::ordered_json::array({rows}) : nlohmann::ordered_json::array({rows, spec.inner});
    col["offset"] = uint64_t{0};
    col["nbytes"] = b.bytes(c).size();
    col["crc32"] = crc32(b.bytes(c).data(), b.bytes(c).size());
    cols.push_back(col);
  }
  dir["columns"] = cols;

  // Offsets are printed as fixed-width numbers so the directory's length does
  // not depend on them: lay out once with placeholders, then fill in.
  auto dump_with_offsets = [&](uint64_t data_start) {
    uint64_t at = data_start;
    for (int c = 0; c < shard::kColumnCount; ++c) {
      dir["columns"][c]["offset"] = at;
      at = align_up(at + b.bytes(c).size());
    }
    return std::pair{dir.dump(), at};
  };
  // Two passes: the offsets' digits can change the directory length; iterate to a fixed point.
  uint64_t data_start = align_up(shard::kFixedHeaderBytes + dir.dump().size());
  auto [json, end] = dump_with_offsets(data_start);
  for (int iter = 0; iter < 4 && align_up(shard::kFixedHeaderBytes + json.size()) != data_start; ++iter) {
    data_start = align_up(shard::kFixedHeaderBytes + json.size());
    std::tie(json, end) = dump_with_offsets(data_start);
  }
  if (align_up(shard::kFixedHeaderBytes + json.size()) != data_start) throw Error("internal: shard directory layout did not settle");

  std::vector<std::byte> out(end, std::byte{0});
  // Fixed header (docs/shard-format.md): magic, version, directory location and CRC, file size.
  auto put = [&](std::size_t at, const void* p, std::size_t n) { std::memcpy(out.data() + at, p, n); };
  put(0, shard::kMagic, sizeof shard::kMagic);
  const uint32_t version = shard::kFormatVersion, flags = 0;
  put(8, &version, 4);
  put(12, &flags, 4);
  const uint64_t dir_offset = shard::kFixedHeaderBytes, dir_length = json.size();
  put(16, &dir_offset, 8);
  put(24, &dir_length, 8);
  const uint32_t dir_crc = crc32(json.data(), json.size());
  put(32, &dir_crc, 4);
  put(40, &end, 8);
  put(dir_offset, json.data(), json.size());
  for (int c = 0; c < shard::kColumnCount; ++c) {
    const uint64_t off = dir["columns"][c]["offset"].get<uint64_t>();
    if (!b.bytes(c).empty()) put(off, b.bytes(c).data(), b.bytes(c).size());
  }
  return out;
}

void write_shard(const std::string& path, std::span<const Scene> scenes, const std::string& producer) {
  std::vector<std::byte> bytes;
  try {
    bytes = encode_shard(scenes, producer);
  } catch (const Error& e) {
    fail(path, e.what());
  }
  write_file_atomic(path, bytes.data(), bytes.size());
}

}  // namespace trajrobust
