#include <iostream>

#include "src/cli/args.h"
#include "src/cli/commands.h"
#include "trajrobust/quantize.h"
#include "trajrobust/shard.h"

namespace trajrobust::cli {

namespace {
const CommandSpec kSpec{
    "quantize",
    "Post-training int8 quantisation of a learned model: run the fp32 engine on a calibration\n"
    "subset of the training data (clean and perturbed), choose each activation's range, quantise\n"
    "the weights per output channel and write an int8 safetensors file for --precision int8\n"
    "(docs/quantization.md).",
    "",
    {{"model", "M", "lstm, motioncnn, multipath or multipath_ens", ""},
     {"weights", "FILE", "the fp32 weights (.safetensors)", ""},
     {"data", "PATH[,PATH]", "calibration shards: the training split (files or folders)", ""},
     {"out", "FILE", "the int8 weights file to write", ""},
     {"agents", "N", "calibration targets: the first N of the data", "512"},
     {"perturbations", "P[,P]", "each calibration batch runs under every one", study_perturbation_list()},
     {"seed", "S", "seed of the random perturbations", "0"},
     {"one-digit", "POINT[,POINT]", "activation points quantised to one u7 digit instead of two", ""},
     {"digit-budget", "F", "search: one digit wherever minADE stays within this fraction of fp32's (0.005: 0.5%)", "0"},
     {"search-data", "PATH[,PATH]", "the search's held-out shards (the validation split)", ""},
     {"search-agents", "N", "the search's targets: the first N of --search-data", "512"}}};
}  // namespace

int cmd_quantize(int argc, char** argv) {
  const auto args = Args::parse(kSpec, argc, argv);
  if (!args) return 0;
  QuantizeConfig cfg;
  cfg.model = args->required("model");
  cfg.weights = args->required("weights");
  cfg.data = list_shards(split_commas(args->required("data")));
  cfg.data_label = args->str("data");
  cfg.out = args->required("out");
  cfg.agents = static_cast<uint64_t>(args->integer("agents", 1, int64_t{1} << 40));
  cfg.perturbations = args->has("perturbations") ? parse_perturbation_list(args->str("perturbations"), "--perturbations")
                                                 : default_calibration_perturbations();
  cfg.seed = args->seed("seed");
  if (args->has("one-digit")) cfg.one_digit = split_commas(args->str("one-digit"));
  cfg.digit_budget = args->number("digit-budget", false);
  if (cfg.digit_budget >= 1) throw UsageError("--digit-budget: " + args->str("digit-budget") + " is not a fraction below 1 (0.005 is 0.5%)");
  if (cfg.digit_budget > 0 && !args->has("search-data")) throw UsageError("--digit-budget: needs --search-data (held-out shards, e.g. the validation split)");
  for (const char* flag : {"search-data", "search-agents"})
    if (cfg.digit_budget == 0 && args->has(flag)) throw UsageError(std::string("--") + flag + ": only with --digit-budget (the digit search)");
  if (args->has("search-data")) {
    cfg.search_data = list_shards(split_commas(args->str("search-data")));
    cfg.search_label = args->str("search-data");
  }
  cfg.search_agents = static_cast<uint64_t>(args->integer("search-agents", 1, int64_t{1} << 40));
  const QuantizeResult r = quantize_model(cfg);
  for (const auto& t : r.trials)
    std::cout << "digit search: " << t.point << " (" << t.macs << " MACs): " << t.error * 100 << "% -> " << (t.one_digit ? "one digit" : "two digits")
              << "\n";
  std::cout << "quantized " << cfg.model << ": " << r.weights << " int8 weight matrices, " << r.points
            << " activation ranges from " << r.agents << " agents x " << cfg.perturbations.size() << " perturbations, "
            << r.seconds << " s; weights in " << cfg.out << "\n";
  return 0;
}

}  // namespace trajrobust::cli
