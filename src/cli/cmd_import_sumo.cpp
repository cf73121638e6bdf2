#include <iostream>

#include "datasets/sumo/sumo.h"
#include "src/cli/args.h"
#include "src/cli/commands.h"

namespace trajrobust::cli {

namespace {
const CommandSpec kSpec{
    "import-sumo",
    "Convert a SUMO network and its floating-car data (sumo --fcd-output, 0.1 s step) into\n"
    "9.1 s scenes at 10 Hz with WOMD-style tracks to predict. See docs/datasets.md.",
    "",
    {{"net", "NET.xml", "the SUMO network (.net.xml)", ""},
     {"fcd", "FCD.xml", "sumo's --fcd-output at --step-length 0.1", ""},
     {"out", "DIR", "output dataset folder (created if missing)", ""},
     {"types", "FILE[,FILE]", "route or additional files whose <vType>/<pType> give boxes and classes", "SUMO's defaults"},
     {"stride", "S", "seconds between scene starts (9.1: back to back)", "9.1"},
     {"scenes-per-shard", "M", "scenes per shard file", "100"},
     {"seed", "S", "seed of the tracks-to-predict choice", "0"},
     {"quiet", "", "no summary line", ""}}};
}  // namespace

int cmd_import_sumo(int argc, char** argv) {
  const auto args = Args::parse(kSpec, argc, argv);
  if (!args) return 0;
  sumo::ImportOptions opt;
  const std::string net_path = args->required("net"), fcd = args->required("fcd");
  opt.out = args->required("out");
  opt.stride_seconds = args->number("stride", true);
  if (opt.stride_seconds < 0.1) throw UsageError("--stride: at least 0.1 s");
  opt.scenes_per_shard = static_cast<uint32_t>(args->integer("scenes-per-shard", 1, 1'000'000));
  opt.seed = args->seed("seed");
  opt.producer = "trajrobust import-sumo";
  if (args->has("types")) opt.types = sumo::read_types(split_commas(args->str("types")));
  const sumo::Network net = sumo::read_network(net_path);
  const auto res = sumo::import_fcd(net, fcd, opt);
  if (!args->has("quiet"))
    std::cout << "imported " << res.scenes << " scenes (" << res.steps << " steps, " << net.map.size() << " map features, "
              << net.links.size() << " signal links) into " << res.shards << " shards in " << opt.out << "\n";
  return 0;
}

}  // namespace trajrobust::cli
