// The shard's column list: the one definition that the writer, the reader,
// the validator and docs/shard-format.md all follow.
//
// A shard holds several scenes as struct-of-arrays tables. Each table has a
// row count in the directory ("counts"); a column is a flat array of
// rows x inner elements. Per-scene ranges into the agent, feature and signal
// tables, and per-feature ranges into the point table, are CSR offsets
// (count + 1 entries, first 0, non-decreasing, last = the table's count).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

#include "trajrobust/aligned.h"
#include "trajrobust/types.h"

namespace trajrobust::shard {

inline constexpr char kMagic[8] = {'T', 'R', 'J', 'S', 'H', 'R', 'D', '1'};
inline constexpr uint32_t kFormatVersion = 1;
inline constexpr std::size_t kFixedHeaderBytes = 64;
inline constexpr std::string_view kShardExtension = ".trs";

enum class DType : uint8_t { kU8, kI32, kU32, kI64, kF32, kF64 };

constexpr std::size_t dtype_size(DType t) {
  switch (t) {
    case DType::kU8: return 1;
    case DType::kI32:
    case DType::kU32:
    case DType::kF32: return 4;
    case DType::kI64:
    case DType::kF64: return 8;
  }
  return 0;
}

// numpy's names, so the directory reads as numpy dtypes ("<f4" etc. little-endian).
constexpr std::string_view dtype_name(DType t) {
  switch (t) {
    case DType::kU8: return "u1";
    case DType::kI32: return "i4";
    case DType::kU32: return "u4";
    case DType::kI64: return "i8";
    case DType::kF32: return "f4";
    case DType::kF64: return "f8";
  }
  return "?";
}

// The tables whose row counts the directory's "counts" object holds.
enum class Table : uint8_t { kScenes, kAgents, kFeatures, kPoints, kSignals, kIdBytes };
inline constexpr int kTableCount = 6;
inline constexpr std::string_view kTableNames[kTableCount] = {"scenes", "agents", "features",
                                                              "points", "signals", "id_bytes"};

struct ColumnSpec {
  std::string_view name;
  DType dtype;
  Table table;
  bool offsets;  // CSR column: table count + 1 rows
  int inner;     // elements per row: 1, or kSteps for per-step columns
};

enum Column : int {
  kSceneIdOffsets,
  kSceneIdBytes,
  kSceneTimestamps,
  kSceneCurrentStep,
  kSceneSdcIndex,
  kSceneAgentOffsets,
  kSceneFeatureOffsets,
  kSceneSignalOffsets,
  kAgentId,
  kAgentType,
  kAgentWidth,
  kAgentLength,
  kAgentHeight,
  kAgentPredict,
  kAgentDifficulty,
  kAgentX,
  kAgentY,
  kAgentZ,
  kAgentHeading,
  kAgentVx,
  kAgentVy,
  kAgentValid,
  kFeatureId,
  kFeatureKind,
  kFeatureSubtype,
  kFeatureSpeedLimit,
  kFeaturePointOffsets,
  kPointX,
  kPointY,
  kPointZ,
  kSignalLaneId,
  kSignalFeature,
  kSignalState,
  kSignalStopX,
  kSignalStopY,
  kSignalStopZ,
  kColumnCount
};

inline constexpr ColumnSpec kColumns[kColumnCount] = {
    {"scene/id_offsets", DType::kU32, Table::kScenes, true, 1},
    {"scene/id_bytes", DType::kU8, Table::kIdBytes, false, 1},
    {"scene/timestamps", DType::kF64, Table::kScenes, false, kSteps},
    {"scene/current_step", DType::kI32, Table::kScenes, false, 1},
    {"scene/sdc_index", DType::kI32, Table::kScenes, false, 1},
    {"scene/agent_offsets", DType::kU32, Table::kScenes, true, 1},
    {"scene/feature_offsets", DType::kU32, Table::kScenes, true, 1},
    {"scene/signal_offsets", DType::kU32, Table::kScenes, true, 1},
    {"agent/id", DType::kI32, Table::kAgents, false, 1},
    {"agent/type", DType::kU8, Table::kAgents, false, 1},
    {"agent/width", DType::kF32, Table::kAgents, false, 1},
    {"agent/length", DType::kF32, Table::kAgents, false, 1},
    {"agent/height", DType::kF32, Table::kAgents, false, 1},
    {"agent/predict", DType::kU8, Table::kAgents, false, 1},
    {"agent/difficulty", DType::kU8, Table::kAgents, false, 1},
    {"agent/x", DType::kF32, Table::kAgents, false, kSteps},
    {"agent/y", DType::kF32, Table::kAgents, false, kSteps},
    {"agent/z", DType::kF32, Table::kAgents, false, kSteps},
    {"agent/heading", DType::kF32, Table::kAgents, false, kSteps},
    {"agent/vx", DType::kF32, Table::kAgents, false, kSteps},
    {"agent/vy", DType::kF32, Table::kAgents, false, kSteps},
    {"agent/valid", DType::kU8, Table::kAgents, false, kSteps},
    {"feature/id", DType::kI64, Table::kFeatures, false, 1},
    {"feature/kind", DType::kU8, Table::kFeatures, false, 1},
    {"feature/subtype", DType::kU8, Table::kFeatures, false, 1},
    {"feature/speed_limit_mph", DType::kF32, Table::kFeatures, false, 1},
    {"feature/point_offsets", DType::kU32, Table::kFeatures, true, 1},
    {"point/x", DType::kF32, Table::kPoints, false, 1},
    {"point/y", DType::kF32, Table::kPoints, false, 1},
    {"point/z", DType::kF32, Table::kPoints, false, 1},
    {"signal/lane_id", DType::kI64, Table::kSignals, false, 1},
    {"signal/feature", DType::kI32, Table::kSignals, false, 1},
    {"signal/state", DType::kU8, Table::kSignals, false, kSteps},
    {"signal/stop_x", DType::kF32, Table::kSignals, false, 1},
    {"signal/stop_y", DType::kF32, Table::kSignals, false, 1},
    {"signal/stop_z", DType::kF32, Table::kSignals, false, 1},
};

template <class T>
constexpr DType dtype_of();
template <> constexpr DType dtype_of<uint8_t>() { return DType::kU8; }
template <> constexpr DType dtype_of<int32_t>() { return DType::kI32; }
template <> constexpr DType dtype_of<uint32_t>() { return DType::kU32; }
template <> constexpr DType dtype_of<int64_t>() { return DType::kI64; }
template <> constexpr DType dtype_of<float>() { return DType::kF32; }
template <> constexpr DType dtype_of<double>() { return DType::kF64; }

}  // namespace trajrobust::shard
