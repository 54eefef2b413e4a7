#include "eval/offline_run.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <utility>

#include "absl/container/flat_hash_map.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/status_macros.h"
#include "core/angles.h"
#include "core/view_preprocessor.h"
#include "nlohmann/json.hpp"

namespace ratslam::eval {
namespace {

using Clock = std::chrono::steady_clock;

class Progress {
 public:
  Progress(bool enabled, size_t total) : enabled_(enabled), total_(total), tty_(isatty(STDERR_FILENO)) {}
  void Update(size_t done, double fps) {
    if (!enabled_ || total_ == 0) return;
    const size_t percent = done * 100 / total_;
    if (percent == last_percent_ && done != total_) return;
    last_percent_ = percent;
    if (tty_) {
      const size_t filled = percent * 30 / 100;
      std::fprintf(stderr, "\r[%s%s] %3zu%% %zu/%zu frames, %.0f frames/s", std::string(filled, '#').c_str(),
                   std::string(30 - filled, ' ').c_str(), percent, done, total_, fps);
      if (done == total_) std::fprintf(stderr, "\n");
    } else if (percent % 10 == 0 || done == total_) {
      std::fprintf(stderr, "%zu%% (%zu/%zu frames, %.0f frames/s)\n", percent, done, total_, fps);
    }
    std::fflush(stderr);
  }

 private:
  bool enabled_;
  size_t total_;
  bool tty_;
  size_t last_percent_ = 1000;
};

nlohmann::json AteJson(const AteResult& a) {
  return {{"n", a.n},     {"rmse", a.rmse}, {"mean", a.mean}, {"median", a.median},
          {"std", a.std}, {"min", a.min},   {"max", a.max},   {"scale", a.scale}};
}

}  // namespace

absl::StatusOr<RunResult> RunDataset(const StepFunction& step, const Engine& engine, dataset::Dataset& dataset,
                                     const RunOptions& options) {
  RunResult run;
  run.truth_is_position = dataset.truth_is_position();
  run.frames.reserve(dataset.size());
  if (options.keep_views) run.views.reserve(dataset.size() * engine.last_view().size());
  Progress progress(options.progress, dataset.size());
  const auto start = Clock::now();
  dataset::DatasetFrame frame;
  for (size_t i = 0; i < dataset.size(); ++i) {
    RATSLAM_RETURN_IF_ERROR(dataset.Read(i, &frame));
    Frame input;
    input.timestamp = frame.timestamp;
    input.image = frame.view();
    input.odometry = frame.odometry;
    FrameRecord record;
    record.index = i;
    record.timestamp = frame.timestamp;
    record.truth = frame.truth;
    const auto step_start = Clock::now();
    if (absl::Status s = step(input, &record.result); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat(frame.name, " (frame ", i, "): ", s.message()));
    }
    run.engine_seconds += std::chrono::duration<double>(Clock::now() - step_start).count();
    if (record.result.new_experience) {
      run.experience_truth.resize(*record.result.new_experience + 1);
      run.experience_truth[*record.result.new_experience] = frame.truth;
    }
    if (options.keep_views) {
      const auto view = engine.last_view();
      run.views.insert(run.views.end(), view.begin(), view.end());
    }
    if (options.after_step) {
      if (absl::Status s = options.after_step(record); !s.ok()) {
        return absl::Status(s.code(), absl::StrCat(frame.name, " (frame ", i, "): ", s.message()));
      }
    }
    if (options.on_frame) options.on_frame(record);
    run.frames.push_back(std::move(record));
    const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    progress.Update(i + 1, (i + 1) / std::max(elapsed, 1e-9));
  }
  run.wall_seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return run;
}

absl::StatusOr<RunResult> RunDataset(Engine& engine, Map& map, Agent& agent, dataset::Dataset& dataset,
                                     const RunOptions& options) {
  absl::StatusOr<RunResult> run =
      RunDataset([&](const Frame& frame, FrameResult* result) { return engine.Step(map, agent, frame, result); },
                 engine, dataset, options);
  // The session is over: the map as kept gets the least-squares poses.
  if (run.ok()) map.SolveKeptPoses();
  return run;
}

ClusterReport ClustersOfRun(const Map& map, const RunResult& run) {
  std::vector<std::optional<uint32_t>> cluster;
  for (const FrameRecord& f : run.frames) {
    const LandmarkEvent& l = f.result.landmark;
    cluster.push_back(l.kind == LandmarkKind::kNone ? std::nullopt : std::optional<uint32_t>(l.id));
  }
  return ComputeClusters(LocalViewMatcher(map.options().local_view()), map.templates(), run.views, cluster);
}

absl::StatusOr<LocalViewRun> RunLocalView(const LocalViewOptions& options, dataset::Dataset& dataset,
                                          bool progress_on) {
  ViewPreprocessor preprocessor(options);
  const LocalViewMatcher matcher(options);
  // A map of templates alone: it keeps adaptive thresholds as the engine's maps do.
  RatSlamOptions map_options;
  *map_options.mutable_local_view() = options;
  Map map(map_options);
  LocalViewRun run;
  std::vector<uint8_t> cells(static_cast<size_t>(matcher.cell_count()));
  Progress progress(progress_on, dataset.size());
  const auto start = Clock::now();
  dataset::DatasetFrame frame;
  for (size_t i = 0; i < dataset.size(); ++i) {
    RATSLAM_RETURN_IF_ERROR(dataset.Read(i, &frame));
    if (absl::Status s = preprocessor.Process(frame.view(), cells); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat(frame.name, " (frame ", i, "): ", s.message()));
    }
    // As Engine::Step: decide under the map's thresholds, sample, then add what was made.
    const MatchRule rule = matcher.Rule(map.thresholds());
    const LandmarkEvent e =
        matcher.Decide(matcher.FindBest(map.templates(), cells, rule), rule, map.templates().size(), true);
    map.ObserveView(cells);
    if (e.kind == LandmarkKind::kCreated) map.AddTemplate(cells, 0, 0, 0);
    run.cluster.push_back(e.kind == LandmarkKind::kNone ? std::nullopt : std::optional<uint32_t>(e.id));
    run.views.insert(run.views.end(), cells.begin(), cells.end());
    const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    progress.Update(i + 1, (i + 1) / std::max(elapsed, 1e-9));
  }
  run.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  run.templates = map.templates();
  run.thresholds = map.thresholds();
  run.adaptive_thresholds = map.adaptive_thresholds() != nullptr;
  return run;
}

RunSummary Summarise(const Map& map, const RunResult& run, Alignment alignment) {
  RunSummary s;
  s.alignment = alignment;
  s.frames = run.frames.size();
  s.landmarks = map.templates().size();
  s.experiences = map.graph().size();
  s.links = map.graph().links().size();
  s.map_bytes = map.ToSnapshot().ByteSizeLong();
  s.final_thresholds = map.thresholds();
  s.adaptive_thresholds = map.adaptive_thresholds() != nullptr;
  s.threshold_samples = s.adaptive_thresholds ? map.adaptive_thresholds()->samples() : 0;
  s.template_bytes = map.template_bytes();
  s.graph_bytes = map.graph_bytes();
  s.engine_seconds = run.engine_seconds;
  s.wall_seconds = run.wall_seconds;
  std::vector<Pose2D> estimate, truth, dead_reckoned;
  Pose2D odometry_pose;  // the integrated velocities alone, from the origin
  for (size_t i = 0; i < run.frames.size(); ++i) {
    const FrameRecord& f = run.frames[i];
    if (i > 0) {
      const double dt = f.timestamp - run.frames[i - 1].timestamp;
      odometry_pose.theta = WrapToPi(odometry_pose.theta + f.result.odometry.v_rot * dt);
      odometry_pose.x += f.result.odometry.v_trans * dt * std::cos(odometry_pose.theta);
      odometry_pose.y += f.result.odometry.v_trans * dt * std::sin(odometry_pose.theta);
    }
    switch (f.result.landmark.kind) {
      case LandmarkKind::kCreated:
        ++s.frames_created;
        break;
      case LandmarkKind::kMatched:
        ++s.frames_matched;
        break;
      case LandmarkKind::kNone:
        ++s.frames_without_landmark;
        break;
    }
    s.loop_closures += f.result.loop_closure;
    if (f.truth) {
      estimate.push_back(f.result.pose);
      truth.push_back(*f.truth);
      dead_reckoned.push_back(odometry_pose);
    }
  }
  s.revisits = MeasureRevisits(run);
  if (!run.truth_is_position) return s;
  if (truth.size() >= 3) {
    absl::StatusOr<AteResult> ate = ComputePlanarAte(truth, estimate, alignment);
    if (ate.ok()) s.ate = std::move(*ate);
    absl::StatusOr<AteResult> odometry_ate = ComputePlanarAte(truth, dead_reckoned, alignment);
    if (odometry_ate.ok()) s.odometry_ate = std::move(*odometry_ate);
  }
  std::vector<Pose2D> relaxed, solved, experience_truth;
  const std::span<const Pose2D> kept = map.solved_poses();
  for (uint32_t id = 0; id < map.graph().size() && id < run.experience_truth.size(); ++id) {
    if (!run.experience_truth[id]) continue;
    const Experience& e = map.graph().experience(id);
    relaxed.push_back({e.x, e.y, e.th});
    solved.push_back(id < kept.size() ? kept[id] : relaxed.back());
    experience_truth.push_back(*run.experience_truth[id]);
  }
  if (experience_truth.size() >= 3) {
    absl::StatusOr<AteResult> ate = ComputePlanarAte(experience_truth, solved, alignment);
    if (ate.ok()) s.map_ate = std::move(*ate);
    ate = ComputePlanarAte(experience_truth, relaxed, alignment);
    if (ate.ok()) s.engine_map_ate = std::move(*ate);
  }
  return s;
}

std::optional<RevisitRecognition> MeasureRevisits(const RunResult& run) {
  using R = RevisitRecognition;
  // Where and when each landmark was made (no place when that frame had no ground truth).
  struct Made {
    std::optional<Pose2D> truth;
    double timestamp = 0;
  };
  std::vector<Made> made;
  std::vector<std::optional<Pose2D>> place_truth;  // by place id: where it was laid
  // The frames seen so far by 5 m cell, oldest first. A frame within 0.5 m and 5 degrees of
  // the last one kept in its cell is not kept: a robot standing still adds one frame, not
  // thousands that every later query of the cell would scan.
  absl::flat_hash_map<std::pair<int64_t, int64_t>, std::vector<size_t>> cells;
  auto cell_of = [](const Pose2D& p) {
    constexpr double kCell = 5;
    return std::pair{static_cast<int64_t>(std::floor(p.x / kCell)), static_cast<int64_t>(std::floor(p.y / kCell))};
  };
  auto near = [](const Pose2D& a, const Pose2D& b, double metres, double radians) {
    return std::hypot(a.x - b.x, a.y - b.y) < metres && std::abs(WrapToPi(a.theta - b.theta)) < radians;
  };
  auto revisits = [&](const FrameRecord& f) {
    const std::pair<int64_t, int64_t> centre = cell_of(*f.truth);
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        auto it = cells.find({centre.first + dx, centre.second + dy});
        if (it == cells.end()) continue;
        // Oldest first: past the first frame too recent to count, every later one is too.
        for (size_t j : it->second) {
          const FrameRecord& earlier = run.frames[j];
          if (earlier.timestamp > f.timestamp - R::kAfterS) break;
          if (near(*earlier.truth, *f.truth, R::kRadiusM, R::kHeadingRad)) return true;
        }
      }
    }
    return false;
  };
  auto finite = [](const Pose2D& p) { return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.theta); };
  R r;
  bool any_truth = false;
  for (size_t i = 0; i < run.frames.size(); ++i) {
    const FrameRecord& f = run.frames[i];
    const bool has_truth = f.truth && finite(*f.truth);
    const LandmarkEvent& landmark = f.result.landmark;
    if (landmark.kind == LandmarkKind::kCreated) {
      if (made.size() <= landmark.id) made.resize(size_t{landmark.id} + 1);
      made[landmark.id] = {has_truth ? f.truth : std::nullopt, f.timestamp};
    }
    if (f.result.new_place) {
      if (place_truth.size() <= *f.result.new_place) place_truth.resize(size_t{*f.result.new_place} + 1);
      place_truth[*f.result.new_place] = has_truth ? f.truth : std::nullopt;
    }
    if (!has_truth) {
      r.place_closures += f.result.place_closure;
      continue;
    }
    any_truth = true;
    // What the frame's sequence recognised, if confident enough to close a loop; the
    // closure itself needs more (an experience's first place), so count both.
    std::optional<double> place_metres;
    const PlaceMatch* place = f.result.revisit ? &*f.result.revisit : nullptr;
    if (place != nullptr && place->status == PlaceStatus::kLocalised && place->place < place_truth.size() &&
        place_truth[place->place]) {
      const Pose2D& laid = *place_truth[place->place];
      place_metres = std::hypot(laid.x - f.truth->x, laid.y - f.truth->y);
    }
    if (f.result.place_closure) {
      ++r.place_closures;
      r.false_place_closures += place_metres && *place_metres > R::kOtherPlaceM;
    }
    // A landmark of a map made before the run (a resumed one), or made where there was no
    // ground truth, has no known place.
    const Made* matched =
        landmark.kind == LandmarkKind::kMatched && landmark.id < made.size() ? &made[landmark.id] : nullptr;
    const bool known_place = matched != nullptr && matched->truth.has_value();
    const bool old = known_place && matched->timestamp <= f.timestamp - R::kAfterS;
    const double metres_away = known_place ? std::hypot(matched->truth->x - f.truth->x, matched->truth->y - f.truth->y)
                                           : std::numeric_limits<double>::infinity();
    if (old) {
      ++r.recognitions;
      r.false_recognitions += metres_away > R::kOtherPlaceM;
    }
    if (revisits(f)) {
      ++r.frames;
      const bool place_right = place_metres && *place_metres < R::kSamePlaceM;
      r.place_right += place_right;
      r.place_other += place_metres && !place_right;
      r.recognised += place_right ||
                      (landmark.kind == LandmarkKind::kMatched && known_place && old && metres_away < R::kSamePlaceM);
      switch (landmark.kind) {
        case LandmarkKind::kMatched:
          if (!known_place) {
            ++r.matched_unknown;
          } else if (old && metres_away < R::kSamePlaceM) {
            ++r.matched_right;
          } else {
            ++r.matched_other;
          }
          break;
        case LandmarkKind::kNone:
          ++r.in_gap;
          break;
        case LandmarkKind::kCreated:
          ++r.created;
          break;
      }
    }
    std::vector<size_t>& kept = cells[cell_of(*f.truth)];
    if (kept.empty() || !near(*run.frames[kept.back()].truth, *f.truth, 0.5, 0.0873)) kept.push_back(i);
  }
  if (!any_truth) return std::nullopt;
  return r;
}

std::string SummaryJson(const RunSummary& s, const std::string& extra_json) {
  nlohmann::json j = extra_json.empty() ? nlohmann::json::object() : nlohmann::json::parse(extra_json);
  j["frames"] = s.frames;
  j["seconds"] = s.engine_seconds;
  j["wall_seconds"] = s.wall_seconds;
  j["frames_per_second"] = s.engine_seconds > 0 ? s.frames / s.engine_seconds : 0.0;
  j["landmarks"] = s.landmarks;
  j["experiences"] = s.experiences;
  j["links"] = s.links;
  j["loop_closures"] = s.loop_closures;
  j["frames_created"] = s.frames_created;
  j["frames_matched"] = s.frames_matched;
  j["frames_without_landmark"] = s.frames_without_landmark;
  j["map_bytes"] = s.map_bytes;
  j["thresholds"] = {{"adaptive", s.adaptive_thresholds},
                     {"s_c", s.final_thresholds.create},
                     {"s_m", s.final_thresholds.recognize},
                     {"samples", s.threshold_samples}};
  j["template_bytes"] = s.template_bytes;
  j["graph_bytes"] = s.graph_bytes;
  j["ate"] = s.ate ? AteJson(*s.ate) : nlohmann::json(nullptr);
  j["map_ate"] = s.map_ate ? AteJson(*s.map_ate) : nlohmann::json(nullptr);
  j["engine_map_ate"] = s.engine_map_ate ? AteJson(*s.engine_map_ate) : nlohmann::json(nullptr);
  j["odometry_ate"] = s.odometry_ate ? AteJson(*s.odometry_ate) : nlohmann::json(nullptr);
  if (s.revisits) {
    const RevisitRecognition& r = *s.revisits;
    j["revisits"] = {{"frames", r.frames},
                     {"matched_right", r.matched_right},
                     {"matched_other", r.matched_other},
                     {"matched_unknown", r.matched_unknown},
                     {"in_gap", r.in_gap},
                     {"created", r.created},
                     {"recognitions", r.recognitions},
                     {"false_recognitions", r.false_recognitions},
                     {"place_right", r.place_right},
                     {"place_other", r.place_other},
                     {"recognised", r.recognised},
                     {"place_closures", r.place_closures},
                     {"false_place_closures", r.false_place_closures}};
  } else {
    j["revisits"] = nullptr;
  }
  return j.dump(2);
}

absl::Status WriteRun(const std::string& dir, const RunResult& run, const RunSummary& summary,
                      const std::string& extra_json) {
  namespace fs = std::filesystem;
  std::error_code error;
  fs::create_directories(dir, error);
  if (error) return absl::PermissionDeniedError(absl::StrCat("cannot create ", dir, ": ", error.message()));
  auto open = [&](const char* name, std::ofstream& out) {
    out.open(fs::path(dir) / name);
    if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write ", (fs::path(dir) / name).string()));
    return absl::OkStatus();
  };
  std::ofstream tum, kitti, csv, json;
  for (auto [name, stream] : {std::pair{"trajectory.tum", &tum}, std::pair{"trajectory.kitti", &kitti},
                              std::pair{"frames.csv", &csv}, std::pair{"summary.json", &json}}) {
    RATSLAM_RETURN_IF_ERROR(open(name, *stream));
  }
  tum << "# timestamp x y z qx qy qz qw (experience-map frame, heading about z)\n";
  csv << "frame,t,landmark,template,distance,s_c,s_m,experience,action,loop_closure,x,y,theta,v_trans,v_rot,"
         "truth_x,truth_y,truth_theta,new_place,place,place_status,place_confidence,place_closure\n";
  for (const FrameRecord& f : run.frames) {
    const Pose2D& p = f.result.pose;
    const double c = std::cos(p.theta), s = std::sin(p.theta);
    tum << absl::StrFormat("%.6f %.6f %.6f 0 0 0 %.9f %.9f\n", f.timestamp, p.x, p.y, std::sin(p.theta / 2),
                           std::cos(p.theta / 2));
    // KITTI's camera frame (x right, y down, z forward): the planar x is its z, y its -x.
    kitti << absl::StrFormat("%.9f 0 %.9f %.6f 0 1 0 0 %.9f 0 %.9f %.6f\n", c, -s, -p.y, s, c, p.x);
    const LandmarkEvent& l = f.result.landmark;
    csv << f.index << ',' << absl::StrFormat("%.6f", f.timestamp) << ',' << LandmarkKindName(l.kind) << ','
        << (l.id == kNoId ? "" : absl::StrCat(l.id)) << ','
        << (std::isfinite(l.distance) ? absl::StrFormat("%.6f", l.distance) : "") << ','
        << absl::StrFormat("%.6f,%.6f,", f.result.thresholds.create, f.result.thresholds.recognize)
        << (f.result.experience_id ? absl::StrCat(*f.result.experience_id) : "") << ','
        << ExperienceActionName(f.result.action) << ',' << (f.result.loop_closure ? 1 : 0) << ','
        << absl::StrFormat("%.6f,%.6f,%.6f,%.6f,%.6f", p.x, p.y, p.theta, f.result.odometry.v_trans,
                           f.result.odometry.v_rot);
    if (f.truth) {
      csv << absl::StrFormat(",%.6f,%.6f,%.6f", f.truth->x, f.truth->y, f.truth->theta);
    } else {
      csv << ",,,";
    }
    const std::optional<PlaceMatch>& place = f.result.place ? f.result.place : f.result.revisit;
    csv << ',' << (f.result.new_place ? absl::StrCat(*f.result.new_place) : "") << ','
        << (place && place->place != kNoId ? absl::StrCat(place->place) : "") << ','
        << (place ? PlaceStatusName(place->status) : "") << ','
        << (place ? absl::StrFormat("%.4f", place->confidence) : "") << ',' << (f.result.place_closure ? 1 : 0) << '\n';
  }
  json << SummaryJson(summary, extra_json) << "\n";

  // The online poses aligned to the ground truth, with their errors (for the figures).
  std::vector<Pose2D> estimate, truth;
  std::vector<double> stamps;
  for (const FrameRecord& f : run.frames) {
    if (!f.truth) continue;
    estimate.push_back(f.result.pose);
    truth.push_back(*f.truth);
    stamps.push_back(f.timestamp);
  }
  absl::StatusOr<AteResult> ate = ComputePlanarAte(truth, estimate, summary.alignment);
  if (ate.ok()) {
    std::ofstream aligned;
    RATSLAM_RETURN_IF_ERROR(open("aligned.csv", aligned));
    aligned << "t,x,y,truth_x,truth_y,error\n";
    const Eigen::Matrix4d& a = ate->alignment;
    for (size_t i = 0; i < estimate.size(); ++i) {
      const Eigen::Vector4d p = a * Eigen::Vector4d(estimate[i].x, estimate[i].y, 0, 1);
      aligned << absl::StrFormat("%.6f,%.6f,%.6f,%.6f,%.6f,%.6f\n", stamps[i], p.x(), p.y(), truth[i].x, truth[i].y,
                                 ate->errors[i]);
    }
    if (!aligned.flush()) return absl::DataLossError(absl::StrCat("writing into ", dir, " failed (disk full?)"));
  }
  for (std::ofstream* stream : {&tum, &kitti, &csv, &json}) {
    stream->flush();
    if (!*stream) return absl::DataLossError(absl::StrCat("writing into ", dir, " failed (disk full?)"));
  }
  return absl::OkStatus();
}

}  // namespace ratslam::eval
