// The figures: eval/plots/ratslam_plots.py (matplotlib) run on the CSV files the tools
// write. The script is found through RATSLAM_PLOT_SCRIPT, else where the program is installed
// (share/ratslam/ beside bin/), else in the source tree; the interpreter is RATSLAM_PYTHON,
// else /usr/bin/python3, else python3 on PATH.
#ifndef RATSLAM_EVAL_PLOTS_H_
#define RATSLAM_EVAL_PLOTS_H_

#include <string>
#include <vector>

#include "absl/status/status.h"

namespace ratslam::eval {

std::string PlotScriptPath();

// Runs `python3 ratslam_plots.py args...`; FailedPrecondition naming what is missing when
// python3, matplotlib or the script cannot be found, Internal when the script fails.
absl::Status RunPlotScript(const std::vector<std::string>& args);

}  // namespace ratslam::eval

#endif  // RATSLAM_EVAL_PLOTS_H_
