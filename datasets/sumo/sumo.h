// The SUMO importer: a SUMO network (.net.xml) and its floating-car-data
// output (sumo --fcd-output at a 0.1 s step) into 9.1 s scenes at 10 Hz,
// read with libxml2's streaming reader (bounded memory whatever the size).
#pragma once

#include <cmath>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "trajrobust/scene.h"

namespace trajrobust::sumo {

// The static map of a network and its fixed-time signal programs.
struct Network {
  std::vector<MapFeature> map;
  struct Link {
    int64_t lane_feature;  // the junction's internal (via) lane: the lane the signal controls
    std::string tls;
    int index;             // into each phase's state string
    MapPoint stop_point;
  };
  std::vector<Link> links;
  struct Program {
    double offset = 0, cycle = 0;
    std::vector<std::pair<double, std::string>> phases;  // duration, state
  };
  std::map<std::string, Program> programs;
  // The SignalState of a link at simulation time t (fixed-time schedule).
  SignalState state(const Link& link, double t) const;
};

Network read_network(const std::string& path);  // throws Error naming the file

// A vehicle or person type's box and class (from <vType> / <pType>).
struct TypeSize {
  float length, width, height;
  AgentType type;
};
// Every <vType>/<pType> of route or additional files, by id; attributes a type
// leaves out take SUMO's defaults for its vClass.
std::map<std::string, TypeSize> read_types(const std::vector<std::string>& paths);
// SUMO's default box for a vClass ("passenger", "bicycle", "pedestrian", "bus", ...).
TypeSize default_size(const std::string& vclass);

struct ImportOptions {
  std::string out;
  uint32_t scenes_per_shard = 100;
  double stride_seconds = 9.1;  // scene start every stride (9.1: back to back)
  double map_margin_m = 80;     // map features within this of the scene's agents
  uint64_t seed = 0;            // the tracks-to-predict choice
  std::string producer;
  std::map<std::string, TypeSize> types;  // from read_types; unknown ids use defaults
};

struct ImportResult {
  uint64_t steps = 0, scenes = 0, shards = 0, agents = 0;
};

// SUMO's angle (degrees, clockwise from north) -> heading (radians, counter-clockwise from +x).
inline double heading_from_sumo_angle(double degrees) {
  constexpr double kPi = 3.14159265358979323846;
  return std::remainder(kPi / 2 - degrees * kPi / 180.0, 2 * kPi);
}

ImportResult import_fcd(const Network& net, const std::string& fcd_path, const ImportOptions& options);

}  // namespace trajrobust::sumo
