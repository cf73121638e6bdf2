// The export: shards -> scenes -> perturb_scene -> Scenario records -> TFRecord files.
#include "trajrobust/export.h"

#include <tbb/parallel_for.h>

#include <cstdio>
#include <filesystem>
#include <mutex>
#include <optional>
#include <nlohmann/json.hpp>

#include "datasets/womd/tfrecord.h"
#include "datasets/womd/womd.h"
#include "trajrobust/error.h"
#include "trajrobust/io.h"
#include "trajrobust/sha256.h"
#include "trajrobust/shard.h"

namespace trajrobust {

ExportFormat parse_export_format(std::string_view text, std::string_view what) {
  if (text == "scenario") return ExportFormat::kScenario;
  if (text == "tf_example") return ExportFormat::kTfExample;
  throw Error(std::string(what) + ": unknown format '" + std::string(text) + "' (scenario, tf_example)");
}

int roadgraph_samples_of_version(std::string_view version, std::string_view what) {
  if (version == "1.0") return womd::kRoadgraphSamplesV10;
  if (version == "1.2") return womd::kRoadgraphSamplesV12;
  throw Error(std::string(what) + ": unknown tf.Example version '" + std::string(version) + "' (1.0: 20,000 roadgraph samples, 1.2: 30,000)");
}

std::string_view export_format_name(ExportFormat f) {
  switch (f) {
    case ExportFormat::kScenario: return "scenario";
    case ExportFormat::kTfExample: return "tf_example";
  }
  return "scenario";
}

std::string export_file_name(const std::string& folder, ExportFormat format, std::size_t index, std::size_t count) {
  char tail[48];
  std::snprintf(tail, sizeof tail, ".tfrecord-%05zu-of-%05zu", index, count);
  return folder + "/" + std::string(export_format_name(format)) + tail;
}

namespace {

struct FileRecord {
  std::string path, sha256;
  uint64_t records = 0, bytes = 0;
};

// One perturbation of one shard into one file.
FileRecord export_file(const Shard& shard, const Perturbation& p, const ExportOptions& o, const std::string& dir,
                       const std::string& rel, int samples) {
  FileRecord rec;
  rec.path = rel;
  AtomicFile file(dir + "/" + rel);
  Sha256 sha;
  std::vector<uint8_t> framed;
  for (uint32_t s = 0; s < shard.num_scenes(); ++s) {
    const SceneView view = shard.scene(s);
    framed.clear();
    try {
      const Scene perturbed = perturb_scene(shard.materialize(s), p, o.seed, {view.agent_begin, view.feature_begin, -1});
      womd::append_tfrecord(framed, o.format == ExportFormat::kScenario ? womd::encode_scenario(perturbed)
                                                                        : womd::encode_example(perturbed, samples));
    } catch (const Error& e) {
      throw Error(shard.path() + ": scene " + std::string(view.scenario_id()) + " under " + p.label + ": " + e.what());
    }
    file.write(framed.data(), framed.size());
    sha.update(framed.data(), framed.size());
    ++rec.records;
  }
  rec.bytes = file.bytes();
  file.commit();
  rec.sha256 = sha.hex();
  return rec;
}

}  // namespace

ExportResult export_dataset(const ExportOptions& o) {
  if (o.shards.empty()) throw Error(o.data + ": no shards to export");
  const int samples = roadgraph_samples_of_version(o.tf_example_version, "--tf-example-version");
  if (o.perturbations.empty()) throw Error("--perturbations: none given");
  for (std::size_t i = 0; i < o.perturbations.size(); ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (o.perturbations[i].label == o.perturbations[j].label)
        throw Error("--perturbations: '" + o.perturbations[i].label + "' listed twice");
  std::vector<std::shared_ptr<const Shard>> shards;
  for (const auto& path : o.shards) shards.push_back(Shard::open(path));
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!o.folders.empty() && o.folders.size() != o.perturbations.size())
    throw Error("export: " + std::to_string(o.folders.size()) + " folders for " + std::to_string(o.perturbations.size()) + " perturbations");
  auto folder = [&](std::size_t j) { return o.folders.empty() ? o.perturbations[j].label : o.folders[j]; };
  // An earlier export's folder holds a manifest and folders of TFRecords, nothing else.
  const auto owned = [&](const std::string& name, bool is_folder) {
    if (!is_folder) return name == kExportManifest;
    std::error_code e;
    for (const auto& f : fs::directory_iterator(fs::path(o.out) / name, e)) {
      const std::string n = f.path().filename().string();
      if (n.find(".tfrecord-") == std::string::npos || !f.is_regular_file(e)) return false;
    }
    return !e;
  };
  std::optional<OutputDir> whole;
  if (o.whole_folder) whole.emplace(o.out, "export", owned);
  else fs::remove(fs::path(o.out) / kExportManifest, ec);  // the new one is written only when every file is complete
  const std::string dir = whole ? whole->path() : o.out;
  for (std::size_t j = 0; j < o.perturbations.size(); ++j) {
    fs::create_directories(fs::path(dir) / folder(j), ec);
    if (ec) throw Error((fs::path(o.out) / folder(j)).string() + ": cannot create: " + ec.message());
  }
  const std::size_t n = shards.size(), units = n * o.perturbations.size();
  std::vector<FileRecord> files(units);
  std::mutex progress_mu;
  uint64_t done = 0;
  tbb::parallel_for(std::size_t{0}, units, [&](std::size_t u) {
    const Perturbation& p = o.perturbations[u / n];
    const std::size_t i = u % n;
    files[u] = export_file(*shards[i], p, o, dir, export_file_name(folder(u / n), o.format, i, n), samples);
    if (o.progress) {
      std::lock_guard<std::mutex> lock(progress_mu);
      o.progress(++done, units);
    }
  });

  ExportResult result;
  nlohmann::ordered_json m;
  m["format"] = std::string(export_format_name(o.format));
  if (o.format == ExportFormat::kTfExample) {
    m["tf_example_version"] = o.tf_example_version;
    m["roadgraph_samples"] = samples;
  }
  m["seed"] = o.seed;
  m["trajrobust_version"] = TRAJROBUST_VERSION;
  nlohmann::ordered_json source;
  source["data"] = o.data;
  uint32_t all = 0;
  for (std::size_t i = 0; i < n; ++i) {
    char fp[16];
    std::snprintf(fp, sizeof fp, "%08x", shard_fingerprint(*shards[i]));
    source["shards"].push_back({{"file", fs::path(o.shards[i]).filename().string()},
                                {"bytes", shards[i]->file_size()},
                                {"scenes", shards[i]->num_scenes()},
                                {"fingerprint", fp}});
    all = shard_fingerprint(*shards[i], all);
    result.scenes += shards[i]->num_scenes();
  }
  char fp[16];
  std::snprintf(fp, sizeof fp, "%08x", all);
  source["fingerprint"] = fp;
  m["source"] = source;
  for (std::size_t j = 0; j < o.perturbations.size(); ++j)
    m["perturbations"].push_back({{"label", o.perturbations[j].label}, {"folder", folder(j)}});
  for (const auto& f : files) {
    m["files"].push_back({{"path", f.path}, {"records", f.records}, {"bytes", f.bytes}, {"sha256", f.sha256}});
    result.records += f.records;
    result.bytes += f.bytes;
  }
  result.files = files.size();
  write_file_atomic(dir + "/" + kExportManifest, m.dump(2) + "\n");
  if (whole) whole->commit({{"scenes", result.scenes}, {"records", result.records}});
  return result;
}

}  // namespace trajrobust
