#include "eval/eval_command.h"

#include <cstdio>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/status_macros.h"
#include "core/adaptive_thresholds.h"
#include "eval/plots.h"

namespace ratslam::eval::cmd {

int Fail(const absl::Status& status, int code) {
  std::fprintf(stderr, "ratslam-eval: %s\n", std::string(status.message()).c_str());
  return code;
}

void Plot(const std::vector<std::string>& args, const std::string& what) {
  if (absl::Status s = eval::RunPlotScript(args); !s.ok()) {
    std::fprintf(stderr, "ratslam-eval: no %s: %s\n", what.c_str(), std::string(s.message()).c_str());
  }
}

void AddConfigOptions(CLI::App* app, ConfigArgs& c) {
  app->add_option("--config", c.path, "options file (protobuf text format or OpenRatSLAM INI)")
      ->check(CLI::ExistingFile);
  app->add_option("--s-th", c.s_th,
                  "one threshold: local_view.vt_match_threshold (drops s_c, s_m, and adaptive thresholds)");
  app->add_option("--s-c", c.s_c, "two thresholds: local_view.vt_create_threshold");
  app->add_option("--s-m", c.s_m, "two thresholds: local_view.vt_recognize_threshold");
  app->add_option("--set", c.set,
                  "options in protobuf text format merged over the config, e.g. "
                  "'place_recognition { sequence_length: 20 }'");
}

absl::StatusOr<RatSlamOptions> LoadConfig(const ConfigArgs& args) {
  RatSlamOptions options;
  if (!args.path.empty()) {
    absl::StatusOr<RatSlamOptions> loaded = LoadOptionsFile(args.path);
    if (!loaded.ok()) return loaded.status();
    options = *loaded;
  }
  if (!args.set.empty()) {
    RatSlamOptions given;
    RATSLAM_RETURN_IF_ERROR(ParseTextStrict(args.set, "--set", &given, nullptr));
    options = MergeOptions(options, given);
  }
  LocalViewOptions& lv = *options.mutable_local_view();
  // Thresholds given on the command line are fixed ones, over an adaptive config too.
  if ((args.s_th || args.s_c || args.s_m) && UsesAdaptiveThresholds(lv)) ClearThresholdRule(lv);
  if (args.s_th) {
    lv.clear_vt_create_threshold();
    lv.clear_vt_recognize_threshold();
    lv.set_vt_match_threshold(*args.s_th);
  }
  if (args.s_c) lv.set_vt_create_threshold(*args.s_c);
  if (args.s_m) lv.set_vt_recognize_threshold(*args.s_m);
  if (absl::Status s = ValidateOptions(options); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("with the options given on the command line: ", s.message()));
  }
  return options;
}

std::string ConfigName(const ConfigArgs& c) {
  std::string name = c.path.empty() ? "defaults" : c.path;
  if (c.s_th) name += absl::StrCat(" --s-th ", *c.s_th);
  if (c.s_c) name += absl::StrCat(" --s-c ", *c.s_c);
  if (c.s_m) name += absl::StrCat(" --s-m ", *c.s_m);
  if (!c.set.empty()) name += absl::StrCat(" --set '", c.set, "'");
  return name;
}

eval::Alignment AlignmentFromName(const std::string& name) {
  return name == "none" ? eval::Alignment::kNone : name == "sim3" ? eval::Alignment::kSim3 : eval::Alignment::kSe3;
}

void PrintAte(const char* name, const std::optional<eval::AteResult>& e) {
  if (!e) return;
  std::printf("    %-28s rmse %7.3f  mean %7.3f  median %7.3f  max %7.3f  (%zu poses)\n", name, e->rmse, e->mean,
              e->median, e->max, e->n);
}

void PrintClusters(const eval::ClusterReport& c) {
  std::printf("  clusters        %zu landmarks over %zu frames (%zu frames in none)\n", c.clusters.size(), c.objects,
              c.outliers);
  std::printf("    objects per cluster      %.2f\n", c.mean_objects);
  std::printf("    cluster radius (eq. 8)   %.4f   mean distance to the centre %.4f\n", c.mean_radius, c.mean_distance);
  std::printf("    nearest other object     %.4f\n", c.mean_nearest_other);
  std::printf("    Dunn index               %.3f per cluster (%zu single-object clusters left out); eq. 10: %.3f\n",
              c.mean_dunn, c.infinite_dunn, c.dunn_index);
}

absl::StatusOr<std::pair<std::vector<std::vector<Odometry>>, std::vector<uint64_t>>> SeedRuns(
    const cli::DatasetArgs& dataset) {
  if (dataset.seeds.empty()) return std::pair{std::vector<std::vector<Odometry>>{}, std::vector<uint64_t>{}};
  if (std::optional<std::string> same = cli::SeedsWithoutNoise(dataset)) {
    std::fprintf(stderr, "warning: %s\n", same->c_str());
  }
  absl::StatusOr<std::vector<uint64_t>> seeds = cli::ParseSeeds(dataset.seeds);
  if (!seeds.ok()) return seeds.status();
  absl::StatusOr<std::vector<std::vector<Odometry>>> runs = cli::OdometryForSeeds(dataset, *seeds);
  if (!runs.ok()) return runs.status();
  return std::pair{std::move(*runs), std::move(*seeds)};
}

std::string MeanStd(const eval::Spread& s) { return absl::StrFormat("%.3f +- %.3f", s.mean, s.std); }

}  // namespace ratslam::eval::cmd
