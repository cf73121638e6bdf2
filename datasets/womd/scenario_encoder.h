// Encodes a Scene as a Scenario record (scenario.proto's wire format): the
// importer's inverse, for tests and benchmarks (records built to full WOMD
// size), with knobs to break the records the way bad files are broken.
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "trajrobust/scene.h"

namespace trajrobust::womd {

class PbWriter {
 public:
  std::vector<uint8_t> bytes;
  void varint(uint64_t v) {
    while (v >= 0x80) {
      bytes.push_back(static_cast<uint8_t>(v | 0x80));
      v >>= 7;
    }
    bytes.push_back(static_cast<uint8_t>(v));
  }
  void key(uint32_t field, int wire) { varint(static_cast<uint64_t>(field) << 3 | static_cast<uint32_t>(wire)); }
  void int_field(uint32_t field, int64_t v) {
    key(field, 0);
    varint(static_cast<uint64_t>(v));
  }
  void double_field(uint32_t field, double v) {
    key(field, 1);
    uint8_t b[8];
    std::memcpy(b, &v, 8);
    bytes.insert(bytes.end(), b, b + 8);
  }
  void float_field(uint32_t field, float v) {
    key(field, 5);
    uint8_t b[4];
    std::memcpy(b, &v, 4);
    bytes.insert(bytes.end(), b, b + 4);
  }
  void bytes_field(uint32_t field, const std::vector<uint8_t>& v) {
    key(field, 2);
    varint(v.size());
    bytes.insert(bytes.end(), v.begin(), v.end());
  }
  void string_field(uint32_t field, const std::string& s) { bytes_field(field, std::vector<uint8_t>(s.begin(), s.end())); }
};

struct EncodeKnobs {
  int drop_state_of_track = -1;  // this track gets 90 states
  bool unknown_fields = true;    // sprinkle fields this schema does not have
};

inline std::vector<uint8_t> map_point_bytes(const MapPoint& p) {
  PbWriter w;
  w.double_field(1, p.x);
  w.double_field(2, p.y);
  w.double_field(3, p.z);
  return w.bytes;
}

inline std::vector<uint8_t> encode_scenario(const Scene& s, const EncodeKnobs& knobs = {}) {
  PbWriter w;
  if (knobs.unknown_fields) w.string_field(99, "a field from the future");
  {  // timestamps, packed
    PbWriter t;
    for (double v : s.timestamps) {
      uint8_t b[8];
      std::memcpy(b, &v, 8);
      t.bytes.insert(t.bytes.end(), b, b + 8);
    }
    w.bytes_field(1, t.bytes);
  }
  for (std::size_t a = 0; a < s.agents.size(); ++a) {
    const AgentTrack& tr = s.agents[a];
    PbWriter t;
    t.int_field(1, tr.id);
    t.int_field(2, static_cast<int>(tr.type));
    for (int k = 0; k < kSteps; ++k) {
      if (static_cast<int>(a) == knobs.drop_state_of_track && k == kSteps - 1) break;
      PbWriter st;
      const bool v = tr.valid[k] != 0;
      st.double_field(2, v ? tr.x[k] : -1.0);
      st.double_field(3, v ? tr.y[k] : -1.0);
      st.double_field(4, v ? tr.z[k] : -1.0);
      st.float_field(5, v ? tr.length : -1.f);
      st.float_field(6, v ? tr.width : -1.f);
      st.float_field(7, v ? tr.height : -1.f);
      st.float_field(8, v ? tr.heading[k] : -1.f);
      st.float_field(9, v ? tr.vx[k] : -1.f);
      st.float_field(10, v ? tr.vy[k] : -1.f);
      st.int_field(11, v ? 1 : 0);
      if (knobs.unknown_fields) st.int_field(42, 7);
      t.bytes_field(3, st.bytes);
    }
    w.bytes_field(2, t.bytes);
  }
  w.string_field(5, s.scenario_id);
  w.int_field(6, s.sdc_index);
  for (int k = 0; k < kSteps; ++k) {
    PbWriter d;
    for (const auto& g : s.signals) {
      PbWriter ls;
      ls.int_field(1, g.lane_id);
      ls.int_field(2, g.state[k]);
      ls.bytes_field(3, map_point_bytes(g.stop_point));
      d.bytes_field(1, ls.bytes);
    }
    w.bytes_field(7, d.bytes);
  }
  for (const auto& m : s.map) {
    PbWriter f, body;
    f.int_field(1, m.id);
    uint32_t field = 0;
    switch (m.kind) {
      case MapKind::kLane:
        field = 3;
        body.double_field(1, m.speed_limit_mph);
        body.int_field(2, m.subtype);
        for (const auto& p : m.points) body.bytes_field(8, map_point_bytes(p));
        break;
      case MapKind::kRoadLine:
      case MapKind::kRoadEdge:
        field = m.kind == MapKind::kRoadLine ? 4 : 5;
        body.int_field(1, m.subtype);
        for (const auto& p : m.points) body.bytes_field(2, map_point_bytes(p));
        break;
      case MapKind::kStopSign:
        field = 7;
        body.int_field(1, 1);
        body.bytes_field(2, map_point_bytes(m.points.front()));
        break;
      case MapKind::kCrosswalk:
      case MapKind::kSpeedBump:
      case MapKind::kDriveway:
        field = m.kind == MapKind::kCrosswalk ? 8 : (m.kind == MapKind::kSpeedBump ? 9 : 10);
        for (const auto& p : m.points) body.bytes_field(1, map_point_bytes(p));
        break;
    }
    f.bytes_field(field, body.bytes);
    w.bytes_field(8, f.bytes);
  }
  w.int_field(10, s.current_step);
  for (std::size_t a = 0; a < s.agents.size(); ++a)
    if (s.agents[a].predict) {
      PbWriter p;
      p.int_field(1, static_cast<int64_t>(a));
      p.int_field(2, s.agents[a].difficulty);
      w.bytes_field(11, p.bytes);
    }
  return w.bytes;
}

}  // namespace trajrobust::womd
