#include "eval/eval_command.h"

#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "core/adaptive_thresholds.h"
#include "dataset/dataset.h"
#include "eval/offline_run.h"
#include "nlohmann/json.hpp"

namespace ratslam::eval::cmd {
namespace {

struct ClustersArgs {
  cli::DatasetArgs dataset;
  ConfigArgs config;
  std::string out;
  std::string points;
  bool json = false;
  bool quiet = false;
};

int Clusters(const ClustersArgs& args) {
  absl::StatusOr<RatSlamOptions> options = LoadConfig(args.config);
  if (!options.ok()) return Fail(options.status());
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> dataset = cli::OpenDatasetFromArgs(args.dataset);
  if (!dataset.ok()) return Fail(dataset.status());
  absl::StatusOr<eval::LocalViewRun> run = eval::RunLocalView(options->local_view(), **dataset, !args.quiet);
  if (!run.ok()) return Fail(run.status(), 1);
  const eval::ClusterReport report =
      eval::ComputeClusters(LocalViewMatcher(options->local_view()), run->templates, run->views, run->cluster);
  if (!args.out.empty()) {
    std::error_code error;
    std::filesystem::create_directories(args.out, error);
    const std::string csv = (std::filesystem::path(args.out) / "clusters.csv").string();
    if (absl::Status s = eval::WriteClusterCsv(report, csv); !s.ok()) return Fail(s, 1);
    Plot({"clusters", (std::filesystem::path(args.out) / "clusters.png").string(), csv}, "cluster histograms");
  }
  if (!args.points.empty()) {
    // Every frame's view and cluster, and every template (the centres), for Fig. 2.
    std::FILE* f = std::fopen(args.points.c_str(), "w");
    if (f == nullptr) return Fail(absl::PermissionDeniedError(absl::StrCat("cannot write ", args.points)), 1);
    const size_t cells = static_cast<size_t>(run->templates.cell_count());
    std::fprintf(f, "kind,index,cluster");
    for (size_t c = 0; c < cells; ++c) std::fprintf(f, ",v%zu", c);
    std::fprintf(f, "\n");
    for (size_t i = 0; i < run->cluster.size(); ++i) {
      std::fprintf(f, "frame,%zu,%s", i, run->cluster[i] ? std::to_string(*run->cluster[i]).c_str() : "");
      for (size_t c = 0; c < cells; ++c) std::fprintf(f, ",%.6f", run->views[i * cells + c] / 255.0);
      std::fprintf(f, "\n");
    }
    for (uint32_t k = 0; k < run->templates.size(); ++k) {
      std::fprintf(f, "template,%u,%u", k, k);
      for (uint8_t v : run->templates.cells(k)) std::fprintf(f, ",%.6f", v / 255.0);
      std::fprintf(f, "\n");
    }
    if (std::fclose(f) != 0) return Fail(absl::DataLossError(absl::StrCat("writing ", args.points, " failed")), 1);
  }
  if (args.json) {
    nlohmann::json j = nlohmann::json::parse(eval::ClusterSummaryJson(report));
    j["thresholds"] = {
        {"adaptive", run->adaptive_thresholds}, {"s_c", run->thresholds.create}, {"s_m", run->thresholds.recognize}};
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("ratslam-eval clusters: %s\n", (*dataset)->description().c_str());
    std::printf("  thresholds      %s%s\n", DescribeThresholds(run->thresholds, run->adaptive_thresholds, 0).c_str(),
                run->adaptive_thresholds ? " at the end" : "");
    PrintClusters(report);
  }
  return 0;
}

}  // namespace

Command AddClustersCommand(CLI::App& app) {
  auto args_ptr = std::make_shared<ClustersArgs>();
  ClustersArgs& args = *args_ptr;
  CLI::App* clusters_cmd =
      app.add_subcommand("clusters", "the clustering metrics of the landmarks a dataset makes (Table 2, Figs. 6-7)");
  cli::AddDatasetOptions(clusters_cmd, args.dataset);
  AddConfigOptions(clusters_cmd, args.config);
  clusters_cmd->add_option("--out", args.out, "write clusters.csv here");
  clusters_cmd->add_flag("--json", args.json, "print one JSON object instead of the table");
  clusters_cmd->add_flag("--quiet", args.quiet, "no progress output");
  clusters_cmd->add_option("--points", args.points, "write every view and template to this CSV (Fig. 2)");
  return {clusters_cmd, [args_ptr] {
            // An OpenRatSLAM INI names its bag topics' root ([general] topic_root).
            args_ptr->dataset.config_path = args_ptr->config.path;
            return Clusters(*args_ptr);
          }};
}

}  // namespace ratslam::eval::cmd
