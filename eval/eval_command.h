// What the subcommands of ratslam-eval share: each one's options and how it runs
// (cmd_*.cc, one file per subcommand), the config options, and how they report.
#ifndef RATSLAM_EVAL_EVAL_COMMAND_H_
#define RATSLAM_EVAL_EVAL_COMMAND_H_

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "cli/dataset_args.h"
#include "core/options.h"
#include "core/types.h"
#include "eval/ate.h"
#include "eval/clusters.h"
#include "eval/sweep.h"

namespace ratslam::eval::cmd {

// A subcommand: added to the app with its options, and run once they are parsed.
struct Command {
  CLI::App* app = nullptr;
  std::function<int()> run;
};

Command AddRunCommand(CLI::App& app);
Command AddClustersCommand(CLI::App& app);
Command AddRecognitionCommand(CLI::App& app);
Command AddPlacesCommand(CLI::App& app);
Command AddSweepCommand(CLI::App& app);
Command AddPlotCommand(CLI::App& app);
Command AddAteCommand(CLI::App& app);

// Prints the message; returns `code`, the exit status (2: usage, options or input).
int Fail(const absl::Status& status, int code = 2);

// Figures are a convenience: a missing python3 or matplotlib is reported, not fatal.
void Plot(const std::vector<std::string>& args, const std::string& what);

// A config file and the thresholds given on the command line over it.
struct ConfigArgs {
  std::string path;
  std::optional<double> s_th, s_c, s_m;
  std::string set;  // options in protobuf text format, merged over the file's
};

void AddConfigOptions(CLI::App* app, ConfigArgs& c);
absl::StatusOr<RatSlamOptions> LoadConfig(const ConfigArgs& args);
// The config and the thresholds given over it, as the reports name them.
std::string ConfigName(const ConfigArgs& c);

eval::Alignment AlignmentFromName(const std::string& name);
void PrintAte(const char* name, const std::optional<eval::AteResult>& e);
void PrintClusters(const eval::ClusterReport& c);

// The odometry of every seed of --odometry-seeds (none when it is not given), and the seeds.
absl::StatusOr<std::pair<std::vector<std::vector<Odometry>>, std::vector<uint64_t>>> SeedRuns(
    const cli::DatasetArgs& dataset);
std::string MeanStd(const eval::Spread& s);

}  // namespace ratslam::eval::cmd

#endif  // RATSLAM_EVAL_EVAL_COMMAND_H_
