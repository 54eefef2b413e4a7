// ratslam-eval: runs the engine offline and evaluates what it built.
//
//   ratslam-eval run      [DATASET] [--config FILE] [--out DIR] [--every N] [--align A]
//   ratslam-eval clusters [DATASET] [--config FILE] [--out DIR] [--json]
//   ratslam-eval sweep    [DATASET] --sc A:B:STEP --sm A:B:STEP [--config FILE] --out DIR
//   ratslam-eval plot     trajectory|sweep|clusters|picture INPUT... [--out PNG]
//   ratslam-eval ate      --gt FILE --est FILE [--format kitti|tum] [--align se3|sim3|none]
//                         [--max-dt S] [--offset S] [--json]
//
// DATASET is `--dataset PATH` with its options (format, odometry source and noise, a
// subset); without it the built-in simulated loop route (sim/sim.h) is used.
//
// Each subcommand is a file of its own (cmd_*.cc); eval_command.h says what they share.
#include <vector>

#include "CLI/CLI.hpp"
#include "eval/eval_command.h"

int main(int argc, char** argv) {
  using namespace ratslam::eval::cmd;  // NOLINT(build/namespaces): the subcommands, by name
  CLI::App app{"ratslam-eval: run the RatSLAM engine offline and evaluate what it builds"};
  app.set_version_flag("--version", "ratslam-eval " RATSLAM_VERSION);
  app.require_subcommand(1);
  const std::vector<Command> commands = {AddRunCommand(app),    AddClustersCommand(app), AddRecognitionCommand(app),
                                         AddPlacesCommand(app), AddSweepCommand(app),    AddPlotCommand(app),
                                         AddAteCommand(app)};
  CLI11_PARSE(app, argc, argv);
  for (const Command& command : commands) {
    if (command.app->parsed()) return command.run();
  }
  return 2;
}
