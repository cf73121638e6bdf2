#include <iostream>

#include "src/cli/args.h"
#include "src/cli/commands.h"
#include "trajrobust/perturbation.h"

namespace trajrobust::cli {

namespace {
const CommandSpec kSpec{"perturbations", "List the perturbations with their parameters, defaults and ranges.", "", {}};
}  // namespace

int cmd_perturbations(int argc, char** argv) {
  const auto args = Args::parse(kSpec, argc, argv);
  if (!args) return 0;
  std::cout << describe_perturbations();
  return 0;
}

}  // namespace trajrobust::cli
