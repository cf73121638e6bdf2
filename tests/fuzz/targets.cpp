// The fuzz targets (targets.h). Parsers that read a path get the input as a
// file in a per-process scratch folder; what a parser accepts is then pushed
// one stage further (a decoded scene into a shard, a weights file into its
// model), so "accepted" always means "accepted into something that validates".
#include "tests/fuzz/targets.h"

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <span>
#include <string>

#include "datasets/sumo/sumo.h"
#include "datasets/womd/protowire.h"
#include "datasets/womd/submission.h"
#include "datasets/womd/tfrecord.h"
#include "datasets/womd/womd.h"
#include "src/cli/args.h"
#include "src/models/model_loading.h"
#include "src/models/quant.h"
#include "trajrobust/error.h"
#include "trajrobust/perturbation.h"
#include "trajrobust/predictor.h"
#include "trajrobust/safetensors.h"
#include "trajrobust/shard.h"

namespace trajrobust::fuzz {

namespace {

namespace fs = std::filesystem;

// A scratch folder of this process, removed at exit.
const fs::path& scratch() {
  static const struct Dir {
    fs::path path;
    Dir() {
      const char* shm = "/dev/shm";
      path = fs::path(fs::is_directory(shm) ? shm : fs::temp_directory_path().c_str()) /
             ("trajrobust-fuzz-" + std::to_string(::getpid()));
      fs::create_directories(path);
    }
    ~Dir() {
      std::error_code ec;
      fs::remove_all(path, ec);
    }
  } dir;
  return dir.path;
}

std::string as_file(const uint8_t* data, std::size_t size, const std::string& name) {
  const std::string path = (scratch() / name).string();
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) throw std::runtime_error("fuzz: cannot write " + path);
  if (size) std::fwrite(data, 1, size, f);
  std::fclose(f);
  return path;
}

// Runs `body`; the documented refusals return normally, anything else propagates.
template <class F>
int refused_or_accepted(F&& body) {
  try {
    body();
  } catch (const Error&) {
  } catch (const cli::UsageError&) {
  } catch (const womd::pb::DecodeError&) {
  }
  return 0;
}

// An accepted scene must make a valid shard.
void into_shard(const Scene& scene) { (void)encode_shard(std::span(&scene, 1)); }

int fuzz_shard(const uint8_t* data, std::size_t size) {
  return refused_or_accepted([&] {
    const auto sh = Shard::open(as_file(data, size, "input.trs"), Verify::kFull);
    for (uint32_t s = 0; s < sh->num_scenes(); ++s) into_shard(sh->materialize(s));
    (void)sh->target_agents();
  });
}

int fuzz_tfrecord(const uint8_t* data, std::size_t size) {
  return refused_or_accepted([&] {
    womd::TfRecordReader reader(as_file(data, size, "input.tfrecord"));
    std::vector<uint8_t> payload;
    while (reader.next(payload)) {
    }
  });
}

int fuzz_scenario(const uint8_t* data, std::size_t size) {
  return refused_or_accepted([&] { into_shard(womd::decode_scenario(data, size)); });
}

int fuzz_example(const uint8_t* data, std::size_t size) {
  return refused_or_accepted([&] { into_shard(womd::example_to_scene(womd::decode_example_features(data, size))); });
}

int fuzz_sumo_net(const uint8_t* data, std::size_t size) {
  return refused_or_accepted([&] { (void)sumo::read_network(as_file(data, size, "input.net.xml")); });
}

int fuzz_sumo_fcd(const uint8_t* data, std::size_t size) {
  // A fixed one-lane network; the trace is the input.
  static const std::string net = [] {
    const std::string xml =
        "<net version=\"1.9\"><location netOffset=\"0,0\" convBoundary=\"0,0,200,0\"/>"
        "<edge id=\"e\"><lane id=\"e_0\" index=\"0\" speed=\"13.9\" length=\"200\" shape=\"0,0 200,0\"/></edge></net>";
    return as_file(reinterpret_cast<const uint8_t*>(xml.data()), xml.size(), "fixed.net.xml");
  }();
  return refused_or_accepted([&] {
    const sumo::Network n = sumo::read_network(net);
    sumo::ImportOptions o;
    o.out = (scratch() / "fcd-out").string();
    o.scenes_per_shard = 4;
    (void)sumo::import_fcd(n, as_file(data, size, "input.fcd.xml"), o);
  });
}

int fuzz_safetensors(const uint8_t* data, std::size_t size) {
  return refused_or_accepted([&] {
    const std::string path = as_file(data, size, "input.safetensors");
    const TensorFile f = read_safetensors(path);
    // A file that names a model of this build must load into it, at its precision.
    const auto it = f.metadata.find(kMetaModel);
    if (it == f.metadata.end()) return;
    for (const auto& name : model_names())
      if (name == it->second && is_learned(name)) {
        ModelOptions o;
        o.precision = quant::is_int8(f) ? Precision::kInt8 : Precision::kFp32;
        (void)make_engine_predictor(name, f, path, o);
      }
  });
}

int fuzz_perturbations(const uint8_t* data, std::size_t size) {
  return refused_or_accepted([&] {
    for (const auto& p : parse_perturbation_list(std::string_view(reinterpret_cast<const char*>(data), size))) {
      // A parsed perturbation's label parses back to the same perturbation.
      const Perturbation again = parse_perturbation(p.label);
      if (again.label != p.label) throw std::logic_error("perturbation label does not round-trip: " + p.label);
    }
  });
}

// The argument parser with a spec that has every kind of flag; the input is
// argv, NUL-separated.
int fuzz_cli(const uint8_t* data, std::size_t size) {
  static const cli::CommandSpec spec{"fuzz",
                                     "every kind of flag",
                                     "PATH...",
                                     {{"data", "PATH", "required", ""},
                                      {"threads", "N", "an integer", "0"},
                                      {"rate", "X", "a number", "1.5"},
                                      {"seed", "S", "a seed", "1"},
                                      {"mode", "M", "a choice", "a"},
                                      {"external", "NAME=CMD", "repeatable", "", true},
                                      {"quiet", "", "a switch", ""}}};
  std::vector<std::string> words(1, "trajrobust");
  std::string word;
  for (std::size_t i = 0; i < size; ++i) {
    if (data[i] == 0) {
      words.push_back(word);
      word.clear();
    } else {
      word += static_cast<char>(data[i]);
    }
  }
  words.push_back(word);
  std::vector<char*> argv;
  for (auto& w : words) argv.push_back(w.data());
  argv.push_back(nullptr);
  return refused_or_accepted([&] {
    const auto args = cli::Args::parse(spec, static_cast<int>(words.size()), argv.data());
    if (!args) return;
    (void)args->required("data");
    (void)args->integer("threads", 0, 1024);
    (void)args->number("rate", true);
    (void)args->seed("seed");
    (void)args->choice("mode", {"a", "b"});
    (void)args->all("external");
    (void)cli::external_commands(*args);
  });
}

int fuzz_submission(const uint8_t* data, std::size_t size) {
  return refused_or_accepted([&] { (void)womd::decode_submission(data, size, "input"); });
}

}  // namespace

const std::vector<Target>& targets() {
  static const std::vector<Target> all = {
      {"shard", fuzz_shard, "shard"},
      {"tfrecord", fuzz_tfrecord, ""},
      {"scenario", fuzz_scenario, "protobuf"},
      {"example", fuzz_example, "example"},
      {"sumo_net", fuzz_sumo_net, "xml"},
      {"sumo_fcd", fuzz_sumo_fcd, "xml"},
      {"safetensors", fuzz_safetensors, "safetensors"},
      {"perturbations", fuzz_perturbations, "perturbations"},
      {"cli", fuzz_cli, ""},
      {"submission", fuzz_submission, "protobuf"},
  };
  return all;
}

const Target* find_target(std::string_view name) {
  for (const auto& t : targets())
    if (t.name == name) return &t;
  return nullptr;
}

}  // namespace trajrobust::fuzz
