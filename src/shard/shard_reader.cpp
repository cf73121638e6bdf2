// Opening a shard: map it, check the header and directory, and hand out
// columns in place. Every check names the file and the problem.
#include <fcntl.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <mutex>
#include <nlohmann/json.hpp>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#include "trajrobust/checksum.h"
#include "trajrobust/error.h"
#include "trajrobust/shard.h"

namespace trajrobust {

using shard::Column;
using shard::kColumns;

namespace {

// The fuzz build (-DTRAJROBUST_FUZZ=ON defines libFuzzer's convention,
// FUZZING_BUILD_MODE_UNSAFE_FOR_PRODUCTION) reads past checksum mismatches, so
// mutated inputs reach the checks behind them (docs/reliability.md).
#ifdef FUZZING_BUILD_MODE_UNSAFE_FOR_PRODUCTION
constexpr bool kFuzzing = true;
#else
constexpr bool kFuzzing = false;
#endif

template <class T>
T load(const std::byte* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

// A shard truncated on disk while mapped makes reading its lost pages a SIGBUS
// (the kernel's rule for file mappings). The handler names the file from this
// table of open mappings and exits with one line, as for any other bad input.
struct Mapping {
  std::atomic<uintptr_t> begin{0}, end{0};
  char path[240] = {};
};
Mapping g_mappings[256];
std::mutex g_mappings_mu;

void on_sigbus(int, siginfo_t* info, void*) {
  const auto at = reinterpret_cast<uintptr_t>(info->si_addr);
  const char* path = "a mapped data file";
  for (const auto& m : g_mappings)
    if (at >= m.begin.load(std::memory_order_relaxed) && at < m.end.load(std::memory_order_relaxed)) path = m.path;
  const char head[] = "trajrobust: error: ";
  const char tail[] = ": truncated on disk while it was read (SIGBUS); nothing was written\n";
  ssize_t ignored = ::write(2, head, sizeof head - 1);
  ignored = ::write(2, path, std::strlen(path));
  ignored = ::write(2, tail, sizeof tail - 1);
  (void)ignored;
  ::_exit(1);
}

void register_mapping(const void* base, std::size_t size, const std::string& path) {
  static std::once_flag installed;
  std::call_once(installed, [] {
    struct sigaction sa {};
    sa.sa_sigaction = on_sigbus;
    sa.sa_flags = SA_SIGINFO;
    sigemptyset(&sa.sa_mask);
    ::sigaction(SIGBUS, &sa, nullptr);
  });
  std::lock_guard<std::mutex> lock(g_mappings_mu);
  for (auto& m : g_mappings)
    if (m.begin.load() == 0) {
      std::snprintf(m.path, sizeof m.path, "%s", path.c_str());
      m.end.store(reinterpret_cast<uintptr_t>(base) + size);
      m.begin.store(reinterpret_cast<uintptr_t>(base));
      return;
    }
}

void unregister_mapping(const void* base) {
  std::lock_guard<std::mutex> lock(g_mappings_mu);
  for (auto& m : g_mappings)
    if (m.begin.load() == reinterpret_cast<uintptr_t>(base)) {
      m.begin.store(0);
      m.end.store(0);
      return;
    }
}

}  // namespace

Shard::~Shard() {
  if (base_ == nullptr) return;
  unregister_mapping(base_);
  ::munmap(const_cast<std::byte*>(base_), size_);
}

std::shared_ptr<const Shard> Shard::open(const std::string& path, Verify verify) {
  std::shared_ptr<Shard> s(new Shard());
  s->path_ = path;
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) fail(path, std::string("cannot open: ") + std::strerror(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    fail(path, "not a regular file");
  }
  s->size_ = static_cast<uint64_t>(st.st_size);
  if (s->size_ < shard::kFixedHeaderBytes) {
    ::close(fd);
    fail(path, "truncated: " + std::to_string(s->size_) + " bytes, smaller than the 64-byte header");
  }
  void* m = ::mmap(nullptr, s->size_, PROT_READ, MAP_SHARED, fd, 0);
  ::close(fd);
  if (m == MAP_FAILED) fail(path, std::string("mmap failed: ") + std::strerror(errno));
  s->base_ = static_cast<const std::byte*>(m);
  register_mapping(m, s->size_, path);

  const std::byte* h = s->base_;
  if (std::memcmp(h, shard::kMagic, sizeof shard::kMagic) != 0) fail(path, "not a trajrobust shard (bad magic)");
  const auto version = load<uint32_t>(h + 8);
  if (version != shard::kFormatVersion)
    fail(path, "unsupported shard version " + std::to_string(version) + " (this build reads version " +
                   std::to_string(shard::kFormatVersion) + ")");
  const auto dir_offset = load<uint64_t>(h + 16);
  const auto dir_length = load<uint64_t>(h + 24);
  const auto dir_crc = load<uint32_t>(h + 32);
  const auto declared_size = load<uint64_t>(h + 40);
  if (declared_size > s->size_)
    fail(path, "truncated: header says " + std::to_string(declared_size) + " bytes, file has " + std::to_string(s->size_));
  if (declared_size < s->size_)
    fail(path, "trailing bytes: header says " + std::to_string(declared_size) + " bytes, file has " +
                   std::to_string(s->size_));
  if (dir_offset < shard::kFixedHeaderBytes || dir_offset > s->size_ || dir_length > s->size_ - dir_offset)
    fail(path, "directory lies outside the file");
  const std::string_view dir(reinterpret_cast<const char*>(h + dir_offset), dir_length);
  if (crc32(dir.data(), dir.size()) != dir_crc && !kFuzzing) fail(path, "directory checksum mismatch");
  s->parse_directory(dir);
  s->check_structure();
  if (verify == Verify::kFull) s->check_contents();
  return s;
}

void Shard::parse_directory(std::string_view text) {
  nlohmann::json dir;
  try {
    dir = nlohmann::json::parse(text);
  } catch (const std::exception& e) {
    fail(path_, std::string("directory is not valid JSON: ") + e.what());
  }
  auto field = [&](const nlohmann::json& obj, const char* key, const std::string& ctx) -> const nlohmann::json& {
    if (!obj.is_object() || !obj.contains(key)) fail(path_, ctx + "missing field '" + key + "'");
    return obj.at(key);
  };
  auto as_u64 = [&](const nlohmann::json& v, const std::string& what) -> uint64_t {
    if (!v.is_number_unsigned()) fail(path_, what + " is not a non-negative integer");
    return v.get<uint64_t>();
  };
  if (as_u64(field(dir, "steps", "directory: "), "directory 'steps'") != static_cast<uint64_t>(kSteps))
    fail(path_, "directory: steps is not " + std::to_string(kSteps));
  const auto& jcounts = field(dir, "counts", "directory: ");
  for (int t = 0; t < shard::kTableCount; ++t) {
    const std::string key(shard::kTableNames[t]);
    counts_[t] = as_u64(field(jcounts, key.c_str(), "directory counts: "), "count '" + key + "'");
  }
  if (dir.contains("producer") && dir["producer"].is_string()) producer_ = dir["producer"].get<std::string>();
  if (counts_[static_cast<int>(shard::Table::kScenes)] == 0) fail(path_, "shard has no scenes");

  const auto& jcols = field(dir, "columns", "directory: ");
  if (!jcols.is_array()) fail(path_, "directory: 'columns' is not an array");
  std::array<bool, shard::kColumnCount> seen{};
  for (const auto& jc : jcols) {
    const auto& jname = field(jc, "name", "directory column: ");
    if (!jname.is_string()) fail(path_, "directory column: name is not a string");
    const std::string name = jname.get<std::string>();
    int c = 0;
    while (c < shard::kColumnCount && kColumns[c].name != name) ++c;
    if (c == shard::kColumnCount) continue;  // a column this version does not know: skipped
    const std::string ctx = "column '" + name + "': ";
    const auto& spec = kColumns[c];
    ColumnInfo& info = columns_[c];
    info.name = name;
    const auto& jdtype = field(jc, "dtype", ctx);
    const std::string want = std::string("<") + std::string(shard::dtype_name(spec.dtype));
    if (!jdtype.is_string() || jdtype.get<std::string>() != want)
      fail(path_, ctx + "dtype " + jdtype.dump() + ", expected \"" + want + "\"");
    info.dtype = spec.dtype;
    const auto& jshape = field(jc, "shape", ctx);
    if (!jshape.is_array()) fail(path_, ctx + "shape is not an array");
    for (const auto& d : jshape) info.shape.push_back(as_u64(d, ctx + "shape entry"));
    const uint64_t rows = counts_[static_cast<int>(spec.table)] + (spec.offsets ? 1 : 0);
    const std::vector<uint64_t> expect =
        spec.inner == 1 ? std::vector<uint64_t>{rows} : std::vector<uint64_t>{rows, static_cast<uint64_t>(spec.inner)};
    if (info.shape != expect) fail(path_, ctx + "shape does not match the directory's counts");
    info.offset = as_u64(field(jc, "offset", ctx), ctx + "offset");
    info.nbytes = as_u64(field(jc, "nbytes", ctx), ctx + "nbytes");
    const uint64_t crc = as_u64(field(jc, "crc32", ctx), ctx + "crc32");
    if (crc > UINT32_MAX) fail(path_, ctx + "crc32 out of range");
    info.crc32 = static_cast<uint32_t>(crc);
    if (info.nbytes != rows * static_cast<uint64_t>(spec.inner) * shard::dtype_size(spec.dtype))
      fail(path_, ctx + "nbytes does not match its shape");
    if (info.offset % kColumnAlignment != 0) fail(path_, ctx + "offset is not 64-byte aligned");
    if (info.offset > size_ || info.nbytes > size_ - info.offset) fail(path_, ctx + "data lies outside the file");
    seen[c] = true;
  }
  for (int c = 0; c < shard::kColumnCount; ++c)
    if (!seen[c]) fail(path_, "directory: missing column '" + std::string(kColumns[c].name) + "'");
}

void Shard::check_dtype(Column c, shard::DType t) const {
  if (kColumns[c].dtype != t) throw Error("internal: column " + std::string(kColumns[c].name) + " read with the wrong type");
}

void Shard::check_structure() const {
  // CSR offsets: start at 0, never decrease, end at the target table's count.
  auto check_offsets = [&](Column c, shard::Table target) {
    const auto off = column<uint32_t>(c);
    const uint64_t n = count(target);
    if (off.front() != 0) fail(path_, "column '" + std::string(kColumns[c].name) + "': does not start at 0");
    for (std::size_t i = 1; i < off.size(); ++i)
      if (off[i] < off[i - 1])
        fail(path_, "column '" + std::string(kColumns[c].name) + "': decreases at row " + std::to_string(i));
    if (off.back() != n)
      fail(path_, "column '" + std::string(kColumns[c].name) + "': ends at " + std::to_string(off.back()) + ", table has " +
                      std::to_string(n) + " rows");
  };
  check_offsets(shard::kSceneIdOffsets, shard::Table::kIdBytes);
  check_offsets(shard::kSceneAgentOffsets, shard::Table::kAgents);
  check_offsets(shard::kSceneFeatureOffsets, shard::Table::kFeatures);
  check_offsets(shard::kSceneSignalOffsets, shard::Table::kSignals);
  check_offsets(shard::kFeaturePointOffsets, shard::Table::kPoints);

  const auto cur = column<int32_t>(shard::kSceneCurrentStep);
  const auto sdc = column<int32_t>(shard::kSceneSdcIndex);
  const auto agent_off = column<uint32_t>(shard::kSceneAgentOffsets);
  const auto feat_off = column<uint32_t>(shard::kSceneFeatureOffsets);
  const auto sig_off = column<uint32_t>(shard::kSceneSignalOffsets);
  const auto sig_feature = column<int32_t>(shard::kSignalFeature);
  for (uint32_t s = 0; s < num_scenes(); ++s) {
    const std::string where = "scene " + std::to_string(s) + ": ";
    if (cur[s] < 0 || cur[s] >= kSteps) fail(path_, where + "current_step " + std::to_string(cur[s]) + " out of range");
    const auto n_agents = static_cast<int64_t>(agent_off[s + 1] - agent_off[s]);
    if (sdc[s] < -1 || sdc[s] >= n_agents) fail(path_, where + "sdc_index " + std::to_string(sdc[s]) + " out of range");
    const auto n_feat = static_cast<int64_t>(feat_off[s + 1] - feat_off[s]);
    for (uint32_t g = sig_off[s]; g < sig_off[s + 1]; ++g)
      if (sig_feature[g] < -1 || sig_feature[g] >= n_feat)
        fail(path_, where + "signal " + std::to_string(g) + " refers to map feature " + std::to_string(sig_feature[g]) +
                        " outside the scene");
  }
}

void Shard::check_contents() const {
  // Checksums (column by column) and values in parallel: a full check is a pass
  // over every byte, and the sweep pays it for every shard. Errors are reported
  // in a fixed order (the first bad column, then the first bad value) whatever
  // the threads did first.
  std::array<bool, shard::kColumnCount> bad{};
  std::string value_error;
  tbb::parallel_invoke(
      [&] {
        tbb::parallel_for(0, static_cast<int>(shard::kColumnCount), [&](int c) {
          const auto& info = columns_[c];
          bad[c] = crc32(base_ + info.offset, info.nbytes) != info.crc32;
        });
      },
      [&] {
        try {
          check_values();
        } catch (const Error& e) {
          value_error = e.what();
        }
      });
  for (int c = 0; c < shard::kColumnCount; ++c)
    if (bad[c] && !kFuzzing) fail(path_, "column '" + columns_[c].name + "': checksum mismatch (data corrupted)");
  if (!value_error.empty()) throw Error(value_error);
}

void Shard::check_values() const {
  const auto type = column<uint8_t>(shard::kAgentType);
  const auto valid = column<uint8_t>(shard::kAgentValid);
  const Column state_cols[] = {shard::kAgentX,  shard::kAgentY,  shard::kAgentZ,
                               shard::kAgentHeading, shard::kAgentVx, shard::kAgentVy};
  for (uint32_t a = 0; a < num_agents(); ++a) {
    if (type[a] >= kAgentTypeCount) fail(path_, "agent " + std::to_string(a) + ": type " + std::to_string(type[a]) + " out of range");
    for (Column c : state_cols) {
      const float* v = steps<float>(c, a);
      const uint8_t* ok = valid.data() + static_cast<std::size_t>(a) * kSteps;
      for (int t = 0; t < kSteps; ++t)
        if (ok[t] && !std::isfinite(v[t]))
          fail(path_, "agent " + std::to_string(a) + ": non-finite " + std::string(kColumns[c].name) + " at valid step " +
                          std::to_string(t));
    }
    for (Column c : {shard::kAgentWidth, shard::kAgentLength, shard::kAgentHeight})
      if (!std::isfinite(column<float>(c)[a])) fail(path_, "agent " + std::to_string(a) + ": non-finite " + std::string(kColumns[c].name));
  }
  const auto kind = column<uint8_t>(shard::kFeatureKind);
  const auto subtype = column<uint8_t>(shard::kFeatureSubtype);
  for (uint64_t f = 0; f < count(shard::Table::kFeatures); ++f) {
    if (kind[f] >= kMapKindCount) fail(path_, "map feature " + std::to_string(f) + ": kind " + std::to_string(kind[f]) + " out of range");
    if (subtype[f] > kMaxMapSubtype[kind[f]])
      fail(path_, "map feature " + std::to_string(f) + ": subtype " + std::to_string(subtype[f]) + " out of range");
  }
  for (Column c : {shard::kPointX, shard::kPointY, shard::kPointZ, shard::kSignalStopX, shard::kSignalStopY, shard::kSignalStopZ}) {
    const auto v = column<float>(c);
    for (std::size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v[i])) fail(path_, std::string(kColumns[c].name) + " row " + std::to_string(i) + ": non-finite value");
  }
  for (uint8_t st : column<uint8_t>(shard::kSignalState))
    if (st >= kSignalStateCount) fail(path_, "signal/state: value " + std::to_string(st) + " out of range");
  for (double t : column<double>(shard::kSceneTimestamps))
    if (!std::isfinite(t)) fail(path_, "scene/timestamps: non-finite value");
}

SceneView Shard::scene(uint32_t s) const {
  if (s >= num_scenes()) throw Error(path_ + ": scene index " + std::to_string(s) + " out of range");
  const auto a = column<uint32_t>(shard::kSceneAgentOffsets);
  const auto f = column<uint32_t>(shard::kSceneFeatureOffsets);
  const auto g = column<uint32_t>(shard::kSceneSignalOffsets);
  return SceneView{this, s, a[s], a[s + 1], f[s], f[s + 1], g[s], g[s + 1]};
}

std::string_view SceneView::scenario_id() const {
  const auto off = shard->column<uint32_t>(shard::kSceneIdOffsets);
  const auto bytes = shard->column<uint8_t>(shard::kSceneIdBytes);
  return {reinterpret_cast<const char*>(bytes.data()) + off[index], off[index + 1] - off[index]};
}
int32_t SceneView::current_step() const { return shard->column<int32_t>(shard::kSceneCurrentStep)[index]; }
int32_t SceneView::sdc_index() const { return shard->column<int32_t>(shard::kSceneSdcIndex)[index]; }

std::vector<uint32_t> Shard::target_agents() const {
  std::vector<uint32_t> out;
  const auto predict = column<uint8_t>(shard::kAgentPredict);
  for (uint32_t a = 0; a < predict.size(); ++a)
    if (predict[a]) out.push_back(a);
  return out;
}

Scene Shard::materialize(uint32_t s) const {
  const SceneView v = scene(s);
  Scene out;
  out.scenario_id = std::string(v.scenario_id());
  std::memcpy(out.timestamps.data(), steps<double>(shard::kSceneTimestamps, s), sizeof out.timestamps);
  out.current_step = v.current_step();
  out.sdc_index = v.sdc_index();
  auto copy_steps = [&](auto& dst, Column c, uint32_t row) {
    using T = typename std::decay_t<decltype(dst)>::value_type;
    std::memcpy(dst.data(), steps<T>(c, row), sizeof(T) * kSteps);
  };
  for (uint32_t a = v.agent_begin; a < v.agent_end; ++a) {
    AgentTrack t;
    t.id = column<int32_t>(shard::kAgentId)[a];
    t.type = static_cast<AgentType>(column<uint8_t>(shard::kAgentType)[a]);
    t.width = column<float>(shard::kAgentWidth)[a];
    t.length = column<float>(shard::kAgentLength)[a];
    t.height = column<float>(shard::kAgentHeight)[a];
    t.predict = column<uint8_t>(shard::kAgentPredict)[a] != 0;
    t.difficulty = column<uint8_t>(shard::kAgentDifficulty)[a];
    copy_steps(t.x, shard::kAgentX, a);
    copy_steps(t.y, shard::kAgentY, a);
    copy_steps(t.z, shard::kAgentZ, a);
    copy_steps(t.heading, shard::kAgentHeading, a);
    copy_steps(t.vx, shard::kAgentVx, a);
    copy_steps(t.vy, shard::kAgentVy, a);
    copy_steps(t.valid, shard::kAgentValid, a);
    out.agents.push_back(t);
  }
  const auto pt_off = column<uint32_t>(shard::kFeaturePointOffsets);
  for (uint32_t f = v.feature_begin; f < v.feature_end; ++f) {
    MapFeature m;
    m.id = column<int64_t>(shard::kFeatureId)[f];
    m.kind = static_cast<MapKind>(column<uint8_t>(shard::kFeatureKind)[f]);
    m.subtype = column<uint8_t>(shard::kFeatureSubtype)[f];
    m.speed_limit_mph = column<float>(shard::kFeatureSpeedLimit)[f];
    for (uint32_t p = pt_off[f]; p < pt_off[f + 1]; ++p)
      m.points.push_back({column<float>(shard::kPointX)[p], column<float>(shard::kPointY)[p], column<float>(shard::kPointZ)[p]});
    out.map.push_back(std::move(m));
  }
  for (uint32_t g = v.signal_begin; g < v.signal_end; ++g) {
    TrafficSignal sig;
    sig.lane_id = column<int64_t>(shard::kSignalLaneId)[g];
    copy_steps(sig.state, shard::kSignalState, g);
    sig.stop_point = {column<float>(shard::kSignalStopX)[g], column<float>(shard::kSignalStopY)[g],
                      column<float>(shard::kSignalStopZ)[g]};
    out.signals.push_back(sig);
  }
  return out;
}

}  // namespace trajrobust
