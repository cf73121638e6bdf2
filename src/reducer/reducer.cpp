#include "trajrobust/reducer.h"

#include <algorithm>
#include <map>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <type_traits>
#include <nlohmann/json.hpp>
#include <numeric>
#include <sstream>

#include "trajrobust/bytes.h"
#include "trajrobust/csv.h"
#include "trajrobust/error.h"
#include "trajrobust/types.h"
#include "trajrobust/waymo_metrics.h"
#include "cell_store.h"

namespace trajrobust {

namespace {

std::string fmt(double v, const char* f = "%.9g") {
  if (!std::isfinite(v)) return "";
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

nlohmann::ordered_json number(double v) { return std::isfinite(v) ? nlohmann::ordered_json(v) : nlohmann::ordered_json(); }

constexpr double kBinEdgeSlack = 1e-9;
constexpr AgentType kReportedTypes[] = {AgentType::kVehicle, AgentType::kPedestrian, AgentType::kCyclist};
constexpr const char* kWaymoFields[] = {"min_ade", "min_fde", "miss_rate", "overlap_rate", "map", "soft_map"};

nlohmann::ordered_json bundle_json(const WaymoBundle& b) {
  const double v[] = {b.min_ade, b.min_fde, b.miss_rate, b.overlap_rate, b.map, b.soft_map};
  nlohmann::ordered_json j;
  j["objects"] = b.objects;
  for (std::size_t i = 0; i < std::size(kWaymoFields); ++i) j[kWaymoFields[i]] = number(v[i]);
  return j;
}

// summary.json's "waymo" of one (model, perturbation): Waymo's metric set per
// object type and per trajectory type at each horizon, the mean over the object
// types that have objects at each horizon, and the mean of those over the
// horizons (the leaderboard's way; docs/metrics.md).
nlohmann::ordered_json waymo_json(const WaymoAccumulator& acc) {
  nlohmann::ordered_json by_type, by_tt, average, overall;
  std::array<std::array<double, std::size(kWaymoFields)>, kHorizons.size()> mean{};
  std::array<int, kHorizons.size()> types{};
  for (AgentType t : kReportedTypes) {
    const auto bundles = acc.by_object_type(t);
    nlohmann::ordered_json j;
    for (std::size_t h = 0; h < kHorizons.size(); ++h) {
      j[kHorizons[h].label] = bundle_json(bundles[h]);
      if (bundles[h].objects == 0) continue;
      const double v[] = {bundles[h].min_ade, bundles[h].min_fde, bundles[h].miss_rate, bundles[h].overlap_rate,
                          bundles[h].map, bundles[h].soft_map};
      for (std::size_t i = 0; i < std::size(kWaymoFields); ++i) mean[h][i] += std::isfinite(v[i]) ? v[i] : 0.0;
      ++types[h];
    }
    by_type[std::string(agent_type_name(t))] = j;
  }
  for (int i = 0; i <= kTrajectoryTypeCount; ++i) {
    const uint8_t tt = i < kTrajectoryTypeCount ? static_cast<uint8_t>(i) : kUnclassified;
    const auto bundles = acc.by_trajectory_type(tt);
    nlohmann::ordered_json j;
    for (std::size_t h = 0; h < kHorizons.size(); ++h) j[kHorizons[h].label] = bundle_json(bundles[h]);
    by_tt[std::string(trajectory_type_name(tt))] = j;
  }
  std::array<double, std::size(kWaymoFields)> over{};
  int horizons = 0;
  for (std::size_t h = 0; h < kHorizons.size(); ++h) {
    nlohmann::ordered_json j;
    j["object_types"] = types[h];
    for (std::size_t i = 0; i < std::size(kWaymoFields); ++i)
      j[kWaymoFields[i]] = number(types[h] ? mean[h][i] / types[h] : std::nan(""));
    average[kHorizons[h].label] = j;
    if (!types[h]) continue;
    for (std::size_t i = 0; i < std::size(kWaymoFields); ++i) over[i] += mean[h][i] / types[h];
    ++horizons;
  }
  for (std::size_t i = 0; i < std::size(kWaymoFields); ++i)
    overall[kWaymoFields[i]] = number(horizons ? over[i] / horizons : std::nan(""));
  nlohmann::ordered_json w;
  w["overall"] = overall;
  w["average"] = average;
  w["by_object_type"] = by_type;
  w["by_trajectory_type"] = by_tt;
  return w;
}

}  // namespace

double percentile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return std::nan("");
  const double pos = q * static_cast<double>(sorted.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
  return sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - static_cast<double>(lo));
}

void check_histogram(const ReducerOptions& o) {
  if (!(o.bin_width > 0) || o.bin_width > o.hist_hi - o.hist_lo)
    throw Error("--bin-width: must be > 0 and at most the histogram range (4 m)");
}

int histogram_bins(const ReducerOptions& o) {
  return static_cast<int>(std::ceil((o.hist_hi - o.hist_lo) / o.bin_width - 1e-9));
}

DeltaStats delta_stats(const std::vector<double>& deltas, const ReducerOptions& o) {
  DeltaStats s;
  s.count = deltas.size();
  const int bins = histogram_bins(o);
  s.counts.assign(static_cast<std::size_t>(bins), 0);
  for (double d : deltas) {
    s.improved += d < -kNoChangeTolerance;
    if (d < o.hist_lo) {
      ++s.underflow;
    } else if (d >= o.hist_hi) {
      ++s.overflow;
    } else {
      // Bin i is [lo + i w, lo + (i+1) w); the tiny bias keeps values on an edge, like 1.0 for
      // w = 0.05, in the upper bin despite 0.05 having no exact binary form.
      const double pos = (d - o.hist_lo) / o.bin_width + kBinEdgeSlack;
      s.counts[std::min(static_cast<std::size_t>(std::max(pos, 0.0)), static_cast<std::size_t>(bins - 1))]++;
    }
  }
  std::vector<double> sorted = deltas;
  std::sort(sorted.begin(), sorted.end());
  s.median = percentile(sorted, 0.5);
  s.p25 = percentile(sorted, 0.25);
  s.p75 = percentile(sorted, 0.75);
  s.share_improved = s.count ? static_cast<double>(s.improved) / static_cast<double>(s.count) : std::nan("");
  return s;
}

std::string histogram_csv_rows(const std::vector<std::string>& prefix, const ReducerOptions& o, uint64_t underflow,
                               const std::vector<uint64_t>& counts, uint64_t overflow) {
  std::string out;
  auto put = [&](std::string lo, std::string hi, uint64_t n) {
    std::vector<std::string> fields = prefix;
    fields.insert(fields.end(), {std::move(lo), std::move(hi), std::to_string(n)});
    out += csv_row(fields);
  };
  put("-inf", fmt(o.hist_lo), underflow);
  for (std::size_t b = 0; b < counts.size(); ++b)
    put(fmt(o.hist_lo + static_cast<double>(b) * o.bin_width),
        fmt(std::min(o.hist_hi, o.hist_lo + static_cast<double>(b + 1) * o.bin_width)), counts[b]);
  put(fmt(o.hist_hi), "inf", overflow);
  return out;
}

const std::vector<std::string>& per_trajectory_columns() {
  static const std::vector<std::string> columns = [] {
    std::vector<std::string> c = {"model", "perturbation", "scenario_id", "agent_id", "agent_type", "scored",
                                  "min_ade", "min_ade_original", "delta", "min_fde"};
    for (const auto& h : kHorizons) c.push_back("min_fde_" + std::string(h.label));
    for (const auto& h : kHorizons) c.push_back("miss_" + std::string(h.label));
    c.push_back("valid_future_steps");
    c.push_back("trajectory_type");
    return c;
  }();
  return columns;
}

namespace {

std::string spill_dir(const ReducerOptions& o) {
  if (!o.spill_dir.empty()) return o.spill_dir;
  const char* tmp = std::getenv("TMPDIR");
  return tmp && *tmp ? tmp : "/tmp";
}

}  // namespace

Reducer::Reducer(std::vector<ReducerColumn> models, std::vector<ReducerColumn> perturbations, ReducerOptions options)
    : models_(std::move(models)), perts_(std::move(perturbations)), options_(std::move(options)) {
  if (perts_.empty() || perts_[0].name != "original") throw Error("internal: the reducer's first perturbation must be original");
  check_histogram(options_);
  cells_ = std::make_unique<CellStore>(models_.size() * perts_.size(), options_.memory_budget, spill_dir(options_));
}

Reducer::Reducer(Reducer&&) noexcept = default;
Reducer& Reducer::operator=(Reducer&&) noexcept = default;
Reducer::~Reducer() = default;

bool Reducer::spilled() const { return cells_->spilled(); }

uint32_t Reducer::intern(const std::string& scenario_id) {
  if (scenarios_.empty() || scenarios_.back() != scenario_id) scenarios_.push_back(scenario_id);
  return static_cast<uint32_t>(scenarios_.size() - 1);
}

int Reducer::histogram_bins() const { return trajrobust::histogram_bins(options_); }

void Reducer::add(TrajectoryKey key, std::span<const TrajectoryMetrics> metrics) {
  if (metrics.size() != models_.size() * perts_.size()) throw Error("internal: reducer got the wrong number of metrics");
  keys_.push_back({intern(key.scenario_id), key.agent_id, key.type, key.trajectory_type});
  cells_->append(metrics.data(), 1);
}

void Reducer::merge(const Reducer& other) {
  auto names = [](const std::vector<ReducerColumn>& c) {
    std::vector<std::string> n;
    for (const auto& x : c) n.push_back(x.name);
    return n;
  };
  if (names(models_) != names(other.models_) || names(perts_) != names(other.perts_) ||
      options_.bin_width != other.options_.bin_width)
    throw Error("cannot merge reductions of different models, perturbations or histogram bins");
  if (&other == this) throw Error("internal: a reduction merged into itself");
  for (const Key& k : other.keys_) keys_.push_back({intern(other.scenario(k)), k.agent_id, k.type, k.trajectory_type});
  other.cells_->scan([&](std::size_t, const TrajectoryMetrics* rows, std::size_t n) { cells_->append(rows, n); });
}

namespace {

// to_bytes' layout: "TRRD", a version, the columns and options, then the keys
// and the metrics as the structs they are (both ends run the same build, which
// a distributed command checks before any work).
constexpr char kReducerMagic[4] = {'T', 'R', 'R', 'D'};
constexpr uint32_t kReducerVersion = 1;
static_assert(std::is_trivially_copyable_v<TrajectoryMetrics>);

}  // namespace

std::string Reducer::to_bytes() const {
  ByteWriter w;
  w.out.append(kReducerMagic, sizeof kReducerMagic);
  w.put(kReducerVersion);
  w.put(static_cast<uint32_t>(sizeof(TrajectoryMetrics)));
  for (const auto* cols : {&models_, &perts_}) {
    w.put(static_cast<uint32_t>(cols->size()));
    for (const auto& c : *cols) {
      w.put_string(c.name);
      w.put(c.bits);
    }
  }
  w.put(options_.bin_width);
  w.put(options_.hist_lo);
  w.put(options_.hist_hi);
  w.put(static_cast<uint64_t>(keys_.size()));
  const std::size_t row_bytes = cells_->row_cells() * sizeof(TrajectoryMetrics);
  w.out.reserve(w.out.size() + keys_.size() * (32 + row_bytes));
  for (const auto& k : keys_) {
    w.put_string(scenario(k));
    w.put(k.agent_id);
    w.put(k.type);
    w.put(k.trajectory_type);
  }
  cells_->scan([&](std::size_t, const TrajectoryMetrics* rows, std::size_t n) {
    w.out.append(reinterpret_cast<const char*>(rows), n * row_bytes);
  });
  return std::move(w.out);
}

Reducer Reducer::from_bytes(const std::string& bytes, const std::string& where) {
  ByteReader r{bytes, where, "a partial reduction"};
  r.need(sizeof kReducerMagic);
  if (std::memcmp(bytes.data(), kReducerMagic, sizeof kReducerMagic) != 0) throw Error(where + ": not a partial reduction");
  r.at = sizeof kReducerMagic;
  if (r.get<uint32_t>() != kReducerVersion || r.get<uint32_t>() != sizeof(TrajectoryMetrics))
    throw Error(where + ": a partial reduction of another version of trajrobust");
  std::vector<ReducerColumn> cols[2];
  for (auto& c : cols) {
    const auto n = r.get<uint32_t>();
    r.need(n);  // at least a byte each: a hostile count cannot allocate
    for (uint32_t i = 0; i < n; ++i) {
      ReducerColumn col;
      col.name = r.get_string();
      col.bits = r.get<uint32_t>();
      c.push_back(std::move(col));
    }
  }
  ReducerOptions o;
  o.bin_width = r.get<double>();
  o.hist_lo = r.get<double>();
  o.hist_hi = r.get<double>();
  Reducer out(std::move(cols[0]), std::move(cols[1]), o);
  const auto n = r.get<uint64_t>();
  const std::size_t per = out.models_.size() * out.perts_.size();
  const std::size_t key_bytes = sizeof(uint32_t) + sizeof(int32_t) + 2;
  if (n > (bytes.size() - r.at) / (key_bytes + per * sizeof(TrajectoryMetrics)))
    throw Error(where + ": a partial reduction cut short (" + std::to_string(n) + " trajectories announced)");
  out.keys_.resize(static_cast<std::size_t>(n));
  for (auto& k : out.keys_) {
    k.scenario = out.intern(r.get_string());
    k.agent_id = r.get<int32_t>();
    k.type = r.get<uint8_t>();
    k.trajectory_type = r.get<uint8_t>();
  }
  const std::size_t m = static_cast<std::size_t>(n) * per;
  r.need(m * sizeof(TrajectoryMetrics));
  // Row by row: the bytes need not be aligned for TrajectoryMetrics.
  std::vector<TrajectoryMetrics> row(per);
  for (std::size_t i = 0; i < static_cast<std::size_t>(n) && per > 0; ++i) {
    std::memcpy(static_cast<void*>(row.data()), bytes.data() + r.at + i * per * sizeof(TrajectoryMetrics),
                per * sizeof(TrajectoryMetrics));
    out.cells_->append(row.data(), 1);
  }
  r.at += m * sizeof(TrajectoryMetrics);
  if (r.at != bytes.size()) throw Error(where + ": " + std::to_string(bytes.size() - r.at) + " bytes after a partial reduction");
  return out;
}

void Reducer::add_models(const Reducer& other) {
  auto names = [](const std::vector<ReducerColumn>& c) {
    std::vector<std::string> n;
    for (const auto& x : c) n.push_back(x.name);
    return n;
  };
  if (names(perts_) != names(other.perts_) || options_.bin_width != other.options_.bin_width)
    throw Error("cannot join the models of reductions of different perturbations or histogram bins");
  for (const auto& m : other.models_)
    for (const auto& n : models_)
      if (m.name == n.name) throw Error("model '" + m.name + "' is in both reductions");
  if (keys_.size() != other.keys_.size())
    throw Error("cannot join the models of reductions of different trajectories (" + std::to_string(keys_.size()) + " and " +
                std::to_string(other.keys_.size()) + ")");
  std::map<std::pair<std::string_view, int32_t>, std::size_t> in_other;
  for (std::size_t j = 0; j < other.keys_.size(); ++j)
    in_other.emplace(std::make_pair(std::string_view(other.scenario(other.keys_[j])), other.keys_[j].agent_id), j);
  const std::size_t na = models_.size(), nb = other.models_.size(), np = perts_.size();
  auto joined = std::make_unique<CellStore>((na + nb) * np, options_.memory_budget, spill_dir(options_));
  std::vector<TrajectoryMetrics> row((na + nb) * np);
  cells_->scan([&](std::size_t first, const TrajectoryMetrics* rows, std::size_t n) {
    for (std::size_t r = 0; r < n; ++r) {
      const Key& k = keys_[first + r];
      const auto it = in_other.find({scenario(k), k.agent_id});
      if (it == in_other.end())
        throw Error("cannot join the models: trajectory " + scenario(k) + "/" + std::to_string(k.agent_id) +
                    " is in one reduction only");
      std::copy_n(rows + r * na * np, na * np, row.begin());
      other.cells_->read_row(it->second, row.data() + na * np);
      joined->append(row.data(), 1);
    }
  });
  models_.insert(models_.end(), other.models_.begin(), other.models_.end());
  cells_ = std::move(joined);
}

// order[k]: the trajectory at canonical position k; rank[t]: the position of trajectory t.
struct Reducer::Order {
  std::vector<std::size_t> order, rank;
};

Reducer::Order Reducer::canonical_order() const {
  // Each interned scenario's place among the distinct ids (a scenario may be interned twice).
  std::vector<uint32_t> by_name(scenarios_.size()), place(scenarios_.size());
  std::iota(by_name.begin(), by_name.end(), uint32_t{0});
  std::sort(by_name.begin(), by_name.end(), [&](uint32_t a, uint32_t b) { return scenarios_[a] < scenarios_[b]; });
  for (std::size_t i = 0, p = 0; i < by_name.size(); ++i) {
    if (i > 0 && scenarios_[by_name[i]] != scenarios_[by_name[i - 1]]) ++p;
    place[by_name[i]] = static_cast<uint32_t>(p);
  }
  Order o;
  o.order.resize(keys_.size());
  std::iota(o.order.begin(), o.order.end(), std::size_t{0});
  std::stable_sort(o.order.begin(), o.order.end(), [&](std::size_t a, std::size_t b) {
    const uint32_t sa = place[keys_[a].scenario], sb = place[keys_[b].scenario];
    if (sa != sb) return sa < sb;
    return keys_[a].agent_id < keys_[b].agent_id;
  });
  o.rank.resize(keys_.size());
  for (std::size_t k = 0; k < o.order.size(); ++k) o.rank[o.order[k]] = k;
  return o;
}

// One pass over the store, keeping one cell of each row: the memory of a
// column, not of the whole reduction.
std::vector<TrajectoryMetrics> Reducer::column(std::size_t model, std::size_t pert, const Order& order) const {
  std::vector<TrajectoryMetrics> col(keys_.size());
  const std::size_t cell = model * perts_.size() + pert, width = cells_->row_cells();
  cells_->scan([&](std::size_t first, const TrajectoryMetrics* rows, std::size_t n) {
    for (std::size_t r = 0; r < n; ++r) col[order.rank[first + r]] = rows[r * width + cell];
  });
  return col;
}

void Reducer::for_each_pair(const Order& order, const PairFn& fn) const {
  for (std::size_t mi = 0; mi < models_.size(); ++mi) {
    const auto original = column(mi, 0, order);
    for (std::size_t pi = 0; pi < perts_.size(); ++pi) {
      if (pi == 0) {
        fn(mi, pi, original, original);
        continue;
      }
      fn(mi, pi, original, column(mi, pi, order));
    }
  }
}

void Reducer::write_per_trajectory_csv(const std::function<void(const std::string&)>& sink) const {
  write_per_trajectory_csv(canonical_order(), sink);
}

// per_trajectory.csv, canonical order, model-major, in per_trajectory_columns()
// order, handed to `sink` a few hundred kB at a time.
void Reducer::write_per_trajectory_csv(const Order& order, const std::function<void(const std::string&)>& sink) const {
  constexpr std::size_t kChunk = 1 << 18;
  std::string csv = csv_row(per_trajectory_columns());
  std::vector<std::string> fields;
  for_each_pair(order, [&](std::size_t mi, std::size_t pi, const auto& original, const auto& perturbed) {
    for (std::size_t k = 0; k < order.order.size(); ++k) {
      const std::size_t t = order.order[k];
      const auto& p = perturbed[k];
      const auto& o = original[k];
      const bool scored = p.scored && o.scored;
      const auto when_scored = [scored](std::string v) { return scored ? v : std::string(); };
      fields = {models_[mi].name, perts_[pi].name, scenario(keys_[t]), std::to_string(keys_[t].agent_id),
                std::string(agent_type_name(static_cast<AgentType>(keys_[t].type))), scored ? "1" : "0",
                when_scored(fmt(p.min_ade)), when_scored(fmt(o.min_ade)),
                when_scored(fmt(static_cast<double>(p.min_ade) - static_cast<double>(o.min_ade))),
                when_scored(fmt(p.min_fde.back()))};
      for (float f : p.min_fde) fields.push_back(when_scored(fmt(f)));
      for (int8_t m : p.miss) fields.push_back(scored && m >= 0 ? std::to_string(m) : "");
      fields.push_back(std::to_string(static_cast<int>(p.valid_future)));
      fields.emplace_back(trajectory_type_name(keys_[t].trajectory_type));
      csv += csv_row(fields);
      if (csv.size() >= kChunk) {
        sink(csv);
        csv.clear();
      }
    }
  });
  if (!csv.empty()) sink(csv);
}

RunOutputs Reducer::render(const std::string& config_json, bool with_per_trajectory) const {
  const auto order = canonical_order();
  RunOutputs out;
  nlohmann::ordered_json summary;
  summary["config"] = nlohmann::ordered_json::parse(config_json);
  summary["trajectories"] = keys_.size();
  nlohmann::ordered_json results = nlohmann::ordered_json::array();
  std::ostringstream hist;
  hist << csv_row({"model", "perturbation", "bin_lo", "bin_hi", "count"});

  // table.md cells: [model][pert] = (minADE, delta, pct) or a dash.
  std::vector<std::vector<nlohmann::ordered_json>> table(models_.size(), std::vector<nlohmann::ordered_json>(perts_.size()));

  for_each_pair(order, [&](std::size_t mi, std::size_t pi, const auto& original, const auto& perturbed) {
    // Trajectories scored both on original and on perturbed input, in canonical order.
    double sum = 0, sum_orig = 0;
    std::vector<double> deltas;
    std::size_t excluded = 0;
    struct TypeAcc {
      std::size_t n = 0;
      double sum = 0, sum_orig = 0;
    };
    std::array<TypeAcc, kAgentTypeCount> by_type{};
    struct HorizonAcc {
      std::size_t n = 0, n_orig = 0, miss = 0, miss_orig = 0;
      double fde = 0, fde_orig = 0;
    };
    std::array<HorizonAcc, kHorizons.size()> by_h{};
    std::array<TypeAcc, kTrajectoryTypeCount + 1> by_tt{};  // the last: unclassified
    WaymoAccumulator waymo;
    for (std::size_t k = 0; k < order.order.size(); ++k) {
      const std::size_t t = order.order[k];
      const auto& p = perturbed[k];
      const auto& o = original[k];
      if (!p.scored || !o.scored) {
        ++excluded;
        continue;
      }
      sum += p.min_ade;
      sum_orig += o.min_ade;
      const double d = static_cast<double>(p.min_ade) - static_cast<double>(o.min_ade);
      deltas.push_back(d);
      auto& ta = by_type[keys_[t].type < kAgentTypeCount ? keys_[t].type : 0];
      ++ta.n;
      ta.sum += p.min_ade;
      ta.sum_orig += o.min_ade;
      auto& tt = by_tt[std::min<std::size_t>(keys_[t].trajectory_type, kTrajectoryTypeCount)];
      ++tt.n;
      tt.sum += p.min_ade;
      tt.sum_orig += o.min_ade;
      waymo.add(keys_[t].type, keys_[t].trajectory_type, p);
      for (std::size_t h = 0; h < kHorizons.size(); ++h) {
        if (p.miss[h] >= 0) {
          ++by_h[h].n;
          by_h[h].fde += p.min_fde[h];
          by_h[h].miss += static_cast<std::size_t>(p.miss[h]);
        }
        if (o.miss[h] >= 0) {
          ++by_h[h].n_orig;
          by_h[h].fde_orig += o.min_fde[h];
          by_h[h].miss_orig += static_cast<std::size_t>(o.miss[h]);
        }
      }
    }
    const std::size_t n = deltas.size();
    const double mean = n ? sum / n : std::nan(""), mean_orig = n ? sum_orig / n : std::nan("");
    const double delta = mean - mean_orig;
    const double pct = mean_orig > 0 ? 100.0 * delta / mean_orig : std::nan("");
    const DeltaStats ds = delta_stats(deltas, options_);
    const std::size_t underflow = ds.underflow, overflow = ds.overflow;
    const auto& counts = ds.counts;

    nlohmann::ordered_json r;
    r["model"] = models_[mi].name;
    r["perturbation"] = perts_[pi].name;
    r["count"] = n;
    r["excluded"] = excluded;
    r["min_ade"] = number(mean);
    r["min_ade_original"] = number(mean_orig);
    r["delta"] = number(delta);
    r["pct_delta"] = number(pct);
    r["median_delta"] = number(ds.median);
    r["p25_delta"] = number(ds.p25);
    r["p75_delta"] = number(ds.p75);
    r["share_improved"] = number(ds.share_improved);
    r["model_uses_perturbed_input"] = (models_[mi].bits & perts_[pi].bits) != 0;
    // One group's minADE before and after, its Δ and %Δ.
    const auto group_json = [&](const TypeAcc& ta) {
      const double m = ta.n ? ta.sum / ta.n : std::nan(""), mo = ta.n ? ta.sum_orig / ta.n : std::nan("");
      return nlohmann::ordered_json{{"count", ta.n},
                                    {"min_ade", number(m)},
                                    {"min_ade_original", number(mo)},
                                    {"delta", number(m - mo)},
                                    {"pct_delta", number(mo > 0 ? 100.0 * (m - mo) / mo : std::nan(""))}};
    };
    nlohmann::ordered_json types;
    for (AgentType at_ : kReportedTypes) types[std::string(agent_type_name(at_))] = group_json(by_type[static_cast<int>(at_)]);
    r["by_type"] = types;
    nlohmann::ordered_json ttypes;
    for (std::size_t i = 0; i <= kTrajectoryTypeCount; ++i)
      ttypes[std::string(trajectory_type_name(i < kTrajectoryTypeCount ? static_cast<uint8_t>(i) : kUnclassified))] =
          group_json(by_tt[i]);
    r["by_trajectory_type"] = ttypes;
    nlohmann::ordered_json horizons;
    for (std::size_t h = 0; h < kHorizons.size(); ++h) {
      const auto& a = by_h[h];
      horizons[kHorizons[h].label] = {
          {"count", a.n},
          {"min_fde", number(a.n ? a.fde / a.n : std::nan(""))},
          {"min_fde_original", number(a.n_orig ? a.fde_orig / a.n_orig : std::nan(""))},
          {"miss_rate", number(a.n ? static_cast<double>(a.miss) / a.n : std::nan(""))},
          {"miss_rate_original", number(a.n_orig ? static_cast<double>(a.miss_orig) / a.n_orig : std::nan(""))}};
    }
    r["by_horizon"] = horizons;
    r["waymo"] = waymo_json(waymo);
    r["histogram"] = {{"bin_lo", options_.hist_lo}, {"bin_width", options_.bin_width}, {"underflow", underflow},
                      {"overflow", overflow}, {"counts", counts}};
    results.push_back(r);
    table[mi][pi] = r;

    hist << histogram_csv_rows({models_[mi].name, perts_[pi].name}, options_, underflow, counts, overflow);
  });
  summary["results"] = results;
  out.summary_json = summary.dump(2) + "\n";
  out.histograms_csv = hist.str();

  if (with_per_trajectory) write_per_trajectory_csv(order, [&](const std::string& rows) { out.per_trajectory_csv += rows; });

  // table.md: the study's Table 1 layout.
  std::ostringstream md;
  md << "| Model | Original |";
  for (std::size_t pi = 1; pi < perts_.size(); ++pi) md << " " << perts_[pi].name << " | Δ | %Δ |";
  md << "\n|---|---|";
  for (std::size_t pi = 1; pi < perts_.size(); ++pi) md << "---|---|---|";
  md << "\n";
  auto cell = [](const nlohmann::ordered_json& v, const char* f) {
    return v.is_number() ? fmt(v.get<double>(), f) : std::string("n/a");
  };
  for (std::size_t mi = 0; mi < models_.size(); ++mi) {
    md << "| " << models_[mi].name << " | " << cell(table[mi][0]["min_ade"], "%.2f") << " |";
    for (std::size_t pi = 1; pi < perts_.size(); ++pi) {
      const auto& r = table[mi][pi];
      if (!r["model_uses_perturbed_input"].get<bool>()) {
        md << " - | - | - |";
        continue;
      }
      md << " " << cell(r["min_ade"], "%.2f") << " | " << cell(r["delta"], "%.2f") << " | " << cell(r["pct_delta"], "%.2f")
         << "% |";
    }
    md << "\n";
  }
  md << "\nminADE in metres over " << keys_.size()
     << " trajectories; Δ = perturbed − original, %Δ = Δ / original. A dash: the model does not use the input the "
        "perturbation changes (its numbers are still in summary.json).\n";

  // Waymo's metric set, the leaderboard's overall value of each (docs/metrics.md).
  md << "\n### Waymo's metrics\n\n| Model | Perturbation | minADE | minFDE | Miss rate | Overlap rate | mAP | Soft mAP |\n"
     << "|---|---|---|---|---|---|---|---|\n";
  for (std::size_t mi = 0; mi < models_.size(); ++mi)
    for (std::size_t pi = 0; pi < perts_.size(); ++pi) {
      const auto& o = table[mi][pi]["waymo"]["overall"];
      md << "| " << models_[mi].name << " | " << perts_[pi].name << " | " << cell(o["min_ade"], "%.2f") << " | "
         << cell(o["min_fde"], "%.2f") << " | " << cell(o["miss_rate"], "%.3f") << " | " << cell(o["overlap_rate"], "%.3f")
         << " | " << cell(o["map"], "%.3f") << " | " << cell(o["soft_map"], "%.3f") << " |\n";
    }
  md << "\nWaymo's definitions on the 2 Hz grid, the mean over the object types with objects and over the 3, 5 and 8 s "
        "horizons; per type, per trajectory type and per horizon in summary.json.\n";

  // The minADE change per trajectory type (Waymo's ClassifyTrack of the ground truth).
  if (perts_.size() > 1) {
    md << "\n### %Δ minADE by trajectory type\n\n| Model | Perturbation |";
    const auto& counts = table.front().front()["by_trajectory_type"];
    for (const auto& [name, v] : counts.items()) md << " " << name << " (" << v["count"].get<uint64_t>() << ") |";
    md << "\n|---|---|";
    for (std::size_t i = 0; i < counts.size(); ++i) md << "---|";
    md << "\n";
    for (std::size_t mi = 0; mi < models_.size(); ++mi)
      for (std::size_t pi = 1; pi < perts_.size(); ++pi) {
        if (!table[mi][pi]["model_uses_perturbed_input"].get<bool>()) continue;
        md << "| " << models_[mi].name << " | " << perts_[pi].name << " |";
        for (const auto& [name, v] : table[mi][pi]["by_trajectory_type"].items()) {
          const std::string c = cell(v["pct_delta"], "%.1f");
          md << " " << c << (c == "n/a" ? "" : "%") << " |";
        }
        md << "\n";
      }
    md << "\nIn parentheses: the trajectories of each type scored on the original input by the first model.\n";
  }
  out.table_md = md.str();
  return out;
}

}  // namespace trajrobust
