// The export: shards -> scenes -> perturb_scene -> Scenario records -> TFRecord files.
#include "trajrobust/checksum.h"
#include "trajrobust/export.h"

#include <tbb/parallel_for.h>

#include <cstdio>
#include <filesystem>
#include <mutex>
#include <optional>
#include <nlohmann/json.hpp>

#include "datasets/womd/tfrecord.h"
#include "datasets/womd/womd.h"
#include "trajrobust/bytes.h"
#include "trajrobust/cluster.h"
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
  // Under MPI (docs/distributed.md) rank 0 alone owns the output folder; after
  // o.share (the agreement) every rank exports its shards into it and rank 0
  // writes the manifest. One process exports every shard.
  Cluster& job = cluster();
  const bool distributed = o.share && job.distributed();
  const std::size_t n = o.shards.size();
  std::vector<std::shared_ptr<const Shard>> shards(n);
  // Each shard's every checksum and value is checked before it is exported,
  // as the sweep checks its own: a damaged shard is refused by name, never
  // exported as other scenes.
  if (!distributed)
    for (std::size_t i = 0; i < n; ++i) shards[i] = Shard::open(o.shards[i], Verify::kFull);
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
      const std::string entry = f.path().filename().string();
      if (entry.find(".tfrecord-") == std::string::npos || !f.is_regular_file(e)) return false;
    }
    return !e;
  };
  std::optional<OutputDir> whole;
  if (job.root()) {
    if (o.whole_folder) whole.emplace(o.out, "export", owned);
    else fs::remove(fs::path(o.out) / kExportManifest, ec);  // the new one is written only when every file is complete
  }
  std::vector<std::size_t> mine;
  if (o.share) mine = o.share();
  else for (std::size_t i = 0; i < n; ++i) mine.push_back(i);
  std::string dir = whole ? whole->path() : o.out;
  if (job.root())
    for (std::size_t j = 0; j < o.perturbations.size(); ++j) {
      fs::create_directories(fs::path(dir) / folder(j), ec);
      if (ec) throw Error((fs::path(o.out) / folder(j)).string() + ": cannot create: " + ec.message());
    }
  if (distributed) {
    dir = job.broadcast(dir);  // rank 0's partial folder, its subfolders made
    for (const std::size_t i : mine) shards[i] = Shard::open(o.shards[i], Verify::kFull);
    if (job.root())  // the manifest describes every shard
      for (std::size_t i = 0; i < n; ++i)
        if (!shards[i]) shards[i] = Shard::open(o.shards[i], Verify::kStructure);
  }
  const std::size_t units = mine.size() * o.perturbations.size();
  std::vector<FileRecord> files(n * o.perturbations.size());  // [perturbation * n + shard]
  std::mutex progress_mu;
  uint64_t done = 0;
  tbb::parallel_for(std::size_t{0}, units, [&](std::size_t u) {
    const std::size_t j = u / mine.size(), i = mine[u % mine.size()];
    files[j * n + i] = export_file(*shards[i], o.perturbations[j], o, dir, export_file_name(folder(j), o.format, i, n), samples);
    if (o.progress) {
      std::lock_guard<std::mutex> lock(progress_mu);
      o.progress(++done, units);
    }
  });
  if (distributed) {  // every rank's file records to rank 0, in their places
    ByteWriter w;
    for (std::size_t j = 0; j < o.perturbations.size(); ++j)
      for (const std::size_t i : mine) {
        const FileRecord& f = files[j * n + i];
        w.put(static_cast<uint64_t>(j * n + i));
        w.put_string(f.path);
        w.put_string(f.sha256);
        w.put(f.records);
        w.put(f.bytes);
      }
    const auto all = job.gather(w.out);
    if (!job.root()) {
      job.barrier();  // until rank 0 has written the manifest and put the folder in place
      ExportResult mine_only;
      for (const auto& f : files) mine_only.records += f.records, mine_only.bytes += f.bytes;
      return mine_only;
    }
    for (std::size_t r = 1; r < all.size(); ++r) {
      const std::string where = "rank " + std::to_string(r) + "'s exported files";
      ByteReader rd{all[r], where, "a list of exported files"};
      while (rd.at < all[r].size()) {
        const auto u = rd.get<uint64_t>();
        if (u >= files.size()) throw Error(where + ": file " + std::to_string(u) + " is not one of the export's");
        FileRecord& f = files[static_cast<std::size_t>(u)];
        f.path = rd.get_string();
        f.sha256 = rd.get_string();
        f.records = rd.get<uint64_t>();
        f.bytes = rd.get<uint64_t>();
      }
    }
    for (std::size_t u = 0; u < files.size(); ++u)
      if (files[u].path.empty()) throw Error("export: " + export_file_name(folder(u / n), o.format, u % n, n) + " was written by no rank");
  }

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
    const std::string fp = crc_hex(shard_fingerprint(*shards[i]));
    source["shards"].push_back({{"file", fs::path(o.shards[i]).filename().string()},
                                {"bytes", shards[i]->file_size()},
                                {"scenes", shards[i]->num_scenes()},
                                {"fingerprint", fp}});
    all = shard_fingerprint(*shards[i], all);
    result.scenes += shards[i]->num_scenes();
  }
  source["fingerprint"] = crc_hex(all);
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
  if (distributed) job.barrier();
  return result;
}

}  // namespace trajrobust
