#include "eval/eval_command.h"

#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "common/file_util.h"
#include "dataset/dataset.h"
#include "eval/place_recognition.h"

namespace ratslam::eval::cmd {
namespace {

struct PlacesArgs {
  cli::DatasetArgs dataset;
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
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> route = cli::OpenDatasetFromArgs(args.dataset);
  if (!route.ok()) return Fail(route.status());
  cli::DatasetArgs query_args = args.dataset;  // the route's options, its own folder and frames
  query_args.path = args.queries;
  query_args.first = args.queries_first;
  query_args.step = args.queries_step == 0 ? args.dataset.step : args.queries_step;
  query_args.count = args.queries_count == 0 ? args.dataset.count : args.queries_count;
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> queries = cli::OpenDatasetFromArgs(query_args);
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

}  // namespace

Command AddPlacesCommand(CLI::App& app) {
  auto args_ptr = std::make_shared<PlacesArgs>();
  PlacesArgs& args = *args_ptr;
  CLI::App* places_cmd = app.add_subcommand(
      "places", "place recognition from sequences: map a route, localise a second drive, precision-recall curves");
  cli::AddDatasetOptions(places_cmd, args.dataset);
  AddConfigOptions(places_cmd, args.config);
  places_cmd->add_option("--queries", args.queries, "the drive to localise (another season, another lap)")
      ->required()
      ->check(CLI::ExistingPath);
  places_cmd->add_option("--queries-first", args.queries_first, "first query frame (default 0)");
  places_cmd->add_option("--queries-step", args.queries_step, "every STEP-th query frame (default: --step)");
  places_cmd->add_option("--queries-count", args.queries_count, "at most this many query frames (default: --count)");
  places_cmd->add_option("--lengths", args.lengths, "sequence lengths to measure, comma-separated")
      ->capture_default_str();
  places_cmd
      ->add_option("--tolerance", args.tolerance,
                   "how far (ground truth; frames for Nordland) a right answer may be from the query")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  places_cmd->add_option("--out", args.out, "also write the JSON report (curves included) to this file");
  places_cmd->add_option("--answers", args.answers, "write every scored frame's answer to this CSV file");
  places_cmd->add_flag("--json", args.json, "print one JSON object instead of the table");
  places_cmd->add_flag("--quiet", args.quiet, "no progress output");
  places_cmd->add_flag("--rebuilt-places", args.rebuilt_places,
                       "localise on the places rebuilt from the map's experiences, as a map mapped before places "
                       "existed gets them");
  return {places_cmd, [args_ptr] {
            // An OpenRatSLAM INI names its bag topics' root ([general] topic_root).
            args_ptr->dataset.config_path = args_ptr->config.path;
            return PlacesCommand(*args_ptr);
          }};
}

}  // namespace ratslam::eval::cmd
