// SUMO network and FCD reading, and windows of FCD into scenes.
#include "datasets/sumo/sumo.h"

#include <libxml/xmlerror.h>
#include <libxml/xmlreader.h>

#include <algorithm>
#include <cctype>
#include <deque>
#include <filesystem>
#include <map>
#include <memory>
#include <set>
#include <sstream>

#include "datasets/synthetic/track_selection.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/error.h"
#include "trajrobust/shard.h"

namespace trajrobust::sumo {

namespace {

// libxml2 prints some errors itself whatever the parser's options (bytes the
// declared encoding cannot convert, as "encoding error : ..." and "I/O error :
// encoder error"). They are kept here instead, per thread, and the first one
// is said in the one-line error.
thread_local std::string xml_first_error;
void keep_xml_error(void*, xmlErrorPtr e) {
  if (!xml_first_error.empty() || e == nullptr || e->message == nullptr || e->level < XML_ERR_ERROR) return;  // not warnings
  xml_first_error = e->message;
  while (!xml_first_error.empty() && std::isspace(static_cast<unsigned char>(xml_first_error.back()))) xml_first_error.pop_back();
}
void drop_xml_message(void*, const char*, ...) {}

// A streaming XML reader over one file: elements in document order.
class Xml {
 public:
  explicit Xml(const std::string& path) : path_(path) {
    if (!std::filesystem::is_regular_file(path)) throw Error(path + ": no such file");
    xml_first_error.clear();
    xmlSetStructuredErrorFunc(nullptr, keep_xml_error);
    xmlSetGenericErrorFunc(nullptr, drop_xml_message);
    r_ = xmlReaderForFile(path.c_str(), nullptr, XML_PARSE_NONET | XML_PARSE_NOERROR | XML_PARSE_NOWARNING);
    if (!r_) throw Error(path + ": cannot open as XML");
  }
  ~Xml() {
    if (r_) xmlFreeTextReader(r_);
  }
  // The next element start tag; false at the end.
  bool next_element() {
    while (true) {
      const int rc = xmlTextReaderRead(r_);
      if (rc == 0) return false;
      if (rc < 0)
        throw Error(path_ + ": not well-formed XML near line " + std::to_string(xmlTextReaderGetParserLineNumber(r_)) +
                    (xml_first_error.empty() ? "" : " (" + xml_first_error + ")"));
      if (xmlTextReaderNodeType(r_) == XML_READER_TYPE_ELEMENT) return true;
    }
  }
  std::string name() const { return reinterpret_cast<const char*>(xmlTextReaderConstName(r_)); }
  bool has(const char* attr) const {
    xmlChar* v = xmlTextReaderGetAttribute(r_, BAD_CAST attr);
    if (!v) return false;
    xmlFree(v);
    return true;
  }
  std::string attr(const char* a, const std::string& fallback = "") const {
    xmlChar* v = xmlTextReaderGetAttribute(r_, BAD_CAST a);
    if (!v) return fallback;
    std::string s(reinterpret_cast<const char*>(v));
    xmlFree(v);
    return s;
  }
  double number(const char* a) const {
    const std::string s = attr(a);
    if (s.empty()) fail(std::string("<") + name() + "> without '" + a + "'");
    try {
      std::size_t used = 0;
      const double v = std::stod(s, &used);
      if (used != s.size() || !std::isfinite(v)) throw std::invalid_argument(s);
      return v;
    } catch (const std::exception&) {
      fail(std::string("<") + name() + "> " + a + "=\"" + s + "\" is not a number");
    }
  }
  double number(const char* a, double fallback) const { return has(a) ? number(a) : fallback; }
  // A whole number in [lo, hi] (SUMO's indices), the attribute named otherwise.
  int integer(const char* a, int fallback, int lo, int hi) const {
    if (!has(a)) return fallback;
    const double v = number(a);
    if (v != std::floor(v) || v < lo || v > hi)
      fail(std::string("<") + name() + "> " + a + "=\"" + attr(a) + "\" is not a whole number in [" + std::to_string(lo) + ", " +
           std::to_string(hi) + "]");
    return static_cast<int>(v);
  }
  [[noreturn]] void fail(const std::string& what) const {
    throw Error(path_ + ":" + std::to_string(xmlTextReaderGetParserLineNumber(r_)) + ": " + what);
  }

 private:
  std::string path_;
  xmlTextReaderPtr r_ = nullptr;
};

std::vector<MapPoint> parse_shape(const Xml& x, const std::string& s) {
  std::vector<MapPoint> out;
  std::istringstream in(s);
  std::string pt;
  while (in >> pt) {
    const auto c1 = pt.find(',');
    if (c1 == std::string::npos) x.fail("shape point '" + pt + "' is not x,y");
    const auto c2 = pt.find(',', c1 + 1);
    try {
      MapPoint p;
      p.x = std::stof(pt.substr(0, c1));
      p.y = std::stof(pt.substr(c1 + 1, c2 == std::string::npos ? std::string::npos : c2 - c1 - 1));
      if (c2 != std::string::npos) p.z = std::stof(pt.substr(c2 + 1));
      out.push_back(p);
    } catch (const std::exception&) {
      x.fail("shape point '" + pt + "' is not x,y");
    }
  }
  return out;
}

// The polyline offset sideways by `d` (positive: to the left of travel).
std::vector<MapPoint> offset(const std::vector<MapPoint>& p, float d) {
  std::vector<MapPoint> out(p.size());
  for (std::size_t i = 0; i < p.size(); ++i) {
    const MapPoint& a = p[i > 0 ? i - 1 : i];
    const MapPoint& b = p[i + 1 < p.size() ? i + 1 : i];
    float dx = b.x - a.x, dy = b.y - a.y;
    const float len = std::hypot(dx, dy);
    if (len > 0) dx /= len, dy /= len;
    out[i] = {p[i].x - dy * d, p[i].y + dx * d, p[i].z};
  }
  return out;
}

struct Lane {
  std::string id;
  int index = 0;
  double speed = 13.9, width = 3.2;
  std::string allow;
  std::vector<MapPoint> shape;
};

struct Edge {
  std::string id, function;
  std::vector<Lane> lanes;
};

bool sidewalk(const Lane& l) { return l.allow == "pedestrian"; }
bool bike_only(const Lane& l) { return l.allow == "bicycle"; }

}  // namespace

SignalState Network::state(const Link& link, double t) const {
  const auto it = programs.find(link.tls);
  if (it == programs.end() || it->second.cycle <= 0) return SignalState::kUnknown;
  const Program& p = it->second;
  double u = std::fmod(t + p.offset, p.cycle);
  if (u < 0) u += p.cycle;
  for (const auto& [duration, state] : p.phases) {
    if (u < duration) {
      if (link.index < 0 || static_cast<std::size_t>(link.index) >= state.size()) return SignalState::kUnknown;
      switch (state[static_cast<std::size_t>(link.index)]) {
        case 'G':
        case 'g': return SignalState::kGo;
        case 'y':
        case 'Y':
        case 'u': return SignalState::kCaution;
        case 'r':
        case 'R':
        case 's': return SignalState::kStop;
        default: return SignalState::kUnknown;  // off, blinking
      }
    }
    u -= duration;
  }
  return SignalState::kUnknown;
}

Network read_network(const std::string& path) {
  Xml x(path);
  std::vector<Edge> edges;
  struct Conn {
    std::string via, tl;
    int index;
  };
  std::vector<Conn> conns;
  Network net;
  std::string current_tls;
  bool root = false;
  while (x.next_element()) {
    const std::string n = x.name();
    if (!root) {
      if (n != "net") x.fail("not a SUMO network: the root element is <" + n + ">, not <net>");
      root = true;
    } else if (n == "edge") {
      edges.push_back({x.attr("id"), x.attr("function"), {}});
    } else if (n == "lane") {
      if (edges.empty()) x.fail("<lane> outside an <edge>");
      Lane l;
      l.id = x.attr("id");
      l.index = x.integer("index", 0, 0, 1 << 20);
      l.speed = x.number("speed", 13.9);
      l.width = x.number("width", 3.2);
      l.allow = x.attr("allow");
      l.shape = parse_shape(x, x.attr("shape"));
      if (l.shape.size() < 2) x.fail("lane " + l.id + ": a shape needs two points");
      edges.back().lanes.push_back(std::move(l));
    } else if (n == "tlLogic") {
      current_tls = x.attr("id");
      net.programs[current_tls].offset = x.number("offset", 0);
    } else if (n == "phase") {
      if (current_tls.empty()) x.fail("<phase> outside a <tlLogic>");
      auto& p = net.programs[current_tls];
      const double d = x.number("duration");
      if (d <= 0) x.fail("phase duration must be positive");
      p.phases.emplace_back(d, x.attr("state"));
      p.cycle += d;
    } else if (n == "connection" && x.has("tl") && x.has("via")) {
      conns.push_back({x.attr("via"), x.attr("tl"), x.integer("linkIndex", -1, -1, 1 << 20)});
    }
  }
  if (!root) throw Error(path + ": empty file");
  std::set<std::string> edge_ids;
  for (const auto& e : edges) edge_ids.insert(e.id);
  std::map<std::string, int64_t> lane_feature;
  const auto add = [&](MapKind kind, uint8_t subtype, std::vector<MapPoint> pts, float speed_mps = 0) {
    MapFeature m;
    m.id = static_cast<int64_t>(net.map.size());
    m.kind = kind;
    m.subtype = subtype;
    m.speed_limit_mph = kind == MapKind::kLane ? speed_mps * 2.23694f : 0.f;
    m.points = std::move(pts);
    net.map.push_back(std::move(m));
    return net.map.back().id;
  };
  for (auto& e : edges) {
    if (e.function == "walkingarea") continue;
    if (e.function == "crossing") {
      for (const Lane& l : e.lanes) {  // a crossing's lane: its centre line and width -> the crosswalk's outline
        const auto left = offset(l.shape, static_cast<float>(l.width / 2)), right = offset(l.shape, static_cast<float>(-l.width / 2));
        std::vector<MapPoint> poly{left.front(), left.back(), right.back(), right.front()};
        add(MapKind::kCrosswalk, 0, poly);
      }
      continue;
    }
    std::sort(e.lanes.begin(), e.lanes.end(), [](const Lane& a, const Lane& b) { return a.index < b.index; });
    std::vector<const Lane*> road;
    for (const Lane& l : e.lanes) {
      if (sidewalk(l)) continue;
      const uint8_t type = bike_only(l) ? 3 : (l.speed > 25.0 ? 1 : 2);
      lane_feature[l.id] = add(MapKind::kLane, type, l.shape, static_cast<float>(l.speed));
      road.push_back(&l);
    }
    if (e.function == "internal" || road.empty()) continue;  // junction connectors have no lines of their own
    // Lines: the right edge of the road, white between lanes, and on the left
    // a double yellow centre line where the opposite direction exists, else an edge.
    add(MapKind::kRoadEdge, 1, offset(road.front()->shape, static_cast<float>(-road.front()->width / 2)));
    for (std::size_t i = 0; i + 1 < road.size(); ++i) add(MapKind::kRoadLine, 1, offset(road[i]->shape, static_cast<float>(road[i]->width / 2)));
    const bool two_way = edge_ids.count(e.id[0] == '-' ? e.id.substr(1) : "-" + e.id) != 0;
    const auto left = offset(road.back()->shape, static_cast<float>(road.back()->width / 2));
    if (two_way) add(MapKind::kRoadLine, 7, left);
    else add(MapKind::kRoadEdge, 1, left);
  }
  for (const Conn& c : conns) {
    const auto it = lane_feature.find(c.via);
    if (it == lane_feature.end()) continue;
    net.links.push_back({it->second, c.tl, c.index, net.map[static_cast<std::size_t>(it->second)].points.front()});
  }
  return net;
}

TypeSize default_size(const std::string& c) {
  if (c == "pedestrian") return {0.215f, 0.478f, 1.72f, AgentType::kPedestrian};
  if (c == "bicycle") return {1.6f, 0.65f, 1.7f, AgentType::kCyclist};
  if (c == "moped" || c == "motorcycle") return {2.2f, 0.9f, 1.5f, AgentType::kCyclist};
  if (c == "bus" || c == "coach") return {12.f, 2.5f, 3.4f, AgentType::kVehicle};
  if (c == "truck" || c == "trailer" || c == "delivery") return {7.1f, 2.4f, 2.4f, AgentType::kVehicle};
  return {5.f, 1.8f, 1.5f, AgentType::kVehicle};
}

std::map<std::string, TypeSize> read_types(const std::vector<std::string>& paths) {
  std::map<std::string, TypeSize> out;
  for (const auto& path : paths) {
    Xml x(path);
    while (x.next_element()) {
      const std::string n = x.name();
      if (n != "vType" && n != "pType") continue;
      const std::string id = x.attr("id");
      if (id.empty()) x.fail("<" + n + "> without an id");
      TypeSize t = default_size(x.attr("vClass", n == "pType" ? "pedestrian" : "passenger"));
      t.length = static_cast<float>(x.number("length", t.length));
      t.width = static_cast<float>(x.number("width", t.width));
      t.height = static_cast<float>(x.number("height", t.height));
      if (!(t.length > 0 && t.width > 0)) x.fail("type " + id + ": length and width must be positive");
      out[id] = t;
    }
  }
  return out;
}

namespace {

struct Obs {
  std::string id;
  bool person = false;
  std::string type;
  double x = 0, y = 0, angle = 0, speed = 0;
};

struct Frame {
  double time = 0;
  std::vector<Obs> obs;
};

// The type's box: from the type files, else SUMO's defaults (randomTrips'
// DEFAULT_VEHTYPE, DEFAULT_BIKETYPE, DEFAULT_PEDTYPE, or a class named in the id).
TypeSize size_of(const Obs& o, const std::map<std::string, TypeSize>& types) {
  if (const auto it = types.find(o.type); it != types.end()) return it->second;
  if (o.person) return default_size("pedestrian");
  std::string t = o.type;
  std::transform(t.begin(), t.end(), t.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  for (const char* c : {"bicycle", "bike", "bus", "truck", "motorcycle"})
    if (t.find(c) != std::string::npos) return default_size(c == std::string("bike") ? "bicycle" : c);
  return default_size("passenger");
}

Scene window_scene(const Network& net, const std::deque<Frame>& frames, uint64_t index, const std::string& stem, const ImportOptions& opt) {
  Scene s;
  s.scenario_id = "sumo-" + stem + "-" + std::to_string(index);
  std::map<std::string, std::size_t> slot;
  for (int t = 0; t < kSteps; ++t) {
    const Frame& f = frames[static_cast<std::size_t>(t)];
    s.timestamps[t] = f.time;
    for (const Obs& o : f.obs) {
      const std::string key = (o.person ? "p:" : "v:") + o.id;
      auto [it, inserted] = slot.emplace(key, s.agents.size());
      const TypeSize z = size_of(o, opt.types);
      if (inserted) {
        AgentTrack a;
        a.id = static_cast<int32_t>(s.agents.size());
        a.type = z.type;
        a.length = z.length;
        a.width = z.width;
        a.height = z.height;
        s.agents.push_back(a);
      }
      AgentTrack& a = s.agents[it->second];
      const double h = heading_from_sumo_angle(o.angle);
      a.valid[t] = 1;
      a.heading[t] = static_cast<float>(h);
      a.x[t] = static_cast<float>(o.x - 0.5 * z.length * std::cos(h));  // front bumper -> box centre
      a.y[t] = static_cast<float>(o.y - 0.5 * z.length * std::sin(h));
      a.vx[t] = static_cast<float>(o.speed * std::cos(h));
      a.vy[t] = static_cast<float>(o.speed * std::sin(h));
    }
  }
  // The self-driving car: the first vehicle seen at every step.
  for (std::size_t a = 0; a < s.agents.size() && s.sdc_index < 0; ++a) {
    bool all = s.agents[a].type == AgentType::kVehicle;
    for (int t = 0; t < kSteps && all; ++t) all = s.agents[a].valid[t] != 0;
    if (all) s.sdc_index = static_cast<int32_t>(a);
  }
  synth::Rng rng(opt.seed, index, synth::Stream::kSelection);
  synth::select_tracks_to_predict(s.agents, std::vector<uint8_t>(s.agents.size(), 0), rng, synth::GeneratorConfig{});
  // The map around the agents.
  float x0 = 1e30f, y0 = 1e30f, x1 = -1e30f, y1 = -1e30f;
  for (const auto& a : s.agents)
    for (int t = 0; t < kSteps; ++t)
      if (a.valid[t]) x0 = std::min(x0, a.x[t]), x1 = std::max(x1, a.x[t]), y0 = std::min(y0, a.y[t]), y1 = std::max(y1, a.y[t]);
  const float m = static_cast<float>(opt.map_margin_m);
  std::set<int64_t> kept;
  for (const auto& f : net.map) {
    bool near = false;
    for (const auto& p : f.points) near = near || (p.x >= x0 - m && p.x <= x1 + m && p.y >= y0 - m && p.y <= y1 + m);
    if (!near) continue;
    s.map.push_back(f);
    kept.insert(f.id);
  }
  for (const auto& link : net.links) {
    if (!kept.count(link.lane_feature)) continue;
    TrafficSignal g;
    g.lane_id = link.lane_feature;
    g.stop_point = link.stop_point;
    for (int t = 0; t < kSteps; ++t) g.state[t] = static_cast<uint8_t>(net.state(link, s.timestamps[t]));
    s.signals.push_back(g);
  }
  return s;
}

}  // namespace

ImportResult import_fcd(const Network& net, const std::string& fcd_path, const ImportOptions& opt) {
  if (!(opt.stride_seconds >= 0.1)) throw Error("--stride: at least 0.1 s");
  const int stride = std::max(1, static_cast<int>(std::lround(opt.stride_seconds * 10)));
  const std::string stem = std::filesystem::path(fcd_path).stem().string();
  ImportResult res;
  Xml x(fcd_path);
  ShardSink sink(opt.out, opt.scenes_per_shard, opt.producer, "import-sumo");
  std::deque<Frame> frames;
  bool root = false;
  const auto emit = [&] {
    while (frames.size() >= static_cast<std::size_t>(kSteps)) {
      Scene s = window_scene(net, frames, res.scenes, stem, opt);
      res.agents += s.agents.size();
      bool any = false;
      for (const auto& a : s.agents) any = any || a.predict;
      if (any) {  // a window nothing can be predicted in is not a scene
        sink.push(std::move(s));
        ++res.scenes;
      }
      for (int i = 0; i < stride && !frames.empty(); ++i) frames.pop_front();
    }
  };
  {
    while (x.next_element()) {
      const std::string n = x.name();
      if (!root) {
        if (n != "fcd-export") x.fail("not SUMO floating-car data: the root element is <" + n + ">, not <fcd-export>");
        root = true;
      } else if (n == "timestep") {
        const double t = x.number("time");
        if (!frames.empty() && std::fabs(t - frames.back().time - 0.1) > 1e-6)
          x.fail("time " + std::to_string(t) + " follows " + std::to_string(frames.back().time) +
                 ": the FCD must have a 0.1 s step (sumo --step-length 0.1)");
        emit();
        frames.push_back({t, {}});
        ++res.steps;
      } else if (n == "vehicle" || n == "person") {
        if (frames.empty()) x.fail("<" + n + "> outside a <timestep>");
        Obs o;
        o.id = x.attr("id");
        o.person = n == "person";
        o.type = x.attr("type");
        o.x = x.number("x");
        o.y = x.number("y");
        o.angle = x.number("angle");
        o.speed = x.number("speed", 0);
        frames.back().obs.push_back(std::move(o));
      }
    }
  }  // an error on the way leaves the folder as it was
  if (!root) throw Error(fcd_path + ": empty file");
  emit();
  nlohmann::ordered_json run;
  run["steps"] = res.steps;
  sink.finish(std::move(run));
  res.shards = sink.shards();
  return res;
}

}  // namespace trajrobust::sumo
