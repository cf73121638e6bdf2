// The WOMD import on the ranks of an MPI job (docs/distributed.md).
//
// A shard holds records [j*M, (j+1)*M) of the files' valid records in order,
// so where a shard starts depends on every record before it. The job runs in
// two steps:
//  1. Framing: each rank reads the record headers of a contiguous run of the
//     files (balanced by bytes; payloads are skipped unread) and the ranks
//     exchange them: every rank then holds the index of every record (file,
//     offset, length).
//  2. Rounds: the shards of the index are planned over the ranks (balanced by
//     bytes); each rank reads its shards' records at their offsets, checks
//     their CRCs, decodes them and writes the shards with no bad record into
//     rank 0's output folder. The ranks exchange what was bad. None: done.
//     Otherwise, without --skip-bad, the first bad record (in record order)
//     ends the job, as in one process; with it, the bad records leave the
//     index (a payload CRC mismatch takes the rest of its file, as in one
//     process) and the shards from the first of them on are planned and
//     written again. Records that decoded once decode again, so a second
//     round finds nothing new unless the files changed.
// Rank 0 removes the shards the index no longer reaches and commits the
// folder after every rank is done.
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <tuple>

#include "datasets/womd/import_internal.h"
#include "datasets/womd/tfrecord.h"
#include "trajrobust/bytes.h"
#include "trajrobust/checksum.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/io.h"
#include "trajrobust/shard.h"

namespace trajrobust::womd {

namespace {

namespace fs = std::filesystem;

// One file's framing.
struct Framing {
  std::vector<uint64_t> offsets, lengths;  // each record's start and payload length
  std::string error;                       // a framing error after the last record, "" if none
  uint64_t bytes = 0;                      // read, as one process counts them
};

// One record of the index.
struct Located {
  uint32_t file;
  uint64_t record, offset, length;
};

// A record a round found bad: its place and what the error says.
struct Finding {
  uint32_t file = 0;
  uint64_t record = 0;
  bool framing = false;  // a payload CRC mismatch: the rest of the file goes too
  std::string what;
};

// File f's framing is rank owner(f)'s: contiguous runs, balanced by bytes.
std::vector<int> framing_owners(const std::vector<uint64_t>& sizes, int ranks) {
  uint64_t total = 0;
  for (const uint64_t s : sizes) total += s;
  std::vector<int> owner(sizes.size(), 0);
  uint64_t before = 0;
  for (std::size_t f = 0; f < sizes.size(); ++f) {
    const long double middle = static_cast<long double>(before) + static_cast<long double>(sizes[f]) / 2;
    if (total > 0) owner[f] = std::min(ranks - 1, static_cast<int>(middle * ranks / static_cast<long double>(total)));
    before += sizes[f];
  }
  return owner;
}

Framing frame_file(const std::string& path) {
  Framing fr;
  TfRecordReader reader(path);
  uint64_t offset = 0, length = 0;
  try {
    while (reader.skip(offset, length)) {
      fr.offsets.push_back(offset);
      fr.lengths.push_back(length);
    }
  } catch (const RecordError& e) {
    fr.error = e.what();
  }
  fr.bytes = reader.bytes_read();
  return fr;
}

// Every file's framing on every rank: each frames its own run of files.
std::vector<Framing> frame_files(Cluster& job, const std::vector<std::string>& files, const std::vector<int>& owner) {
  ByteWriter w;
  for (std::size_t f = 0; f < files.size(); ++f) {
    if (owner[f] != job.rank()) continue;
    const Framing fr = frame_file(files[f]);
    w.put(static_cast<uint64_t>(f));
    w.put(static_cast<uint64_t>(fr.offsets.size()));
    for (std::size_t k = 0; k < fr.offsets.size(); ++k) w.put(fr.offsets[k]), w.put(fr.lengths[k]);
    w.put_string(fr.error);
    w.put(fr.bytes);
  }
  const auto all = job.all_gather(w.out);
  std::vector<Framing> out(files.size());
  std::vector<char> seen(files.size(), 0);
  for (std::size_t r = 0; r < all.size(); ++r) {
    const std::string where = "rank " + std::to_string(r) + "'s record index";
    ByteReader rd{all[r], where, "a record index"};
    while (rd.at < all[r].size()) {
      const auto f = rd.get<uint64_t>();
      if (f >= files.size() || seen[f]) throw Error(where + ": file " + std::to_string(f) + " is not one it was given");
      seen[f] = 1;
      const auto n = rd.get<uint64_t>();
      rd.need(n * 16);
      Framing& fr = out[f];
      fr.offsets.resize(n);
      fr.lengths.resize(n);
      for (uint64_t k = 0; k < n; ++k) fr.offsets[k] = rd.get<uint64_t>(), fr.lengths[k] = rd.get<uint64_t>();
      fr.error = rd.get_string();
      fr.bytes = rd.get<uint64_t>();
    }
  }
  for (std::size_t f = 0; f < files.size(); ++f)
    if (!seen[f]) throw Error(files[f] + ": framed by no rank");
  return out;
}

// Records [begin, end) of the index, read and decoded; the shard's scenes, or
// what was bad in it. Reading (in record order) overlaps decoding (in
// parallel), with a bounded number of records in flight, as in one process.
std::vector<Scene> decode_range(const std::vector<std::string>& files, const std::vector<Located>& index, std::size_t begin,
                                std::size_t end, std::vector<Finding>& bad) {
  const std::size_t n = end - begin;
  std::vector<Scene> scenes(n);
  std::vector<Finding> found(n);
  std::unique_ptr<TfRecordReader> reader;
  uint32_t open_file = 0;
  std::size_t next = 0;
  struct Item {
    std::size_t i;
    std::vector<uint8_t> payload;
  };
  const std::size_t tokens = 4 * static_cast<std::size_t>(tbb::this_task_arena::max_concurrency());
  tbb::parallel_pipeline(
      tokens,
      tbb::make_filter<void, std::shared_ptr<Item>>(tbb::filter_mode::serial_in_order,
                                                    [&](tbb::flow_control& fc) -> std::shared_ptr<Item> {
        while (next < n) {
          const std::size_t i = next++;
          const Located& l = index[begin + i];
          if (!reader || open_file != l.file) reader = std::make_unique<TfRecordReader>(files[l.file]), open_file = l.file;
          auto item = std::make_shared<Item>();
          item->i = i;
          try {
            reader->read_at(l.offset, l.length, l.record, item->payload);
          } catch (const RecordError& e) {
            found[i] = {l.file, l.record, true, e.what()};
            continue;
          }
          return item;
        }
        fc.stop();
        return nullptr;
      }) &
      tbb::make_filter<std::shared_ptr<Item>, void>(tbb::filter_mode::parallel, [&](std::shared_ptr<Item> item) {
        const Located& l = index[begin + item->i];
        try {
          scenes[item->i] = decode_record(item->payload.data(), item->payload.size());
        } catch (const std::exception& e) {
          found[item->i] = {l.file, l.record, false, decode_error(files[l.file], l.record, e)};
        }
      }));
  for (auto& f : found)
    if (!f.what.empty()) bad.push_back(std::move(f));
  return scenes;
}

std::string encode_findings(const std::vector<Finding>& found) {
  ByteWriter w;
  for (const auto& f : found) {
    w.put(f.file);
    w.put(f.record);
    w.put(static_cast<uint8_t>(f.framing));
    w.put_string(f.what);
  }
  return w.out;
}

std::vector<Finding> decode_findings(const std::vector<std::string>& all, std::size_t files) {
  std::vector<Finding> out;
  for (std::size_t r = 0; r < all.size(); ++r) {
    const std::string where = "rank " + std::to_string(r) + "'s bad records";
    ByteReader rd{all[r], where, "a list of bad records"};
    while (rd.at < all[r].size()) {
      Finding f;
      f.file = rd.get<uint32_t>();
      f.record = rd.get<uint64_t>();
      f.framing = rd.get<uint8_t>() != 0;
      f.what = rd.get_string();
      if (f.file >= files) throw Error(where + ": file " + std::to_string(f.file) + " is not one of the import's");
      out.push_back(std::move(f));
    }
  }
  std::sort(out.begin(), out.end(), [](const Finding& a, const Finding& b) { return std::tie(a.file, a.record) < std::tie(b.file, b.record); });
  return out;
}

}  // namespace

InputDigest input_digest(const std::vector<std::string>& files) {
  uint32_t h = 0;
  uint64_t bytes = 0;
  for (const auto& f : files) {
    std::error_code ec;
    const uint64_t size = fs::file_size(f, ec);
    if (ec) throw Error(f + ": cannot read its size: " + ec.message());
    const std::string name = fs::path(f).filename().string();
    h = crc32(name.data(), name.size(), h);
    h = crc32(&size, sizeof size, h);
    bytes += size;
  }
  const std::string hex = crc_hex(h);
  return {"input", hex, std::to_string(files.size()) + " files, " + std::to_string(bytes) + " bytes, fingerprint " + hex};
}

ImportResult import_on_ranks(const std::vector<std::string>& files, const ImportOptions& opt) {
  if (opt.scenes_per_shard == 0) throw Error("--scenes-per-shard: must be at least 1");
  Cluster& job = cluster();
  std::optional<OutputDir> out;
  if (job.root()) out.emplace(opt.out, "import-womd", is_dataset_output);
  opt.agree();
  const std::string dir = job.broadcast(out ? out->path() : std::string());  // rank 0's partial folder

  std::vector<uint64_t> sizes(files.size());
  for (std::size_t f = 0; f < files.size(); ++f) {
    std::error_code ec;
    sizes[f] = fs::file_size(files[f], ec);
    if (ec) throw Error(files[f] + ": cannot read its size: " + ec.message());
  }
  const std::vector<int> owner = framing_owners(sizes, job.size());
  std::vector<Framing> framing = frame_files(job, files, owner);

  // The index: every framed record in file order. Without --skip-bad a
  // framing error ends it (records before it can still be the first bad one);
  // with it, the error is listed and the file's later records are not there.
  ImportResult res;
  res.files = files.size();
  std::vector<Located> index;
  std::optional<std::string> fatal;
  std::vector<std::pair<std::pair<uint32_t, uint64_t>, std::string>> skipped;  // (file, record) -> what
  for (uint32_t f = 0; f < files.size() && !fatal; ++f) {
    const Framing& fr = framing[f];
    for (uint64_t k = 0; k < fr.offsets.size(); ++k) index.push_back({f, k, fr.offsets[k], fr.lengths[k]});
    if (fr.error.empty()) continue;
    if (!opt.skip_bad) fatal = fr.error;
    else skipped.push_back({{f, fr.offsets.size()}, fr.error + kRestSkipped});
  }

  const uint64_t per = opt.scenes_per_shard;
  uint64_t written_before = 0;  // shards [0, written_before) hold the right records already
  uint64_t shards_written = 0;  // shards a round has written (possibly beyond this round's count)
  uint64_t undecodable = 0;
  int rounds = 0;
  std::vector<std::vector<std::size_t>> plan;
  while (true) {
    ++rounds;
    const uint64_t num_shards = (index.size() + per - 1) / per;
    std::vector<uint64_t> bytes(num_shards, 0);
    for (std::size_t i = 0; i < index.size(); ++i) bytes[i / per] += index[i].length;
    plan = plan_shards(bytes, job.size());
    std::vector<Finding> bad;
    for (const std::size_t j : plan[static_cast<std::size_t>(job.rank())]) {
      if (j < written_before) continue;
      std::vector<Finding> here;
      const std::size_t begin = j * per, end = std::min<std::size_t>(index.size(), begin + per);
      std::vector<Scene> scenes = decode_range(files, index, begin, end, here);
      if (here.empty()) write_shard(dir + "/" + shard_file_name(j), scenes, opt.producer);
      bad.insert(bad.end(), std::make_move_iterator(here.begin()), std::make_move_iterator(here.end()));
    }
    shards_written = std::max(shards_written, num_shards);
    const std::vector<Finding> found = decode_findings(job.all_gather(encode_findings(bad)), files.size());
    if (found.empty()) break;
    // Every rank knows the same bad records: the first ends the job, or they leave the index.
    if (!opt.skip_bad) throw JobError(found.front().what, 1);
    std::vector<uint64_t> cut(files.size(), UINT64_MAX);  // file f keeps records before cut[f]
    std::vector<std::pair<uint32_t, uint64_t>> gone;
    for (const Finding& f : found) {
      if (f.record >= cut[f.file]) continue;  // after a CRC mismatch in its file: not read in one process
      if (f.framing) {
        cut[f.file] = f.record;
        const Framing& fr = framing[f.file];
        framing[f.file].bytes = fr.offsets[f.record] + 16 + fr.lengths[f.record];
        skipped.push_back({{f.file, f.record}, f.what + kRestSkipped});
      } else {
        gone.emplace_back(f.file, f.record);
        skipped.push_back({{f.file, f.record}, f.what});
        ++undecodable;
      }
    }
    std::sort(gone.begin(), gone.end());
    std::vector<Located> kept;
    kept.reserve(index.size());
    uint64_t first_change = index.size();
    for (std::size_t i = 0; i < index.size(); ++i) {
      const Located& l = index[i];
      if (l.record >= cut[l.file] || std::binary_search(gone.begin(), gone.end(), std::make_pair(l.file, l.record))) {
        first_change = std::min<uint64_t>(first_change, i);
        continue;
      }
      kept.push_back(l);
    }
    index = std::move(kept);
    written_before = first_change / per;
  }
  if (fatal) throw JobError(*fatal, 1);

  res.scenes = index.size();
  res.records = index.size() + undecodable;
  res.shards = (index.size() + per - 1) / per;
  for (const auto& fr : framing) res.bytes += fr.bytes;
  std::sort(skipped.begin(), skipped.end());
  for (auto& s : skipped) res.skipped.push_back(std::move(s.second));

  std::vector<std::string> hosts = job.all_gather(job.host());
  if (job.root()) {
    for (uint64_t j = res.shards; j < shards_written; ++j) fs::remove(dir + "/" + shard_file_name(j));
    for (uint64_t j = 0; j < res.shards; ++j)
      if (!fs::is_regular_file(dir + "/" + shard_file_name(j))) throw Error("import-womd: " + shard_file_name(j) + " was written by no rank");
    nlohmann::ordered_json run;
    run["input_files"] = res.files;
    run["records"] = res.records;
    run["skipped"] = res.skipped.size();
    run["producer"] = opt.producer;
    run["scenes"] = res.scenes;
    run["shards"] = res.shards;
    nlohmann::ordered_json mpi;
    mpi["ranks"] = job.size();
    mpi["rounds"] = rounds;
    for (int r = 0; r < job.size(); ++r) {
      nlohmann::ordered_json p;
      p["rank"] = r;
      p["host"] = hosts[static_cast<std::size_t>(r)];
      p["framed"] = nlohmann::ordered_json::array();
      for (std::size_t f = 0; f < files.size(); ++f)
        if (owner[f] == r) p["framed"].push_back(fs::path(files[f]).filename().string());
      p["shards"] = nlohmann::ordered_json::array();
      for (const std::size_t j : plan[static_cast<std::size_t>(r)]) p["shards"].push_back(shard_file_name(j));
      mpi["plan"].push_back(std::move(p));
    }
    run["mpi"] = std::move(mpi);
    out->commit(std::move(run));
  }
  job.barrier();  // until rank 0 has put the folder in place
  return res;
}

}  // namespace trajrobust::womd
