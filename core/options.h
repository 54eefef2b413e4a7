// Loading and validating RatSlamOptions (proto/ratslam/v1/options.proto).
//
// One rule, ValidateOptions, checked wherever options come in from outside the process or
// are about to be trusted: the loaders below (config files), the server's config and its
// CreateMap, the store when it creates a map and when it checks or loads one
// (Map::FromSnapshot), ratslam-eval's threshold overrides and sweeps, and Engine::Create,
// which never runs on options it has not checked. Errors name the offending key as
// `section.key` (for example `local_view.vt_shift_match`).
#ifndef RATSLAM_CORE_OPTIONS_H_
#define RATSLAM_CORE_OPTIONS_H_

#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "google/protobuf/text_format.h"
#include "ratslam/v1/options.pb.h"

namespace ratslam {

using ::ratslam::v1::ExperienceMapOptions;
using ::ratslam::v1::LocalViewOptions;
using ::ratslam::v1::PlaceRecognitionOptions;
using ::ratslam::v1::PoseCellOptions;
using ::ratslam::v1::RatSlamOptions;
using ::ratslam::v1::VisualOdometryOptions;

// InvalidArgument naming the first key whose value is out of range or inconsistent with
// another key; OK otherwise.
absl::Status ValidateOptions(const RatSlamOptions& options);

// Parses protobuf text format into `message` strictly: unknown keys, keys given twice and
// malformed values fail (InvalidArgument) with the line and column in `source_name`.
// `locations`, when given, gets where each field was set (for errors found later).
absl::Status ParseTextStrict(absl::string_view text, absl::string_view source_name, google::protobuf::Message* message,
                             google::protobuf::TextFormat::ParseInfoTree* locations = nullptr);

// Parses protobuf text format strictly: unknown keys, keys given twice and malformed
// values fail with the line and column in `source_name`. The result is validated.
absl::StatusOr<RatSlamOptions> ParseOptionsText(absl::string_view text, absl::string_view source_name = "<text>");

// Parses an OpenRatSLAM INI config (`[ratslam]`, `[visual_odometry]`; `[general]` and
// `[draw]` hold ROS and GUI settings and are ignored). Keys the file omits take
// OpenRatSLAM's code defaults, which differ from ours for template_x_size,
// template_y_size (1), vt_shift_match (25) and vt_step_match (5), so that its files mean
// what they meant there. Unknown keys fail with their line. The result is validated.
absl::StatusOr<RatSlamOptions> ParseOpenRatSlamIni(absl::string_view text, absl::string_view source_name = "<ini>");

// Reads a config file: OpenRatSLAM INI when its first meaningful line is a `[section]`
// header, protobuf text format otherwise. NotFound when it cannot be read.
absl::StatusOr<RatSlamOptions> LoadOptionsFile(const std::string& path);

// The `[general]` topic_root of the OpenRatSLAM INI at `path`, which names its ROS topics
// (a bag's, dataset/rosbag_dataset.h); nullopt when the file is protobuf text or sets none.
absl::StatusOr<std::optional<std::string>> ReadOpenRatSlamTopicRoot(const std::string& path);

// True when the thresholds are calibrated from the stream (VT_THRESHOLDS_ADAPTIVE).
inline bool UsesAdaptiveThresholds(const LocalViewOptions& options) {
  return options.vt_threshold_mode() == LocalViewOptions::VT_THRESHOLDS_ADAPTIVE;
}

// True when the two-threshold rule (eq. 5) is configured: fixed s_c and s_m, or adaptive.
inline bool UsesTwoThresholds(const LocalViewOptions& options) {
  return options.has_vt_create_threshold() || options.has_vt_recognize_threshold() || UsesAdaptiveThresholds(options);
}

// Clears every threshold setting of `options`: the mode, vt_adaptive and the fixed
// thresholds (before setting another rule).
void ClearThresholdRule(LocalViewOptions& options);

// `request` merged over `defaults` (CreateMap over a server's default options) field by
// field, but for the threshold rule: when `request` asks for another rule than `defaults`
// (one threshold, two, or adaptive), none of the defaults' threshold settings is kept, so
// that a request for adaptive thresholds is not refused for the defaults' fixed ones, nor a
// single threshold overridden by the defaults' two. Within one rule, fields merge.
RatSlamOptions MergeOptions(const RatSlamOptions& defaults, const RatSlamOptions& request);

}  // namespace ratslam

#endif  // RATSLAM_CORE_OPTIONS_H_
