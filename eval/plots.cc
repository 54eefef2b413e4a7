#include "eval/plots.h"

#include <spawn.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

extern char** environ;

namespace ratslam::eval {

std::string PlotScriptPath() {
  if (const char* path = std::getenv("RATSLAM_PLOT_SCRIPT"); path != nullptr && *path != '\0') return path;
  // An installed program finds the script where `cmake --install` put it, relative to
  // itself (a package may be unpacked under any prefix); one in the build tree, in the
  // source tree.
  std::error_code error;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", error);
  if (!error) {
    const std::filesystem::path installed = (self.parent_path() / RATSLAM_INSTALLED_PLOT_SCRIPT).lexically_normal();
    if (std::filesystem::exists(installed, error)) return installed.string();
  }
  return RATSLAM_DEFAULT_PLOT_SCRIPT;
}

namespace {

// Debian's interpreter, where apt installs matplotlib, unless told otherwise (a python3
// earlier on PATH, from pyenv or a virtualenv, may well lack it).
std::string Interpreter() {
  if (const char* python = std::getenv("RATSLAM_PYTHON"); python != nullptr && *python != '\0') return python;
  if (std::filesystem::exists("/usr/bin/python3")) return "/usr/bin/python3";
  return "python3";
}

}  // namespace

absl::Status RunPlotScript(const std::vector<std::string>& args) {
  const std::string script = PlotScriptPath();
  if (!std::filesystem::exists(script)) {
    return absl::FailedPreconditionError(
        absl::StrCat("the plotting script ", script, " is missing; set RATSLAM_PLOT_SCRIPT"));
  }
  std::vector<std::string> words = {Interpreter(), script};
  words.insert(words.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& w : words) argv.push_back(w.data());
  argv.push_back(nullptr);
  pid_t pid;
  if (posix_spawnp(&pid, words[0].c_str(), nullptr, nullptr, argv.data(), environ) != 0) {
    return absl::FailedPreconditionError(
        absl::StrCat(words[0], " cannot be run: the figures need python3 and matplotlib (RATSLAM_PYTHON)"));
  }
  int status = 0;
  if (waitpid(pid, &status, 0) < 0 || !WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    return absl::InternalError(
        absl::StrCat("plotting failed (the script says why above; without python3-matplotlib it cannot start): ",
                     absl::StrJoin(words, " ")));
  }
  return absl::OkStatus();
}

}  // namespace ratslam::eval
