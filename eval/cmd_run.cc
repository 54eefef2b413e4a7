#include "eval/eval_command.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/status_macros.h"
#include "core/adaptive_thresholds.h"
#include "core/engine.h"
#include "dataset/dataset.h"
#include "eval/offline_run.h"
#include "nlohmann/json.hpp"
#include "storage/live_map.h"
#include "storage/sqlite_map_store.h"

namespace ratslam::eval::cmd {
namespace {

struct RunArgs {
  cli::DatasetArgs dataset;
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

// run --odometry-seeds: the same frames under each seed's odometry, each run reported, then
// the mean and spread of every figure.
int RunSeeds(const RunArgs& args, const RatSlamOptions& options, dataset::Dataset& data) {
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
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> dataset = cli::OpenDatasetFromArgs(args.dataset);
  if (!dataset.ok()) return Fail(dataset.status());
  dataset::Dataset& data = **dataset;
  // Against the options the run uses: a stored map's own when it is continued.
  auto note_field_of_view = [&](const RatSlamOptions& used, const char* whose) {
    if (data.camera_fov_deg() && data.odometry().empty() &&
        std::fabs(*data.camera_fov_deg() - used.visual_odometry().camera_fov_deg()) > 2) {
      std::fprintf(stderr,
                   "ratslam-eval: note: the calibration gives a %.1f degree field of view, %s "
                   "visual_odometry.camera_fov_deg is %.1f\n",
                   *data.camera_fov_deg(), whose, used.visual_odometry().camera_fov_deg());
    }
  };

  if (!args.dataset.seeds.empty()) {
    note_field_of_view(*options, "the config's");
    return RunSeeds(args, *options, data);
  }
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
    note_field_of_view(stored->live->engine().options(), "the map's");
  } else {
    note_field_of_view(*options, "the config's");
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
  if (!run->truth_is_position) {
    std::printf("  position error  none: this dataset's truth is each frame's place along the route, not a position\n");
  } else if (summary.ate) {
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

}  // namespace

Command AddRunCommand(CLI::App& app) {
  auto args_ptr = std::make_shared<RunArgs>();
  RunArgs& args = *args_ptr;
  CLI::App* run_cmd = app.add_subcommand("run", "run the engine over a dataset and report the map it builds");
  cli::AddDatasetOptions(run_cmd, args.dataset);
  AddConfigOptions(run_cmd, args.config);
  run_cmd->add_option("--align", args.align, "ATE alignment: se3, sim3 (monocular) or none")
      ->check(CLI::IsMember({"se3", "sim3", "none"}));
  run_cmd->add_option("--out", args.out,
                      "write trajectory.tum, trajectory.kitti, frames.csv, clusters.csv and summary.json here");
  run_cmd->add_option("--every", args.every, "print every Nth pose (0: a progress bar instead)")
      ->check(CLI::NonNegativeNumber);
  cli::AddSeedOptions(run_cmd, args.dataset);
  run_cmd->add_flag("--quiet", args.quiet, "no progress output");
  run_cmd->add_option("--db", args.db, "map into this map database (SQLite), committing every frame");
  run_cmd->add_option("--map", args.map_name, "the map of --db to create or continue")->needs("--db");
  run_cmd
      ->add_flag("--resume", args.resume,
                 "continue the agent state of ratslam-eval's last session on the map (same recording, later "
                 "frames: --first)")
      ->needs("--db");
  return {run_cmd, [args_ptr] {
            // An OpenRatSLAM INI names its bag topics' root ([general] topic_root).
            args_ptr->dataset.config_path = args_ptr->config.path;
            return Run(*args_ptr);
          }};
}

}  // namespace ratslam::eval::cmd
