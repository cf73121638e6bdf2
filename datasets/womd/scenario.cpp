// Scenario (scenario.proto) and map (map.proto) decoding. Field numbers are
// the public ones; every field not listed is skipped.
#include <algorithm>
#include <cmath>
#include <map>

#include "datasets/womd/protowire.h"
#include "datasets/womd/womd.h"

namespace trajrobust::womd {

namespace {

using pb::Field;
using pb::Reader;

MapPoint map_point(const Field& f) {
  MapPoint p;
  Reader r(f);
  Field g;
  while (r.next(g)) {
    if (g.number == 1) p.x = static_cast<float>(g.as_double());
    else if (g.number == 2) p.y = static_cast<float>(g.as_double());
    else if (g.number == 3) p.z = static_cast<float>(g.as_double());
  }
  return p;
}

struct State {
  double x = 0, y = 0, z = 0;
  float length = 0, width = 0, height = 0, heading = 0, vx = 0, vy = 0;
  bool valid = false;
};

State object_state(const Field& f) {
  State s;
  Reader r(f);
  Field g;
  while (r.next(g)) switch (g.number) {
      case 2: s.x = g.as_double(); break;
      case 3: s.y = g.as_double(); break;
      case 4: s.z = g.as_double(); break;
      case 5: s.length = g.as_float(); break;
      case 6: s.width = g.as_float(); break;
      case 7: s.height = g.as_float(); break;
      case 8: s.heading = g.as_float(); break;
      case 9: s.vx = g.as_float(); break;
      case 10: s.vy = g.as_float(); break;
      case 11: s.valid = g.as_int() != 0; break;
      default: break;
    }
  return s;
}

AgentTrack track(const Field& f, std::size_t index) {
  AgentTrack t;
  std::vector<State> states;
  Reader r(f);
  Field g;
  int type = 0;
  while (r.next(g)) {
    if (g.number == 1) t.id = static_cast<int32_t>(g.as_int());
    else if (g.number == 2) type = static_cast<int>(g.as_int());
    else if (g.number == 3) states.push_back(object_state(g));
  }
  if (states.size() != static_cast<std::size_t>(kSteps))
    throw Error("track " + std::to_string(index) + " has " + std::to_string(states.size()) + " states, not " + std::to_string(kSteps));
  t.type = type >= 0 && type < kAgentTypeCount ? static_cast<AgentType>(type) : AgentType::kOther;
  // One box size per track: the current step's, else the last valid one's.
  int size_from = -1;
  for (int k = 0; k < kSteps; ++k) {
    const State& s = states[static_cast<std::size_t>(k)];
    t.valid[k] = s.valid ? 1 : 0;
    if (!s.valid) continue;  // invalid states carry placeholders (-1); keep zeros
    t.x[k] = static_cast<float>(s.x);
    t.y[k] = static_cast<float>(s.y);
    t.z[k] = static_cast<float>(s.z);
    t.heading[k] = s.heading;
    t.vx[k] = s.vx;
    t.vy[k] = s.vy;
    if (size_from < 0 || k <= kCurrentStep) size_from = k;
  }
  if (size_from >= 0) {
    const State& s = states[static_cast<std::size_t>(size_from)];
    t.length = s.length;
    t.width = s.width;
    t.height = s.height;
  }
  return t;
}

std::vector<MapPoint> points(const Field& f, uint32_t number) {
  std::vector<MapPoint> out;
  Reader r(f);
  Field g;
  while (r.next(g))
    if (g.number == number) out.push_back(map_point(g));
  return out;
}

// A MapFeature, or false for a feature kind this build does not know.
bool map_feature(const Field& f, MapFeature& m) {
  Reader r(f);
  Field g;
  bool known = false;
  while (r.next(g)) {
    if (g.number == 1) {
      m.id = g.as_int();
      continue;
    }
    Reader body(g.wire == pb::kBytes ? g.data : nullptr, g.wire == pb::kBytes ? g.size : 0);
    Field h;
    switch (g.number) {
      case 3:  // LaneCenter
        known = true;
        m.kind = MapKind::kLane;
        while (body.next(h)) {
          if (h.number == 1) m.speed_limit_mph = static_cast<float>(h.as_double());
          else if (h.number == 2) m.subtype = static_cast<uint8_t>(std::clamp<int64_t>(h.as_int(), 0, 3));
          else if (h.number == 8) m.points.push_back(map_point(h));
        }
        break;
      case 4:  // RoadLine
      case 5:  // RoadEdge
        known = true;
        m.kind = g.number == 4 ? MapKind::kRoadLine : MapKind::kRoadEdge;
        while (body.next(h)) {
          if (h.number == 1) m.subtype = static_cast<uint8_t>(std::clamp<int64_t>(h.as_int(), 0, g.number == 4 ? 8 : 2));
          else if (h.number == 2) m.points.push_back(map_point(h));
        }
        break;
      case 7:  // StopSign: its position is the feature's one point
        known = true;
        m.kind = MapKind::kStopSign;
        while (body.next(h))
          if (h.number == 2) m.points = {map_point(h)};
        break;
      case 8:
      case 9:
      case 10:  // Crosswalk, SpeedBump, Driveway: a closed polygon
        known = true;
        m.kind = g.number == 8 ? MapKind::kCrosswalk : (g.number == 9 ? MapKind::kSpeedBump : MapKind::kDriveway);
        m.points = points(g, 1);
        break;
      default: break;
    }
  }
  return known;
}

}  // namespace

Scene decode_scenario(const uint8_t* data, std::size_t size) {
  Scene s;
  Reader r(data, size);
  Field f;
  std::vector<double> timestamps;
  std::vector<std::pair<int64_t, int64_t>> predict;  // track index, difficulty
  std::vector<Field> dynamic;
  bool has_id = false;
  int64_t current = -1, sdc = -1;
  while (r.next(f)) switch (f.number) {
      case 1: pb::for_each_repeated<double>(f, [&](double t) { timestamps.push_back(t); }); break;
      case 2: s.agents.push_back(track(f, s.agents.size())); break;
      case 5: s.scenario_id = f.as_string(); has_id = true; break;
      case 6: sdc = f.as_int(); break;
      case 7: dynamic.push_back(f); break;
      case 8: {
        MapFeature m;
        if (map_feature(f, m)) s.map.push_back(std::move(m));
        break;
      }
      case 10: current = f.as_int(); break;
      case 11: {
        Reader p(f);
        Field g;
        int64_t index = -1, difficulty = 0;
        while (p.next(g)) {
          if (g.number == 1) index = g.as_int();
          else if (g.number == 2) difficulty = g.as_int();
        }
        predict.emplace_back(index, difficulty);
        break;
      }
      default: break;  // objects_of_interest, lidar, camera tokens, unknown fields
    }
  if (!has_id || s.scenario_id.empty()) throw Error("not a Scenario: no scenario_id");
  if (timestamps.size() != static_cast<std::size_t>(kSteps))
    throw Error("scenario " + s.scenario_id + ": " + std::to_string(timestamps.size()) + " timestamps, not " + std::to_string(kSteps));
  std::copy(timestamps.begin(), timestamps.end(), s.timestamps.begin());
  if (current < 0 || current >= kSteps) throw Error("scenario " + s.scenario_id + ": current_time_index " + std::to_string(current) + " out of range");
  s.current_step = static_cast<int32_t>(current);
  if (sdc >= static_cast<int64_t>(s.agents.size())) throw Error("scenario " + s.scenario_id + ": sdc_track_index out of range");
  s.sdc_index = static_cast<int32_t>(sdc);
  for (const auto& [index, difficulty] : predict) {
    if (index < 0 || index >= static_cast<int64_t>(s.agents.size()))
      throw Error("scenario " + s.scenario_id + ": tracks_to_predict index " + std::to_string(index) + " out of range");
    AgentTrack& a = s.agents[static_cast<std::size_t>(index)];
    a.predict = true;
    a.difficulty = static_cast<uint8_t>(std::clamp<int64_t>(difficulty, 0, 2));
  }
  // Signals: dynamic_map_states[t].lane_states -> one TrafficSignal per lane.
  if (!dynamic.empty() && dynamic.size() != static_cast<std::size_t>(kSteps))
    throw Error("scenario " + s.scenario_id + ": " + std::to_string(dynamic.size()) + " dynamic map states, not " + std::to_string(kSteps));
  std::map<int64_t, std::size_t> by_lane;
  for (std::size_t t = 0; t < dynamic.size(); ++t) {
    Reader d(dynamic[t]);
    Field g;
    while (d.next(g)) {
      if (g.number != 1) continue;
      Reader ls(g);
      Field h;
      int64_t lane = 0, state = 0;
      MapPoint stop;
      while (ls.next(h)) {
        if (h.number == 1) lane = h.as_int();
        else if (h.number == 2) state = h.as_int();
        else if (h.number == 3) stop = map_point(h);
      }
      auto [it, inserted] = by_lane.emplace(lane, s.signals.size());
      if (inserted) {
        TrafficSignal sig;
        sig.lane_id = lane;
        sig.stop_point = stop;
        s.signals.push_back(sig);
      }
      s.signals[it->second].state[t] = static_cast<uint8_t>(state >= 0 && state < kSignalStateCount ? state : 0);
    }
  }
  return s;
}

}  // namespace trajrobust::womd
