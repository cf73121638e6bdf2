// trajrobust: the command-line front end. Dispatches to one subcommand and
// turns every error into one line on stderr and a non-zero exit.
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <regex>
#include <string_view>

#include "src/cli/args.h"
#include "src/cli/commands.h"
#include "trajrobust/cluster.h"
#include "trajrobust/error.h"
#ifdef TRAJROBUST_WITH_MPI
#include "trajrobust/mpi_cluster.h"
#endif
#include "trajrobust/startup.h"

namespace {

struct Command {
  std::string_view name;
  int (*run)(int, char**);
  std::string_view summary;
  bool distributed = false;  // runs on the ranks of an MPI job (docs/distributed.md)
};

constexpr Command kCommands[] = {
    {"generate", trajrobust::cli::cmd_generate, "generate synthetic driving scenes into shards"},
    {"info", trajrobust::cli::cmd_info, "summarise shards: scenes, agents, targets, map features"},
    {"validate", trajrobust::cli::cmd_validate, "check shards completely (structure, checksums, values)"},
    {"sweep", trajrobust::cli::cmd_sweep, "run models on original and perturbed inputs, write metrics and plots", true},
    {"perturbations", trajrobust::cli::cmd_perturbations, "list the perturbations and their parameters"},
    {"train", trajrobust::cli::cmd_train, "train a learned model with libtorch"},
    {"quantize", trajrobust::cli::cmd_quantize, "calibrate and quantise a learned model to int8"},
    {"reproduce", trajrobust::cli::cmd_reproduce, "the robustness study end to end: tables, figures, report", true},
    {"import-womd", trajrobust::cli::cmd_import_womd, "import Waymo Open Motion Dataset TFRecords (Scenario or tf.Example) into shards", true},
    {"import-sumo", trajrobust::cli::cmd_import_sumo, "convert a SUMO network and floating-car data into shards"},
    {"export", trajrobust::cli::cmd_export, "write perturbed scenes as Waymo Open Motion Dataset records for other models", true},
    {"score", trajrobust::cli::cmd_score, "score another model's predictions (Waymo's submission format) like the built-in models", true},
};

constexpr int kExitError = 1;
constexpr int kExitUsage = 2;

// Where the whole text of a multi-line error goes: beside the output (--out OUT
// gives OUT.error.log; never inside a run folder, whose previous outputs a
// failed run leaves as they were), or the temporary folder.
std::string error_log_path(int argc, char** argv) {
  namespace fs = std::filesystem;
  for (int i = 0; i + 1 < argc; ++i)
    if (std::string_view(argv[i]) == "--out") {
      fs::path out = argv[i + 1];
      std::error_code ec;
      while (out.has_filename() == false && out.has_parent_path() && out != out.parent_path()) out = out.parent_path();
      if (fs::is_directory(out.parent_path().empty() ? fs::path(".") : out.parent_path(), ec))
        return out.string() + ".error.log";
    }
  const char* tmp = std::getenv("TMPDIR");
  return std::string(tmp != nullptr && *tmp != '\0' ? tmp : "/tmp") + "/trajrobust-" + std::to_string(::getpid()) + ".error.log";
}

// Every error is one line. A longer text (libtorch's errors carry a backtrace)
// keeps its first line; the rest goes to a log file the line names.
// A file inside a run's partial folder (OutputDir) is named by the path it was
// being written to: OUT/FILE, not PARENT/.OUT.partial-PID/FILE.
std::string final_paths(const std::string& text) {
  static const std::regex partial(R"((^|[/\s'"])\.([^/\s]+)\.partial-[0-9]+(?=/))");
  return std::regex_replace(text, partial, "$1$2");
}

std::string one_line(const std::string& raw, int argc, char** argv) {
  const std::string what = final_paths(raw);
  const auto nl = what.find('\n');
  if (nl == std::string::npos) return what;
  const std::string log = error_log_path(argc, argv);
  std::ofstream f(log, std::ios::trunc);
  f << what << "\n";
  return what.substr(0, nl) + (f ? " (the whole message is in " + log + ")" : "");
}

void print_usage(std::ostream& os) {
  os << "usage: trajrobust COMMAND [flags]   (trajrobust COMMAND --help for its flags)\n\ncommands:\n";
  for (const auto& c : kCommands) os << "  " << c.name << std::string(15 - c.name.size(), ' ') << c.summary << "\n";
  os << "  version        print the version\n";
}

// Under MPI, what the job prints and how each rank ends (docs/distributed.md).
// A failure every rank knows of (JobError, or one before the ranks agreed on
// their inputs, which agree_on_inputs makes one) is reported once, by rank 0,
// and every rank exits with its code. A failure of one rank after that is its
// own: it prints one line naming itself and ends the whole job.
// "trajrobust NAME: " before a usage error's text, "trajrobust NAME: error: " before any other.
std::string error_head(std::string_view name, int code) {
  return "trajrobust " + std::string(name) + ": " + (code == kExitUsage ? "" : "error: ");
}

int report(std::string_view name, const std::string& message, int code) {
  trajrobust::Cluster& job = trajrobust::cluster();
  const std::string head = error_head(name, code);
  if (!job.distributed()) {
    std::cerr << head << message << "\n";
    return code;
  }
  if (!job.agreed()) {
    try {
      trajrobust::agree_on_inputs(message, code == kExitUsage, {});
    } catch (const trajrobust::JobError& e) {
      if (job.root()) std::cerr << head << e.what() << "\n";
      return e.exit_code();
    }
  }
  std::cerr << head << "rank " << job.rank() << " of " << job.size() << ": " << message << std::endl;
  job.abort(code);
  return code;  // not reached: abort ends the job
}

struct Job {
  Job(int* argc, char*** argv) {
#ifdef TRAJROBUST_WITH_MPI
    mpi = trajrobust::start_mpi_if_launched(argc, argv);
#else
    (void)argc, (void)argv;
#endif
  }
  ~Job() {
#ifdef TRAJROBUST_WITH_MPI
    if (mpi) trajrobust::finish_mpi();
#endif
  }
  bool mpi = false;
};

int run_command(const Command& c, int argc, char** argv) {
  const std::string_view name = c.name;
  trajrobust::Cluster& job = trajrobust::cluster();
  if (job.distributed() && !c.distributed) {
    if (job.root())
      std::cerr << "trajrobust " << name << ": runs in one process, not on the " << job.size()
                << " ranks of an MPI job (start it alone, or with mpirun -n 1); docs/distributed.md lists the commands that do\n";
    return kExitUsage;
  }
  try {
    return c.run(argc - 2, argv + 2);
  } catch (const trajrobust::JobError& e) {
    if (job.root()) std::cerr << error_head(name, e.exit_code()) << e.what() << "\n";
    return e.exit_code();
  } catch (const trajrobust::cli::UsageError& e) {
    return report(name, e.what(), kExitUsage);
  } catch (const std::exception& e) {  // trajrobust::Error and anything a library throws
    return report(name, one_line(e.what(), argc, argv), kExitError);
  }
}

}  // namespace

int main(int argc, char** argv) {
  trajrobust::start_program();
  const Job job(&argc, &argv);
  if (argc < 2) {
    print_usage(std::cerr);
    return kExitUsage;
  }
  const std::string_view name = argv[1];
  if (name == "--help" || name == "-h" || name == "help") {
    print_usage(std::cout);
    return 0;
  }
  if (name == "version" || name == "--version") {
    std::cout << "trajrobust " << TRAJROBUST_VERSION << "\n";
    return 0;
  }
  for (const auto& c : kCommands)
    if (c.name == name) return run_command(c, argc, argv);
  std::cerr << "trajrobust: unknown command '" << name << "' (trajrobust --help lists them)\n";
  return kExitUsage;
}
