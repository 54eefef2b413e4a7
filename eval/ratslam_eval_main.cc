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
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/strings/numbers.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "cli/dataset_args.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "core/adaptive_thresholds.h"
#include "core/angles.h"
#include "core/engine.h"
#include "core/options.h"
#include "dataset/dataset.h"
#include "eval/ate.h"
#include "eval/clusters.h"
#include "eval/offline_run.h"
#include "eval/place_recognition.h"
#include "eval/plots.h"
#include "eval/recognition.h"
#include "eval/sweep.h"
#include "nlohmann/json.hpp"
#include "sim/sim.h"
#include "storage/live_map.h"
#include "storage/sqlite_map_store.h"

namespace ratslam {

using eval::AddDatasetOptions;
using eval::DatasetArgs;
using eval::OpenDatasetFromArgs;

namespace {

int Fail(const absl::Status& status, int code = 2) {
  std::fprintf(stderr, "ratslam-eval: %s\n", std::string(status.message()).c_str());
  return code;
}

// Figures are a convenience: a missing python3 or matplotlib is reported, not fatal.
void Plot(const std::vector<std::string>& args, const std::string& what) {
  if (absl::Status s = eval::RunPlotScript(args); !s.ok()) {
    std::fprintf(stderr, "ratslam-eval: no %s: %s\n", what.c_str(), std::string(s.message()).c_str());
  }
}

// A config file and the thresholds given on the command line over it.
struct ConfigArgs {
  std::string path;
  std::optional<double> s_th, s_c, s_m;
  std::string set;  // options in protobuf text format, merged over the file's
};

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

struct RunArgs {
  DatasetArgs dataset;
  ConfigArgs config;
  // Mapping into a map database: the map (created with the config's options when new,
  // continued under its own stored options otherwise) and whether to resume the agent state
  // of this tool's last session on it.
  std::string db;
  std::string map_name = "default";
  bool resume = false;
  std::string align = "se3";
  std::string out;
  int every = 50;
  bool quiet = false;
};

// A map of a map database, with this run's session on it.
struct PersistentMap {
  std::unique_ptr<storage::MapStore> store;
  std::unique_ptr<storage::LiveMap> live;
  storage::LiveSession* session = nullptr;
};

absl::StatusOr<PersistentMap> OpenPersistentMap(const RunArgs& args, const RatSlamOptions& options) {
  PersistentMap p;
  RATSLAM_ASSIGN_OR_RETURN(p.store, storage::OpenSqliteMapStore(args.db, {}));
  const storage::LiveMap::Options live_options{.checkpoint_every_frames =
                                                   storage::StoreOptions().checkpoint_every_frames()};
  absl::StatusOr<storage::MapInfo> info = p.store->GetMap(args.map_name);
  if (info.ok()) {
    RATSLAM_ASSIGN_OR_RETURN(p.live, storage::LiveMap::Load(*p.store, args.map_name, live_options));
    if (!args.config.path.empty() && info->options.SerializeAsString() != options.SerializeAsString()) {
      std::fprintf(stderr,
                   "ratslam-eval: note: map '%s' keeps the options it was created with; --config and the "
                   "thresholds given are not used\n",
                   args.map_name.c_str());
    }
    std::printf("continuing map '%s' of %s: %u landmarks, %u experiences\n", args.map_name.c_str(), args.db.c_str(),
                p.live->map().templates().size(), p.live->map().graph().size());
  } else if (absl::IsNotFound(info.status())) {
    RATSLAM_RETURN_IF_ERROR(p.store->CreateMap(args.map_name, options).status());
    RATSLAM_ASSIGN_OR_RETURN(
        p.live, storage::LiveMap::Open(*p.store, args.map_name, std::make_unique<Map>(options), live_options));
    std::printf("new map '%s' in %s\n", args.map_name.c_str(), args.db.c_str());
  } else {
    return info.status();
  }
  std::optional<uint32_t> resumed_from;
  RATSLAM_ASSIGN_OR_RETURN(
      p.session, p.live->OpenSession("ratslam-eval", storage::SessionMode::kMapping, args.resume, &resumed_from));
  if (resumed_from) {
    std::printf("resuming session %u (after %llu frames)\n", *resumed_from,
                static_cast<unsigned long long>(p.session->agent.frames));
  } else if (args.resume) {
    std::printf("no earlier session of ratslam-eval on this map to resume; starting afresh\n");
  }
  return p;
}

// The odometry of every seed of --odometry-seeds (none when it is not given), and the seeds.
absl::StatusOr<std::pair<std::vector<std::vector<Odometry>>, std::vector<uint64_t>>> SeedRuns(
    const DatasetArgs& dataset) {
  if (dataset.seeds.empty()) return std::pair{std::vector<std::vector<Odometry>>{}, std::vector<uint64_t>{}};
  if (std::optional<std::string> same = eval::SeedsWithoutNoise(dataset)) {
    std::fprintf(stderr, "warning: %s\n", same->c_str());
  }
  absl::StatusOr<std::vector<uint64_t>> seeds = eval::ParseSeeds(dataset.seeds);
  if (!seeds.ok()) return seeds.status();
  absl::StatusOr<std::vector<std::vector<Odometry>>> runs = eval::OdometryForSeeds(dataset, *seeds);
  if (!runs.ok()) return runs.status();
  return std::pair{std::move(*runs), std::move(*seeds)};
}

std::string MeanStd(const eval::Spread& s) { return absl::StrFormat("%.3f +- %.3f", s.mean, s.std); }

// run --odometry-seeds: the same frames under each seed's odometry, each run reported, then
// the mean and spread of every figure.
int RunSeeds(const RunArgs& args, const RatSlamOptions& options, eval::Dataset& data) {
  if (!args.db.empty()) {
    return Fail(
        absl::InvalidArgumentError("--odometry-seeds and --db do not go together: a map database keeps one run"));
  }
  auto seed_runs = SeedRuns(args.dataset);
  if (!seed_runs.ok()) return Fail(seed_runs.status());
  const auto& [odometry_runs, seeds] = *seed_runs;
  std::printf("ratslam-eval run: %s, odometry seeds %s\n", data.description().c_str(), args.dataset.seeds.c_str());
  absl::StatusOr<eval::CachedFrames> frames = eval::CacheFrames(options, data, !args.quiet);
  if (!frames.ok()) return Fail(frames.status(), 1);
  const eval::Alignment alignment = AlignmentFromName(args.align);
  absl::StatusOr<std::vector<eval::RepeatedRun>> runs = eval::RunRepeated(options, *frames, odometry_runs, alignment);
  if (!runs.ok()) return Fail(runs.status(), 1);
  std::printf("\n%8s %10s %8s %14s %14s %14s  %s\n", "seed", "landmarks", "loops", "online ATE", "map ATE",
              "odometry ATE", "thresholds at the end");
  std::vector<eval::RunSummary> summaries;
  auto cell = [](const std::optional<eval::AteResult>& a) { return a ? absl::StrFormat("%.3f", a->mean) : "-"; };
  for (size_t k = 0; k < runs->size(); ++k) {
    const eval::RunSummary& s = (*runs)[k].summary;
    summaries.push_back(s);
    std::printf("%8llu %10zu %8zu %14s %14s %14s  %s\n", static_cast<unsigned long long>(seeds[k]), s.landmarks,
                s.loop_closures, cell(s.ate).c_str(), cell(s.map_ate).c_str(), cell(s.odometry_ate).c_str(),
                DescribeThresholds(s.final_thresholds, s.adaptive_thresholds, s.threshold_samples).c_str());
  }
  const eval::Spread online = eval::SpreadOf(summaries, eval::OnlineAteMean),
                     map = eval::SpreadOf(summaries, eval::MapAteMean),
                     odometry = eval::SpreadOf(summaries, eval::OdometryAteMean);
  std::printf(
      "%8s %10.0f %8s %14s %14s %14s  (mean +- std over the runs, m)\n", "all",
      eval::SpreadOf(summaries, [](const eval::RunSummary& s) { return std::optional(double(s.landmarks)); }).mean, "",
      MeanStd(online).c_str(), MeanStd(map).c_str(), MeanStd(odometry).c_str());
  if (args.out.empty()) return 0;
  const std::filesystem::path out(args.out);
  std::error_code error;
  std::filesystem::create_directories(out, error);
  nlohmann::json per_seed = nlohmann::json::array();
  for (size_t k = 0; k < runs->size(); ++k) {
    const std::string dir = (out / absl::StrCat("seed-", seeds[k])).string();
    const nlohmann::json extra = {{"dataset", data.description()},
                                  {"config", ConfigName(args.config)},
                                  {"align", args.align},
                                  {"odometry_seed", seeds[k]}};
    if (absl::Status s = eval::WriteRun(dir, (*runs)[k].run, (*runs)[k].summary, extra.dump()); !s.ok()) {
      return Fail(s, 1);
    }
    per_seed.push_back(nlohmann::json::parse(eval::SummaryJson((*runs)[k].summary, extra.dump())));
  }
  auto spread = [](const eval::Spread& s) { return nlohmann::json{{"mean", s.mean}, {"std", s.std}}; };
  const nlohmann::json summary = {{"dataset", data.description()},
                                  {"config", ConfigName(args.config)},
                                  {"align", args.align},
                                  {"odometry_seeds", seeds},
                                  {"ate_mean", spread(online)},
                                  {"map_ate_mean", spread(map)},
                                  {"odometry_ate_mean", spread(odometry)},
                                  {"runs", per_seed}};
  std::ofstream json(out / "summary.json");
  json << summary.dump(2) << "\n";
  if (!json.flush()) return Fail(absl::DataLossError(absl::StrCat("writing into ", args.out, " failed")), 1);
  if (summaries.front().ate) {
    Plot({"trajectory", (out / absl::StrCat("seed-", seeds.front())).string(),
          (out / absl::StrCat("seed-", seeds.front()) / "trajectory.png").string()},
         "trajectory figure");
  }
  std::printf("  results in      %s (summary.json; seed-N/ per run)\n", args.out.c_str());
  return 0;
}

int Run(const RunArgs& args) {
  absl::StatusOr<RatSlamOptions> options = LoadConfig(args.config);
  if (!options.ok()) return Fail(options.status());
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(*options);
  if (!engine.ok()) return Fail(engine.status());
  absl::StatusOr<std::unique_ptr<eval::Dataset>> dataset = OpenDatasetFromArgs(args.dataset);
  if (!dataset.ok()) return Fail(dataset.status());
  eval::Dataset& data = **dataset;
  if (data.camera_fov_deg() && data.odometry().empty() &&
      std::fabs(*data.camera_fov_deg() - options->visual_odometry().camera_fov_deg()) > 2) {
    std::fprintf(stderr,
                 "ratslam-eval: note: the calibration gives a %.1f degree field of view, the config's "
                 "visual_odometry.camera_fov_deg is %.1f\n",
                 *data.camera_fov_deg(), options->visual_odometry().camera_fov_deg());
  }

  if (!args.dataset.seeds.empty()) return RunSeeds(args, *options, data);
  std::printf("ratslam-eval run: %s\n", data.description().c_str());
  if (args.every > 0) {
    std::printf("%7s %9s %9s %9s %7s  %-8s %6s %7s  %6s %-8s %s\n", "frame", "t", "x", "y", "theta", "landmark", "id",
                "d", "exp", "action", "loops");
  }
  std::unique_ptr<Map> map;
  Agent agent;
  std::optional<PersistentMap> stored;
  if (!args.db.empty()) {
    absl::StatusOr<PersistentMap> opened = OpenPersistentMap(args, *options);
    if (!opened.ok()) return Fail(opened.status());
    stored = std::move(*opened);
  } else {
    map = (*engine)->NewMap();
    agent = (*engine)->NewAgent();
  }
  size_t loops = 0;
  eval::RunOptions run_options;
  run_options.progress = !args.quiet && args.every == 0;
  run_options.keep_views = !args.out.empty();
  run_options.on_frame = [&](const eval::FrameRecord& f) {
    loops += f.result.loop_closure;
    if (args.every <= 0 || f.index % static_cast<size_t>(args.every) != 0) return;
    const FrameResult& r = f.result;
    std::printf("%7zu %9.2f %9.3f %9.3f %7.3f  %-8s %6d %7.4f  %6d %-8s %zu\n", f.index, f.timestamp, r.pose.x,
                r.pose.y, r.pose.theta, LandmarkKindName(r.landmark.kind),
                r.landmark.id == kNoId ? -1 : static_cast<int>(r.landmark.id),
                std::isfinite(r.landmark.distance) ? r.landmark.distance : -1.0,
                r.experience_id ? static_cast<int>(*r.experience_id) : -1, ExperienceActionName(r.action), loops);
  };
  absl::StatusOr<eval::RunResult> run;
  uint32_t session_id = 0;
  if (stored) {
    storage::LiveMap& live = *stored->live;
    session_id = stored->session->id;
    // Committed every frame, so that the map survives whatever happens to this process.
    run_options.after_step = [&](const eval::FrameRecord&) {
      RATSLAM_RETURN_IF_ERROR(live.Commit());
      return live.CheckpointIfDue();
    };
    run = eval::RunDataset(
        [&](const Frame& frame, FrameResult* result) { return live.Step(*stored->session, frame, result); },
        live.engine(), data, run_options);
    // Whatever happened, save where the agent got to and end the session.
    if (absl::Status ended = live.End(stored->session, run.ok()); !ended.ok()) return Fail(ended, 1);
  } else {
    run = eval::RunDataset(**engine, *map, agent, data, run_options);
  }
  if (!run.ok()) return Fail(run.status(), 1);
  const Map& result_map = stored ? stored->live->map() : *map;
  const eval::RunSummary summary = eval::Summarise(result_map, *run, AlignmentFromName(args.align));

  std::printf("\nmap statistics\n");
  std::printf("  frames          %zu (%.0f frames/s in the engine, %.1f s in all)\n", summary.frames,
              summary.frames / std::max(summary.engine_seconds, 1e-9), summary.wall_seconds);
  std::printf("  landmarks       %zu (frames: %zu created, %zu matched, %zu with no landmark)\n", summary.landmarks,
              summary.frames_created, summary.frames_matched, summary.frames_without_landmark);
  const AdaptiveThresholds* adaptive = result_map.adaptive_thresholds();
  std::printf(
      "  thresholds      %s%s\n",
      DescribeThresholds(result_map.thresholds(), adaptive != nullptr, adaptive ? adaptive->samples() : 0).c_str(),
      adaptive ? " at the end" : "");
  std::printf("  experiences     %zu\n", summary.experiences);
  std::printf("  links           %zu (%zu frames closed a loop)\n", summary.links, summary.loop_closures);
  std::printf("  map size        %zu bytes exported (%zu of templates, %zu of graph in memory)\n", summary.map_bytes,
              summary.template_bytes, summary.graph_bytes);
  if (stored) {
    absl::StatusOr<storage::MapStats> stats = stored->store->GetStats(args.map_name);
    if (!stats.ok()) return Fail(stats.status(), 1);
    std::printf("  stored          map '%s' in %s, session %u: %s on disk (%s of templates, %s of graph)\n",
                args.map_name.c_str(), args.db.c_str(), session_id, storage::FormatBytes(stats->map_bytes).c_str(),
                storage::FormatBytes(stats->template_bytes).c_str(), storage::FormatBytes(stats->graph_bytes).c_str());
  }
  if (summary.ate) {
    std::printf("  position error against ground truth after %s alignment (m)\n", args.align.c_str());
    PrintAte("final map, as kept", summary.map_ate);
    PrintAte("final map, engine's poses", summary.engine_map_ate);
    PrintAte("poses as reported online", summary.ate);
    PrintAte("odometry alone", summary.odometry_ate);
  }
  if (summary.revisits && summary.revisits->frames > 0) {
    const eval::RevisitRecognition& r = *summary.revisits;
    auto share = [&](size_t n) { return 100.0 * n / r.frames; };
    std::printf(
        "  revisits        %zu frames come back to a place: %.0f%% matched a landmark of it, %.0f%% another, "
        "%.0f%% in the gap, %.0f%% made one%s\n",
        r.frames, share(r.matched_right), share(r.matched_other), share(r.in_gap), share(r.created),
        r.matched_unknown > 0 ? absl::StrFormat(", %.0f%% one of unknown place", share(r.matched_unknown)).c_str()
                              : "");
    std::printf(
        "                  %zu frames matched a landmark made %.0f s or more before, %zu of them (%.1f%%) one "
        "of another place\n",
        r.recognitions, eval::RevisitRecognition::kAfterS, r.false_recognitions,
        r.recognitions > 0 ? 100.0 * r.false_recognitions / r.recognitions : 0.0);
    std::printf(
        "                  sequences recognised %.0f%% of them, %.0f%% as another place; %.0f%% were "
        "recognised either way\n",
        share(r.place_right), share(r.place_other), share(r.recognised));
  }
  if (summary.revisits) {
    const eval::RevisitRecognition& r = *summary.revisits;
    std::printf("  sequence loops  %zu closed, %zu of them (%.1f%%) to another place\n", r.place_closures,
                r.false_place_closures, r.place_closures > 0 ? 100.0 * r.false_place_closures / r.place_closures : 0.0);
  }
  if (!args.out.empty()) {
    const eval::ClusterReport clusters = eval::ClustersOfRun(result_map, *run);
    PrintClusters(clusters);
    nlohmann::json extra = {{"dataset", data.description()},
                            {"config", ConfigName(args.config)},
                            {"align", args.align},
                            {"clusters", nlohmann::json::parse(eval::ClusterSummaryJson(clusters))}};
    absl::Status s = eval::WriteRun(args.out, *run, summary, extra.dump());
    if (s.ok()) s = eval::WriteClusterCsv(clusters, (std::filesystem::path(args.out) / "clusters.csv").string());
    if (!s.ok()) return Fail(s, 1);
    const std::filesystem::path out(args.out);
    if (summary.ate) Plot({"trajectory", args.out, (out / "trajectory.png").string()}, "trajectory figure");
    Plot({"clusters", (out / "clusters.png").string(), (out / "clusters.csv").string()}, "cluster histograms");
    std::printf(
        "  results in      %s (trajectory.tum/.kitti, frames.csv, aligned.csv, clusters.csv, summary.json, "
        "*.png)\n",
        args.out.c_str());
  }
  return 0;
}

struct ClustersArgs {
  DatasetArgs dataset;
  ConfigArgs config;
  std::string out;
  std::string points;
  bool json = false;
  bool quiet = false;
};

int Clusters(const ClustersArgs& args) {
  absl::StatusOr<RatSlamOptions> options = LoadConfig(args.config);
  if (!options.ok()) return Fail(options.status());
  absl::StatusOr<std::unique_ptr<eval::Dataset>> dataset = OpenDatasetFromArgs(args.dataset);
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

struct RecognitionArgs {
  DatasetArgs dataset;
  std::string revisit;  // read with the route's dataset options
  ConfigArgs config;
  int tolerance = 5;
  RecognitionOptions recognition;
  bool json = false;
  bool quiet = false;
};

int RecognitionCommand(const RecognitionArgs& args) {
  absl::StatusOr<RatSlamOptions> options = LoadConfig(args.config);
  if (!options.ok()) return Fail(options.status());
  absl::StatusOr<std::unique_ptr<eval::Dataset>> route = OpenDatasetFromArgs(args.dataset);
  if (!route.ok()) return Fail(route.status());
  std::unique_ptr<eval::Dataset> revisit;
  if (!args.revisit.empty()) {
    DatasetArgs revisit_args = args.dataset;  // the route's options, another folder
    revisit_args.path = args.revisit;
    absl::StatusOr<std::unique_ptr<eval::Dataset>> opened = OpenDatasetFromArgs(revisit_args);
    if (!opened.ok()) return Fail(opened.status());
    revisit = std::move(*opened);
  }
  absl::StatusOr<eval::RecognitionReport> report =
      eval::MeasureRecognition(*options, **route, revisit.get(), args.recognition, args.tolerance, !args.quiet);
  if (!report.ok()) return Fail(report.status(), 1);
  if (args.json) {
    std::printf("%s\n", eval::RecognitionJson(*report).c_str());
    return 0;
  }
  auto percent = [](size_t part, size_t whole) { return whole == 0 ? 0.0 : 100.0 * part / whole; };
  auto shares = [&](const char* what, const eval::RecognitionShares& s) {
    std::printf(
        "  %-22s found %5.1f%% (%5.1f%% of them right), ambiguous %5.1f%% (nearest right %5.1f%%), "
        "not found %5.1f%% (%zu frames)\n",
        what, percent(s.found, s.frames), percent(s.found_right, s.found), percent(s.ambiguous, s.frames),
        percent(s.ambiguous_right, s.ambiguous), percent(s.not_found, s.frames), s.frames);
  };
  std::printf("ratslam-eval recognition: %s%s\n", (*route)->description().c_str(),
              revisit ? absl::StrCat("; revisit ", revisit->description()).c_str() : "");
  std::printf("  landmarks              %zu; %s\n", report->landmarks,
              DescribeThresholds(report->thresholds, report->adaptive_thresholds, 0).c_str());
  shares("own route, one image", report->own_route);
  if (report->has_revisit) {
    shares("revisit, one image", report->revisit);
    std::printf("  %-22s matched to the route's landmarks %5.1f%% of frames, right %5.1f%% of those (%zu frames)\n",
                "revisit, mapped on", percent(report->revisit_matched_to_route, report->revisit_frames),
                percent(report->revisit_matched_right, report->revisit_matched_to_route), report->revisit_frames);
  }
  std::printf("  (right: a landmark one of the route's frames had within %d frames of the place)\n", args.tolerance);
  return 0;
}

struct PlacesArgs {
  DatasetArgs dataset;
  std::string queries;  // read with the route's dataset options, but its own frames
  size_t queries_first = 0, queries_step = 0, queries_count = 0;
  ConfigArgs config;
  std::string lengths = "1,5,10,20";
  double tolerance = 3;
  std::string out, answers;
  bool json = false;
  bool quiet = false;
  bool rebuilt_places = false;
};

absl::StatusOr<std::vector<int>> ParseLengths(const std::string& text) {
  std::vector<int> lengths;
  for (absl::string_view part : absl::StrSplit(text, ',')) {
    int length = 0;
    if (!absl::SimpleAtoi(part, &length) || length < 1 || length > 100) {
      return absl::InvalidArgumentError(
          absl::StrCat("--lengths: \"", part, "\" is not a sequence length in [1, 100]; give e.g. 1,5,10,20"));
    }
    lengths.push_back(length);
  }
  return lengths;
}

int PlacesCommand(const PlacesArgs& args) {
  absl::StatusOr<RatSlamOptions> options = LoadConfig(args.config);
  if (!options.ok()) return Fail(options.status());
  absl::StatusOr<std::vector<int>> lengths = ParseLengths(args.lengths);
  if (!lengths.ok()) return Fail(lengths.status());
  absl::StatusOr<std::unique_ptr<eval::Dataset>> route = OpenDatasetFromArgs(args.dataset);
  if (!route.ok()) return Fail(route.status());
  DatasetArgs query_args = args.dataset;  // the route's options, its own folder and frames
  query_args.path = args.queries;
  query_args.first = args.queries_first;
  query_args.step = args.queries_step == 0 ? args.dataset.step : args.queries_step;
  query_args.count = args.queries_count == 0 ? args.dataset.count : args.queries_count;
  absl::StatusOr<std::unique_ptr<eval::Dataset>> queries = OpenDatasetFromArgs(query_args);
  if (!queries.ok()) return Fail(queries.status());
  absl::StatusOr<eval::PlaceRecognitionReport> report =
      eval::MeasurePlaceRecognition(*options, **route, **queries,
                                    {.lengths = *lengths,
                                     .tolerance = args.tolerance,
                                     .rebuilt_places = args.rebuilt_places,
                                     .progress = !args.quiet});
  if (!report.ok()) return Fail(report.status(), 1);
  const std::string json = eval::PlaceRecognitionJson(*report);
  if (!args.out.empty()) {
    if (absl::Status s = WriteStringToFile(args.out, json + "\n"); !s.ok()) return Fail(s);
  }
  if (!args.answers.empty()) {
    if (absl::Status s = eval::WritePlaceAnswersCsv(*report, args.answers); !s.ok()) return Fail(s);
  }
  if (args.json) {
    std::printf("%s\n", json.c_str());
    return 0;
  }
  std::printf("ratslam-eval places: map %s; queries %s\n", (*route)->description().c_str(),
              (*queries)->description().c_str());
  std::printf("  map: %zu places%s (%.0f bytes each in memory), %zu experiences, %zu landmarks\n", report->places,
              args.rebuilt_places ? " rebuilt from its experiences" : "",
              report->places == 0 ? 0.0 : static_cast<double>(report->place_bytes) / report->places,
              report->experiences, report->landmarks);
  std::printf("  %-9s %8s %10s %14s %15s %8s %20s\n", "sequence", "queries", "recall@1", "R @99% prec.",
              "R @100% prec.", "AP", "localised (right)");
  for (const eval::PlaceCurve& c : report->curves) {
    std::printf("  %-9d %8zu %9.1f%% %13.1f%% %14.1f%% %8.3f %11zu (%5.1f%%)\n", c.sequence_length, c.queries,
                100 * c.recall_at_1, 100 * c.recall_at_99, 100 * c.recall_at_100, c.average_precision, c.localised,
                c.localised == 0 ? 0.0 : 100.0 * c.localised_right / c.localised);
  }
  std::printf(
      "  (right: the place's mapping frame within %g of the query by ground truth; frames scored from the "
      "first full sequence on)\n",
      args.tolerance);
  if (!args.out.empty()) {
    const std::filesystem::path png = std::filesystem::path(args.out).replace_extension(".png");
    Plot({"places", png.string(), args.out, "--labels", (*queries)->description()}, "precision-recall figure");
  }
  return 0;
}

struct SweepArgs {
  DatasetArgs dataset;
  ConfigArgs config;
  std::string s_c = "0.02:0.12:0.01";
  std::string s_m = "0.02:0.12:0.01";
  std::string align = "se3";
  std::string out;
  int threads = 0;
  bool adaptive = false;
  bool quiet = false;
};

int Sweep(const SweepArgs& args) {
  absl::StatusOr<RatSlamOptions> options = LoadConfig(args.config);
  if (!options.ok()) return Fail(options.status());
  absl::StatusOr<std::vector<double>> s_c = eval::ParseRange(args.s_c);
  if (!s_c.ok()) return Fail(absl::InvalidArgumentError(absl::StrCat("--sc: ", s_c.status().message())));
  absl::StatusOr<std::vector<double>> s_m = eval::ParseRange(args.s_m);
  if (!s_m.ok()) return Fail(absl::InvalidArgumentError(absl::StrCat("--sm: ", s_m.status().message())));
  auto seed_runs = SeedRuns(args.dataset);
  if (!seed_runs.ok()) return Fail(seed_runs.status());
  const auto& [odometry_runs, seeds] = *seed_runs;
  absl::StatusOr<std::unique_ptr<eval::Dataset>> dataset = OpenDatasetFromArgs(args.dataset);
  if (!dataset.ok()) return Fail(dataset.status());
  std::printf("ratslam-eval sweep: %s%s\n", (*dataset)->description().c_str(),
              seeds.empty() ? "" : absl::StrCat(", odometry seeds ", args.dataset.seeds).c_str());
  absl::StatusOr<eval::CachedFrames> frames = eval::CacheFrames(*options, **dataset, !args.quiet);
  if (!frames.ok()) return Fail(frames.status(), 1);
  eval::SweepOptions sweep;
  sweep.s_c = *s_c;
  sweep.s_m = *s_m;
  sweep.odometry_runs = odometry_runs;
  sweep.alignment = AlignmentFromName(args.align);
  sweep.threads = args.threads;
  sweep.progress = !args.quiet;
  absl::StatusOr<std::vector<eval::SweepPoint>> points = eval::RunSweep(*options, *frames, sweep);
  if (!points.ok()) return Fail(points.status(), 1);
  std::error_code error;
  std::filesystem::create_directories(args.out, error);
  const std::filesystem::path out(args.out);
  const std::string csv = (out / "sweep.csv").string();
  if (absl::Status s = eval::WriteSweepCsv(*points, csv); !s.ok()) return Fail(s, 1);
  if (absl::Status s = eval::WriteSweepRunsCsv(*points, seeds, (out / "sweep_runs.csv").string()); !s.ok()) {
    return Fail(s, 1);
  }
  const bool repeated = sweep.odometry_runs.size() > 1;
  std::printf("%8s %8s %10s %12s %18s %10s\n", "s_c", "s_m", "landmarks", "map bytes",
              repeated ? "ATE mean (+- std)" : "ATE mean", "ATE max");
  for (const eval::SweepPoint& p : *points) {
    const eval::RunSummary& r = p.runs.front();
    const eval::Spread ate = eval::SpreadOf(p.runs, eval::OnlineAteMean);
    std::printf("%8.4g %8.4g %10zu %12zu %18s %10.3f%s\n", p.s_c, p.s_m, r.landmarks, r.map_bytes,
                repeated ? MeanStd(ate).c_str() : absl::StrFormat("%.3f", ate.mean).c_str(),
                eval::SpreadOf(p.runs, eval::OnlineAteMax).mean, p.s_c == p.s_m ? "  (one threshold)" : "");
  }
  std::vector<std::string> plot = {"sweep", csv, args.out};
  if (args.adaptive) {
    // Where the adaptive mode lands on the same frames, to mark on the sweep's figures.
    absl::StatusOr<std::vector<eval::RepeatedRun>> repeated_runs = eval::RunRepeated(
        eval::WithAdaptiveThresholds(*options), *frames, sweep.odometry_runs, sweep.alignment, args.threads);
    if (!repeated_runs.ok()) return Fail(repeated_runs.status(), 1);
    std::vector<eval::RunSummary> runs;
    for (const eval::RepeatedRun& run : *repeated_runs) runs.push_back(run.summary);
    const eval::RunSummary& r = runs.front();
    const eval::Spread ate = eval::SpreadOf(runs, eval::OnlineAteMean),
                       map_ate = eval::SpreadOf(runs, eval::MapAteMean);
    const std::string path = (out / "adaptive.json").string();
    std::ofstream json(path);
    json << nlohmann::json{{"s_c", r.final_thresholds.create},
                           {"s_m", r.final_thresholds.recognize},
                           {"landmarks", r.landmarks},
                           {"runs", runs.size()},
                           {"ate_mean", ate.mean},
                           {"ate_mean_std", ate.std},
                           {"map_ate_mean", map_ate.mean},
                           {"map_ate_mean_std", map_ate.std}}
                .dump(2)
         << "\n";
    if (!json.flush()) return Fail(absl::DataLossError(absl::StrCat("writing ", path, " failed")), 1);
    std::printf("%8.4g %8.4g %10zu %12zu %18s %10.3f  (adaptive, where it ends; %s)\n", r.final_thresholds.create,
                r.final_thresholds.recognize, r.landmarks, r.map_bytes,
                repeated ? MeanStd(ate).c_str() : absl::StrFormat("%.3f", ate.mean).c_str(),
                eval::SpreadOf(runs, eval::OnlineAteMax).mean, path.c_str());
    plot.insert(plot.end(), {"--adaptive", path});
  }
  Plot(plot, "sweep figures");
  std::printf("wrote %s and its figures (%zu pairs x %zu runs)\n", csv.c_str(), points->size(),
              points->front().runs.size());
  return 0;
}

struct PlotArgs {
  std::string kind;
  std::vector<std::string> inputs;
  std::string out;
  std::vector<std::string> labels;
  int shift = 4;
};

int PlotCommand(const PlotArgs& args) {
  std::vector<std::string> words;
  namespace fs = std::filesystem;
  if (args.kind == "trajectory") {
    if (args.inputs.size() != 1) return Fail(absl::InvalidArgumentError("plot trajectory takes one run folder"));
    const fs::path run = args.inputs[0];
    if (!fs::exists(run / "aligned.csv")) {
      // A multi-seed run (--odometry-seeds) keeps each run in seed-N/: each is plotted.
      std::vector<fs::path> seeds;
      std::error_code ec;
      for (const fs::directory_entry& entry : fs::directory_iterator(run, ec)) {
        if (entry.path().filename().string().rfind("seed-", 0) == 0 && fs::exists(entry.path() / "aligned.csv")) {
          seeds.push_back(entry.path());
        }
      }
      if (seeds.empty() || !args.out.empty()) {
        return Fail(absl::NotFoundError(absl::StrCat(
            (run / "aligned.csv").string(), " is missing: give the folder `ratslam-eval run --out` wrote",
            seeds.empty() ? "" : absl::StrCat(" (this one holds ", seeds.size(), " seed-N/ runs: name one of them)"))));
      }
      std::sort(seeds.begin(), seeds.end());
      for (const fs::path& seed : seeds) {
        if (absl::Status s = eval::RunPlotScript({"trajectory", seed.string(), (seed / "trajectory.png").string()});
            !s.ok()) {
          return Fail(s, 1);
        }
        std::printf("wrote %s\n", (seed / "trajectory.png").string().c_str());
      }
      return 0;
    }
    words = {"trajectory", run.string(), args.out.empty() ? (run / "trajectory.png").string() : args.out};
  } else if (args.kind == "sweep") {
    if (args.inputs.size() != 1) return Fail(absl::InvalidArgumentError("plot sweep takes one sweep folder"));
    const fs::path sweep = args.inputs[0];
    if (!fs::exists(sweep / "sweep.csv")) {
      return Fail(absl::NotFoundError(absl::StrCat((sweep / "sweep.csv").string(),
                                                   " is missing: give the folder `ratslam-eval sweep --out` wrote")));
    }
    words = {"sweep", (sweep / "sweep.csv").string(), args.out.empty() ? sweep.string() : args.out, "--shift",
             std::to_string(args.shift)};
    // The point where adaptive thresholds end, as the sweep's own figures mark it.
    if (fs::exists(sweep / "adaptive.json")) {
      words.insert(words.end(), {"--adaptive", (sweep / "adaptive.json").string()});
    }
  } else if (args.kind == "clusters") {
    if (args.out.empty()) return Fail(absl::InvalidArgumentError("plot clusters needs --out FILE.png"));
    words = {"clusters", args.out};
    words.insert(words.end(), args.inputs.begin(), args.inputs.end());
    if (!args.labels.empty()) {
      words.push_back("--labels");
      words.insert(words.end(), args.labels.begin(), args.labels.end());
    }
  } else {  // picture
    if (args.inputs.size() != 1 || args.out.empty()) {
      return Fail(absl::InvalidArgumentError("plot picture takes one points CSV (clusters --points) and --out"));
    }
    words = {"picture", args.inputs[0], args.out};
  }
  if (absl::Status s = eval::RunPlotScript(words); !s.ok()) return Fail(s, 1);
  return 0;
}

struct AteArgs {
  std::string gt;
  std::string est;
  std::string format;  // empty: detect
  std::string align = "se3";
  double max_dt = 0.02;
  double offset = 0;
  bool json = false;
};

absl::StatusOr<eval::Trajectory> ReadTrajectory(const std::string& path, const std::string& format) {
  eval::TrajectoryFormat f;
  if (format.empty()) {
    absl::StatusOr<eval::TrajectoryFormat> detected = eval::DetectTrajectoryFormat(path);
    if (!detected.ok()) return detected.status();
    f = *detected;
  } else {
    f = format == "kitti" ? eval::TrajectoryFormat::kKitti : eval::TrajectoryFormat::kTum;
  }
  return f == eval::TrajectoryFormat::kKitti ? eval::ReadKittiTrajectory(path) : eval::ReadTumTrajectory(path);
}

int Ate(const AteArgs& args) {
  absl::StatusOr<eval::Trajectory> gt = ReadTrajectory(args.gt, args.format);
  absl::StatusOr<eval::Trajectory> est = gt.ok() ? ReadTrajectory(args.est, args.format) : gt;
  if (!gt.ok() || !est.ok()) {
    std::fprintf(stderr, "ratslam-eval ate: %s\n", std::string((gt.ok() ? est : gt).status().message()).c_str());
    return 2;
  }
  for (const auto& [path, trajectory] : {std::pair{&args.gt, &*gt}, std::pair{&args.est, &*est}}) {
    if (trajectory->repeated_stamps > 0) {
      std::fprintf(stderr, "ratslam-eval ate: %s: %zu repeated timestamps; the later line of each was kept\n",
                   path->c_str(), trajectory->repeated_stamps);
    }
  }
  eval::AteOptions options;
  options.alignment = args.align == "none"   ? eval::Alignment::kNone
                      : args.align == "sim3" ? eval::Alignment::kSim3
                                             : eval::Alignment::kSe3;
  options.max_dt = args.max_dt;
  options.offset = args.offset;
  absl::StatusOr<eval::AteResult> ate = eval::ComputeAte(*gt, *est, options);
  if (!ate.ok()) {
    std::fprintf(stderr, "ratslam-eval ate: %s\n", std::string(ate.status().message()).c_str());
    return 1;
  }
  const bool by_time = !gt->stamps.empty() && !est->stamps.empty();
  if (args.json) {
    std::printf(
        "{\"n\": %zu, \"rmse\": %.12g, \"mean\": %.12g, \"median\": %.12g, \"std\": %.12g, \"min\": %.12g, "
        "\"max\": %.12g, \"sse\": %.12g, \"scale\": %.12g, \"align\": \"%s\", \"association\": \"%s\", "
        "\"max_dt\": %.9g, \"gt_poses\": %zu, \"est_poses\": %zu}\n",
        ate->n, ate->rmse, ate->mean, ate->median, ate->std, ate->min, ate->max, ate->sse, ate->scale,
        args.align.c_str(), by_time ? "time" : "index", args.max_dt, gt->size(), est->size());
    return 0;
  }
  std::printf("absolute trajectory error, translation (m)\n");
  std::printf("  pairs   %zu of %zu ground-truth and %zu estimated poses, by %s\n", ate->n, gt->size(), est->size(),
              by_time ? "timestamp" : "index");
  std::printf("  align   %s", args.align.c_str());
  if (options.alignment == eval::Alignment::kSim3) std::printf(" (scale %.6g)", ate->scale);
  std::printf("\n  rmse    %.6g\n  mean    %.6g\n  median  %.6g\n  std     %.6g\n  min     %.6g\n  max     %.6g\n",
              ate->rmse, ate->mean, ate->median, ate->std, ate->min, ate->max);
  return 0;
}

}  // namespace
}  // namespace ratslam

int main(int argc, char** argv) {
  CLI::App app{"ratslam-eval: run the RatSLAM engine offline and evaluate what it builds"};
  app.require_subcommand(1);

  ratslam::RunArgs run;
  CLI::App* run_cmd = app.add_subcommand("run", "run the engine over a dataset and report the map it builds");
  ratslam::AddDatasetOptions(run_cmd, run.dataset);
  ratslam::AddConfigOptions(run_cmd, run.config);
  run_cmd->add_option("--align", run.align, "ATE alignment: se3, sim3 (monocular) or none")
      ->check(CLI::IsMember({"se3", "sim3", "none"}));
  run_cmd->add_option("--out", run.out,
                      "write trajectory.tum, trajectory.kitti, frames.csv, clusters.csv and summary.json here");
  run_cmd->add_option("--every", run.every, "print every Nth pose (0: a progress bar instead)")
      ->check(CLI::NonNegativeNumber);
  ratslam::eval::AddSeedOptions(run_cmd, run.dataset);
  run_cmd->add_flag("--quiet", run.quiet, "no progress output");
  run_cmd->add_option("--db", run.db, "map into this map database (SQLite), committing every frame");
  run_cmd->add_option("--map", run.map_name, "the map of --db to create or continue")->needs("--db");
  run_cmd
      ->add_flag("--resume", run.resume,
                 "continue the agent state of ratslam-eval's last session on the map (same recording, later "
                 "frames: --first)")
      ->needs("--db");

  ratslam::ClustersArgs clusters;
  CLI::App* clusters_cmd =
      app.add_subcommand("clusters", "the clustering metrics of the landmarks a dataset makes (Table 2, Figs. 6-7)");
  ratslam::AddDatasetOptions(clusters_cmd, clusters.dataset);
  ratslam::AddConfigOptions(clusters_cmd, clusters.config);
  clusters_cmd->add_option("--out", clusters.out, "write clusters.csv here");
  clusters_cmd->add_flag("--json", clusters.json, "print one JSON object instead of the table");
  clusters_cmd->add_flag("--quiet", clusters.quiet, "no progress output");

  ratslam::RecognitionArgs recognition;
  CLI::App* recognition_cmd =
      app.add_subcommand("recognition", "how often one image of a route, or of a revisit of its places, is recognised");
  ratslam::AddDatasetOptions(recognition_cmd, recognition.dataset);
  ratslam::AddConfigOptions(recognition_cmd, recognition.config);
  recognition_cmd
      ->add_option("--revisit", recognition.revisit,
                   "the same places again, frame i at frame i's place (Nordland's other season)")
      ->check(CLI::ExistingPath);
  recognition_cmd->add_option("--tolerance", recognition.tolerance, "frames either side that count as the place")
      ->check(CLI::Range(0, 1000));
  recognition_cmd
      ->add_option("--rival-ratio", recognition.recognition.rival_ratio,
                   "ambiguous when the nearest is farther than this times another place's landmark")
      ->check(CLI::Range(0.01, 1.0));
  recognition_cmd->add_flag("--json", recognition.json, "print one JSON object instead of the table");
  recognition_cmd->add_flag("--quiet", recognition.quiet, "no progress output");

  ratslam::PlacesArgs places;
  CLI::App* places_cmd = app.add_subcommand(
      "places", "place recognition from sequences: map a route, localise a second drive, precision-recall curves");
  ratslam::AddDatasetOptions(places_cmd, places.dataset);
  ratslam::AddConfigOptions(places_cmd, places.config);
  places_cmd->add_option("--queries", places.queries, "the drive to localise (another season, another lap)")
      ->required()
      ->check(CLI::ExistingPath);
  places_cmd->add_option("--queries-first", places.queries_first, "first query frame (default 0)");
  places_cmd->add_option("--queries-step", places.queries_step, "every STEP-th query frame (default: --step)");
  places_cmd->add_option("--queries-count", places.queries_count, "at most this many query frames (default: --count)");
  places_cmd->add_option("--lengths", places.lengths, "sequence lengths to measure, comma-separated")
      ->capture_default_str();
  places_cmd
      ->add_option("--tolerance", places.tolerance,
                   "how far (ground truth; frames for Nordland) a right answer may be from the query")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  places_cmd->add_option("--out", places.out, "also write the JSON report (curves included) to this file");
  places_cmd->add_option("--answers", places.answers, "write every scored frame's answer to this CSV file");
  places_cmd->add_flag("--json", places.json, "print one JSON object instead of the table");
  places_cmd->add_flag("--quiet", places.quiet, "no progress output");
  places_cmd->add_flag("--rebuilt-places", places.rebuilt_places,
                       "localise on the places rebuilt from the map's experiences, as a map mapped before places "
                       "existed gets them");

  ratslam::SweepArgs sweep;
  CLI::App* sweep_cmd =
      app.add_subcommand("sweep", "run every (s_c, s_m) pair with s_m <= s_c over a dataset (Figs. 3-4)");
  ratslam::AddDatasetOptions(sweep_cmd, sweep.dataset);
  sweep_cmd->add_option("--config", sweep.config.path, "options file; its thresholds are replaced")
      ->check(CLI::ExistingFile);
  sweep_cmd->add_option("--sc", sweep.s_c, "creation thresholds, A:B:STEP or one value");
  sweep_cmd->add_option("--sm", sweep.s_m, "recognition thresholds, A:B:STEP or one value");
  sweep_cmd->add_option("--align", sweep.align, "ATE alignment: se3, sim3 or none")
      ->check(CLI::IsMember({"se3", "sim3", "none"}));
  sweep_cmd->add_option("--out", sweep.out, "write sweep.csv here")->required();
  sweep_cmd->add_option("--threads", sweep.threads, "worker threads (0: every core)")->check(CLI::NonNegativeNumber);
  sweep_cmd->add_flag("--adaptive", sweep.adaptive,
                      "also run the config with adaptive thresholds and mark where they end (adaptive.json)");
  ratslam::eval::AddSeedOptions(sweep_cmd, sweep.dataset);
  sweep_cmd->add_flag("--quiet", sweep.quiet, "no progress output");

  clusters_cmd->add_option("--points", clusters.points, "write every view and template to this CSV (Fig. 2)");

  ratslam::PlotArgs plot;
  CLI::App* plot_cmd = app.add_subcommand("plot", "figures from what run, sweep and clusters wrote");
  plot_cmd
      ->add_option("kind", plot.kind, "trajectory (Fig. 5), sweep (Figs. 3-4), clusters (Figs. 6-7), picture (Fig. 2)")
      ->required()
      ->check(CLI::IsMember({"trajectory", "sweep", "clusters", "picture"}));
  plot_cmd->add_option("inputs", plot.inputs, "run folder, sweep folder, clusters.csv files, or a points CSV")
      ->required();
  plot_cmd->add_option("--out", plot.out, "the PNG to write (default: beside the input)");
  plot_cmd->add_option("--labels", plot.labels, "clusters: a label per CSV");
  plot_cmd->add_option("--shift", plot.shift, "sweep: steps below the diagonal for Fig. 4")->check(CLI::PositiveNumber);

  ratslam::AteArgs ate;
  CLI::App* ate_cmd = app.add_subcommand("ate", "absolute trajectory error of an estimate against ground truth");
  ate_cmd->add_option("--gt", ate.gt, "ground-truth trajectory (TUM or KITTI format)")
      ->required()
      ->check(CLI::ExistingFile);
  ate_cmd->add_option("--est", ate.est, "estimated trajectory (same format)")->required()->check(CLI::ExistingFile);
  ate_cmd->add_option("--format", ate.format, "kitti or tum (default: from the number of columns)")
      ->check(CLI::IsMember({"kitti", "tum"}));
  ate_cmd->add_option("--align", ate.align, "se3, sim3 (monocular scale) or none")
      ->check(CLI::IsMember({"se3", "sim3", "none"}));
  ate_cmd->add_option("--max-dt", ate.max_dt, "largest timestamp difference of a TUM pair, s (evo uses 0.01)")
      ->check(CLI::PositiveNumber);
  ate_cmd->add_option("--offset", ate.offset, "seconds added to the estimate's timestamps");
  ate_cmd->add_flag("--json", ate.json, "print one JSON object instead of the table");
  CLI11_PARSE(app, argc, argv);
  // An OpenRatSLAM INI names its bag topics' root ([general] topic_root).
  run.dataset.config_path = run.config.path;
  clusters.dataset.config_path = clusters.config.path;
  recognition.dataset.config_path = recognition.config.path;
  places.dataset.config_path = places.config.path;
  sweep.dataset.config_path = sweep.config.path;
  if (run_cmd->parsed()) return ratslam::Run(run);
  if (clusters_cmd->parsed()) return ratslam::Clusters(clusters);
  if (sweep_cmd->parsed()) return ratslam::Sweep(sweep);
  if (recognition_cmd->parsed()) return ratslam::RecognitionCommand(recognition);
  if (places_cmd->parsed()) return ratslam::PlacesCommand(places);
  if (plot_cmd->parsed()) return ratslam::PlotCommand(plot);
  if (ate_cmd->parsed()) return ratslam::Ate(ate);
  return 2;
}
