// Scene -> Scenario record (scenario.proto / map.proto, the public field
// numbers): decode_scenario's inverse, for `trajrobust export` and for tests.
// What a Scene does not hold is not written: lane connectivity and
// boundaries, objects_of_interest, sensor data. Invalid states carry WOMD's
// placeholders (-1), which the importer reads back as zeros; every track's
// box size is the Scene's one size per track.
#include <algorithm>

#include "datasets/womd/protowire.h"
#include "datasets/womd/womd.h"

namespace trajrobust::womd {

namespace {

pb::Writer map_point(const MapPoint& p) {
  pb::Writer w;
  w.double_field(1, p.x);
  w.double_field(2, p.y);
  w.double_field(3, p.z);
  return w;
}

pb::Writer object_state(const AgentTrack& t, int k) {
  pb::Writer st;
  const bool v = t.valid[k] != 0;
  st.double_field(2, v ? t.x[k] : -1.0);
  st.double_field(3, v ? t.y[k] : -1.0);
  st.double_field(4, v ? t.z[k] : -1.0);
  st.float_field(5, v ? t.length : -1.f);
  st.float_field(6, v ? t.width : -1.f);
  st.float_field(7, v ? t.height : -1.f);
  st.float_field(8, v ? t.heading[k] : -1.f);
  st.float_field(9, v ? t.vx[k] : -1.f);
  st.float_field(10, v ? t.vy[k] : -1.f);
  st.int_field(11, v ? 1 : 0);
  return st;
}

pb::Writer map_feature(const MapFeature& m) {
  pb::Writer f, body;
  f.int_field(1, m.id);
  uint32_t field = 0;
  switch (m.kind) {
    case MapKind::kLane:  // LaneCenter
      field = 3;
      body.double_field(1, m.speed_limit_mph);
      body.int_field(2, m.subtype);
      for (const auto& p : m.points) body.message(8, map_point(p));
      break;
    case MapKind::kRoadLine:
    case MapKind::kRoadEdge:
      field = m.kind == MapKind::kRoadLine ? 4 : 5;
      body.int_field(1, m.subtype);
      for (const auto& p : m.points) body.message(2, map_point(p));
      break;
    case MapKind::kStopSign:  // its one point is the position; the lanes it controls are not kept
      field = 7;
      if (!m.points.empty()) body.message(2, map_point(m.points.front()));
      break;
    case MapKind::kCrosswalk:
    case MapKind::kSpeedBump:
    case MapKind::kDriveway:
      field = m.kind == MapKind::kCrosswalk ? 8 : (m.kind == MapKind::kSpeedBump ? 9 : 10);
      for (const auto& p : m.points) body.message(1, map_point(p));
      break;
  }
  f.message(field, body);
  return f;
}

}  // namespace

std::vector<uint8_t> encode_scenario(const Scene& s, const ScenarioEncodeOptions& options) {
  pb::Writer w;
  if (options.unknown_fields) w.string_field(99, "a field from the future");
  w.packed_doubles(1, s.timestamps.data(), s.timestamps.size());
  for (std::size_t a = 0; a < s.agents.size(); ++a) {
    const AgentTrack& tr = s.agents[a];
    pb::Writer t;
    t.int_field(1, tr.id);
    t.int_field(2, static_cast<int>(tr.type));
    int states = static_cast<int>(a) == options.drop_state_of_track ? kSteps - 1 : kSteps;
    if (static_cast<int>(a) == options.extra_states_of_track) states += options.extra_states;
    for (int k = 0; k < states; ++k) {
      pb::Writer st = object_state(tr, std::min(k, kSteps - 1));
      if (options.unknown_fields) st.int_field(42, 7);
      t.message(3, st);
    }
    w.message(2, t);
  }
  w.string_field(5, s.scenario_id);
  w.int_field(6, s.sdc_index);
  for (int k = 0; k < kSteps; ++k) {  // dynamic_map_states: every lane's state at every step
    pb::Writer d;
    for (const auto& g : s.signals) {
      pb::Writer ls;
      ls.int_field(1, g.lane_id);
      ls.int_field(2, g.state[k]);
      ls.message(3, map_point(g.stop_point));
      d.message(1, ls);
    }
    w.message(7, d);
  }
  for (const auto& m : s.map) w.message(8, map_feature(m));
  w.int_field(10, s.current_step);
  for (std::size_t a = 0; a < s.agents.size(); ++a)
    if (s.agents[a].predict) {
      pb::Writer p;
      p.int_field(1, static_cast<int64_t>(a));
      p.int_field(2, s.agents[a].difficulty);
      w.message(11, p);
    }
  return w.bytes;
}

}  // namespace trajrobust::womd
