#include "core/options.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <map>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "common/field_error.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/io/tokenizer.h"
#include "google/protobuf/text_format.h"

namespace ratslam {
namespace {

namespace pb = ::google::protobuf;

// Collects the checks of one validation pass; the first failure wins.
class Checker {
 public:
  bool ok() const { return status_.ok(); }
  absl::Status status() const { return status_; }

  // `field` is the path from RatSlamOptions, for google.rpc.BadRequest.
  void Fail(absl::string_view field, absl::string_view message) {
    if (status_.ok()) status_ = FieldError(field, message);
  }

  // `!(lo <= v && v <= hi)` also rejects NaN.
  void Range(absl::string_view key, double value, double lo, double hi) {
    if (!(lo <= value && value <= hi)) {
      Fail(key, absl::StrCat(key, " must be in [", lo, ", ", hi, "], got ", value));
    }
  }
  void Positive(absl::string_view key, double value, double hi = 1e12) {
    if (!(value > 0 && value <= hi)) {
      Fail(key, absl::StrCat(key, " must be in (0, ", hi, "], got ", value));
    }
  }
  void IntRange(absl::string_view key, int64_t value, int64_t lo, int64_t hi) {
    if (value < lo || value > hi) {
      Fail(key, absl::StrCat(key, " must be in [", lo, ", ", hi, "], got ", value));
    }
  }
  void Odd(absl::string_view key, int64_t value) {
    if (value % 2 == 0) Fail(key, absl::StrCat(key, " must be odd, got ", value));
  }
  // A [min, max) pixel window where max = -1 means "to the image edge".
  void Window(absl::string_view prefix, absl::string_view axis, int32_t lo, int32_t hi) {
    std::string min_key = absl::StrCat(prefix, axis, "_min");
    std::string max_key = absl::StrCat(prefix, axis, "_max");
    IntRange(min_key, lo, 0, kMaxImageSide);
    if (hi != -1 && (hi <= lo || hi > kMaxImageSide)) {
      Fail(max_key, absl::StrCat(max_key, " must be -1 (the image edge) or in (", min_key, " = ", lo, ", ",
                                 kMaxImageSide, "], got ", hi));
    }
  }

  static constexpr int32_t kMaxImageSide = 1 << 16;

 private:
  absl::Status status_;
};

void CheckAdaptive(const v1::AdaptiveThresholdOptions& o, Checker& c) {
  if (!(o.create_quantile() > 0 && o.create_quantile() <= 0.5)) {
    c.Fail("local_view.vt_adaptive.create_quantile",
           absl::StrCat("local_view.vt_adaptive.create_quantile must be in (0, 0.5], got ", o.create_quantile()));
  }
  if (!(o.recognize_ratio() > 0 && o.recognize_ratio() <= 1)) {
    c.Fail("local_view.vt_adaptive.recognize_ratio",
           absl::StrCat("local_view.vt_adaptive.recognize_ratio must be in (0, 1], got ", o.recognize_ratio()));
  }
  c.IntRange("local_view.vt_adaptive.samples_per_frame", o.samples_per_frame(), 1, 64);
  c.IntRange("local_view.vt_adaptive.exclude_newest", o.exclude_newest(), 0, 1 << 20);
  c.Positive("local_view.vt_adaptive.initial_create_threshold", o.initial_create_threshold(), 1);
  c.Range("local_view.vt_adaptive.initial_recognize_threshold", o.initial_recognize_threshold(), 0, 1);
  if (c.ok() && o.initial_recognize_threshold() > o.initial_create_threshold()) {
    c.Fail("local_view.vt_adaptive.initial_recognize_threshold",
           absl::StrCat("local_view.vt_adaptive.initial_recognize_threshold (", o.initial_recognize_threshold(),
                        ") must not exceed initial_create_threshold (", o.initial_create_threshold(), ")"));
  }
  c.Range("local_view.vt_adaptive.prior_samples", o.prior_samples(), 0, 1e9);
  if (!(o.half_life_samples() == 0 || (o.half_life_samples() >= 1 && o.half_life_samples() <= 1e12))) {
    c.Fail("local_view.vt_adaptive.half_life_samples",
           absl::StrCat("local_view.vt_adaptive.half_life_samples must be 0 (never forget) or in [1, 1e12], got ",
                        o.half_life_samples()));
  }
}

void CheckLocalView(const LocalViewOptions& o, Checker& c) {
  c.Window("local_view.image_crop_", "x", o.image_crop_x_min(), o.image_crop_x_max());
  c.Window("local_view.image_crop_", "y", o.image_crop_y_min(), o.image_crop_y_max());
  c.IntRange("local_view.template_x_size", o.template_x_size(), 1, 4096);
  c.IntRange("local_view.template_y_size", o.template_y_size(), 1, 4096);
  if (c.ok() && int64_t{o.template_x_size()} * o.template_y_size() > (1 << 16)) {
    c.Fail("local_view.template_x_size",
           absl::StrCat("local_view.template_x_size * template_y_size must be at most 65536, got ",
                        int64_t{o.template_x_size()} * o.template_y_size()));
  }
  c.IntRange("local_view.vt_step_match", o.vt_step_match(), 1, 4096);
  if (o.vt_panoramic()) {
    c.IntRange("local_view.vt_shift_match", o.vt_shift_match(), 0, 4096);
  } else if (c.ok() && (o.vt_shift_match() < 0 || 2 * int64_t{o.vt_shift_match()} >= o.template_x_size())) {
    c.Fail("local_view.vt_shift_match",
           absl::StrCat("local_view.vt_shift_match must be in [0, (template_x_size - 1) / 2] = [0, ",
                        (o.template_x_size() - 1) / 2, "] so that some columns are compared at every shift, got ",
                        o.vt_shift_match()));
  }
  c.Range("local_view.vt_match_threshold", o.vt_match_threshold(), 0, 1);
  if (o.vt_threshold_mode() == LocalViewOptions::VT_THRESHOLDS_ADAPTIVE) {
    for (const auto& [set, key] : {std::pair{o.has_vt_match_threshold(), "vt_match_threshold"},
                                   std::pair{o.has_vt_create_threshold(), "vt_create_threshold"},
                                   std::pair{o.has_vt_recognize_threshold(), "vt_recognize_threshold"}}) {
      if (set) {
        c.Fail(absl::StrCat("local_view.", key),
               absl::StrCat("local_view.", key,
                            " is a fixed threshold, but vt_threshold_mode is "
                            "VT_THRESHOLDS_ADAPTIVE: remove it (an adaptive map starts at "
                            "vt_adaptive.initial_create_threshold and initial_recognize_threshold)"));
      }
    }
    CheckAdaptive(o.vt_adaptive(), c);
  } else if (o.has_vt_adaptive()) {
    c.Fail("local_view.vt_adaptive",
           "local_view.vt_adaptive is set, but vt_threshold_mode is VT_THRESHOLDS_FIXED: set "
           "vt_threshold_mode: VT_THRESHOLDS_ADAPTIVE or remove vt_adaptive");
  }
  if (o.has_vt_create_threshold() != o.has_vt_recognize_threshold()) {
    c.Fail(o.has_vt_create_threshold() ? "local_view.vt_recognize_threshold" : "local_view.vt_create_threshold",
           o.has_vt_create_threshold() ? "local_view.vt_recognize_threshold (s_m) must be set together with "
                                         "vt_create_threshold (s_c) for the two-threshold rule"
                                       : "local_view.vt_create_threshold (s_c) must be set together with "
                                         "vt_recognize_threshold (s_m) for the two-threshold rule");
  }
  if (o.has_vt_create_threshold()) {
    c.Range("local_view.vt_create_threshold", o.vt_create_threshold(), 0, 1);
    c.Range("local_view.vt_recognize_threshold", o.vt_recognize_threshold(), 0, 1);
    if (c.ok() && o.vt_recognize_threshold() > o.vt_create_threshold()) {
      c.Fail("local_view.vt_recognize_threshold",
             absl::StrCat("local_view.vt_recognize_threshold (s_m = ", o.vt_recognize_threshold(),
                          ") must not exceed vt_create_threshold (s_c = ", o.vt_create_threshold(), ")"));
    }
  }
  c.Range("local_view.vt_normalisation", o.vt_normalisation(), 0, 1);
  c.IntRange("local_view.vt_patch_normalise", o.vt_patch_normalise(), 0, 64);
  c.Range("local_view.vt_min_patch_normalisation_std", o.vt_min_patch_normalisation_std(), 0, 1);
  c.IntRange("local_view.vt_scan_threads", o.vt_scan_threads(), 1, 64);
}

void CheckPoseCells(const PoseCellOptions& o, Checker& c) {
  c.IntRange("pose_cells.pc_w_e_dim", o.pc_w_e_dim(), 1, 63);
  c.Odd("pose_cells.pc_w_e_dim", o.pc_w_e_dim());
  c.IntRange("pose_cells.pc_w_i_dim", o.pc_w_i_dim(), 1, 63);
  c.Odd("pose_cells.pc_w_i_dim", o.pc_w_i_dim());
  const int64_t kernel = std::max(o.pc_w_e_dim(), o.pc_w_i_dim());
  if (c.ok()) {
    c.IntRange("pose_cells.pc_dim_xy", o.pc_dim_xy(), kernel, 512);
    c.IntRange("pose_cells.pc_dim_th", o.pc_dim_th(), kernel, 512);
  }
  if (c.ok() && int64_t{o.pc_dim_xy()} * o.pc_dim_xy() * o.pc_dim_th() > (int64_t{1} << 24)) {
    c.Fail("pose_cells.pc_dim_xy", "pose_cells.pc_dim_xy^2 * pc_dim_th must be at most 16777216 cells");
  }
  c.Positive("pose_cells.pc_w_e_var", o.pc_w_e_var(), 1e6);
  c.Positive("pose_cells.pc_w_i_var", o.pc_w_i_var(), 1e6);
  c.Range("pose_cells.pc_global_inhib", o.pc_global_inhib(), 0, 0.5);
  c.Range("pose_cells.pc_vt_inject_energy", o.pc_vt_inject_energy(), 0, 1e6);
  c.Positive("pose_cells.vt_active_decay", o.vt_active_decay(), 1e6);
  c.Range("pose_cells.pc_vt_restore", o.pc_vt_restore(), 0, 1e6);
  c.Positive("pose_cells.pc_cell_x_size", o.pc_cell_x_size());
  c.Positive("pose_cells.exp_delta_pc_threshold", o.exp_delta_pc_threshold(), 1e6);
}

void CheckExperienceMap(const ExperienceMapOptions& o, Checker& c) {
  c.Range("experience_map.exp_correction", o.exp_correction(), 0, 1);
  c.IntRange("experience_map.exp_loops", o.exp_loops(), 0, 100000);
  c.IntRange("experience_map.exp_relax_experiences", o.exp_relax_experiences(), 0, 100000000);
  c.Range("experience_map.exp_initial_em_deg", o.exp_initial_em_deg(), -360, 360);
}

void CheckVisualOdometry(const VisualOdometryOptions& o, Checker& c) {
  c.Window("visual_odometry.vtrans_image_", "x", o.vtrans_image_x_min(), o.vtrans_image_x_max());
  c.Window("visual_odometry.vtrans_image_", "y", o.vtrans_image_y_min(), o.vtrans_image_y_max());
  c.Window("visual_odometry.vrot_image_", "x", o.vrot_image_x_min(), o.vrot_image_x_max());
  c.Window("visual_odometry.vrot_image_", "y", o.vrot_image_y_min(), o.vrot_image_y_max());
  c.Positive("visual_odometry.camera_fov_deg", o.camera_fov_deg(), 360);
  c.Positive("visual_odometry.camera_hz", o.camera_hz(), 1e6);
  c.Range("visual_odometry.vtrans_scaling", o.vtrans_scaling(), 0, 1e9);
  c.Positive("visual_odometry.vtrans_max", o.vtrans_max(), 1e6);
  c.IntRange("visual_odometry.vo_max_shift", o.vo_max_shift(), 0, 4096);
}

void CheckPlaceRecognition(const PlaceRecognitionOptions& o, Checker& c) {
  c.Range("place_recognition.place_spacing_m", o.place_spacing_m(), 0, 1e6);
  c.IntRange("place_recognition.patch_size", o.patch_size(), 0, 4096);
  c.IntRange("place_recognition.sequence_length", o.sequence_length(), 1, 100);
  c.IntRange("place_recognition.contrast_radius", o.contrast_radius(), 0, 10000);
  c.Range("place_recognition.global_weight", o.global_weight(), 0, 100);
  c.IntRange("place_recognition.neighbourhood", o.neighbourhood(), 0, 1000000);
  c.Range("place_recognition.localised_confidence", o.localised_confidence(), 0, 1);
  // One image is never enough to be sure of (docs/localisation.md).
  c.IntRange("place_recognition.localised_frames", o.localised_frames(), 2, 100);
  c.Range("place_recognition.loop_closure_confidence", o.loop_closure_confidence(), 0, 1);
  c.Range("place_recognition.loop_min_travel_m", o.loop_min_travel_m(), 0, 1e6);
  c.IntRange("place_recognition.loop_closure_frames", o.loop_closure_frames(), 1, 1000);
  c.Range("place_recognition.loop_closure_max_drift", o.loop_closure_max_drift(), 0, 100);
}

// Records parse errors with their position so a person can find the key.
// Edits (insert, delete, replace) from `a` to `b`.
size_t EditDistance(absl::string_view a, absl::string_view b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = up;
    }
  }
  return row[b.size()];
}

// "; did you mean \"NAME\"?" for the field of `types` nearest `key` (a typo's distance),
// or "".
std::string NearestField(const std::vector<const pb::Descriptor*>& types, absl::string_view key) {
  std::string best;
  size_t best_distance = std::max<size_t>(2, key.size() / 4) + 1;
  for (const pb::Descriptor* type : types) {
    for (int i = 0; i < type->field_count(); ++i) {
      const size_t d = EditDistance(key, type->field(i)->name());
      if (d < best_distance) {
        best_distance = d;
        best = type->field(i)->name();
      }
    }
  }
  return best.empty() ? "" : absl::StrCat("; did you mean \"", best, "\"?");
}

class CollectingErrors : public pb::io::ErrorCollector {
 public:
  explicit CollectingErrors(absl::string_view source) : source_(source) {}
  void AddError(int line, pb::io::ColumnNumber column, const std::string& message) override {
    if (first_.empty()) first_ = absl::StrCat(source_, ":", line + 1, ":", column + 1, ": ", message, Hint(message));
  }
  void AddWarning(int line, pb::io::ColumnNumber column, const std::string& message) override {
    AddError(line, column, message);  // strict: warnings (e.g. deprecated fields) are errors
  }
  const std::string& first() const { return first_; }

 private:
  // For the parser's `Message type "T" has no field named "K".`, the field of T nearest K.
  static std::string Hint(absl::string_view message) {
    static constexpr absl::string_view kType = "Message type \"", kField = "\" has no field named \"";
    const size_t type_at = message.find(kType), field_at = message.find(kField);
    if (type_at == absl::string_view::npos || field_at == absl::string_view::npos || field_at < type_at) return "";
    const absl::string_view type = message.substr(type_at + kType.size(), field_at - type_at - kType.size());
    absl::string_view key = message.substr(field_at + kField.size());
    key = key.substr(0, key.find('"'));
    const pb::Descriptor* descriptor = pb::DescriptorPool::generated_pool()->FindMessageTypeByName(std::string(type));
    return descriptor == nullptr ? "" : NearestField({descriptor}, key);
  }

  std::string source_;
  std::string first_;
};

// Where in its file a field was given: 1-based line, or 0 when the file does not set it.
using FieldLine = std::function<int(absl::string_view field)>;

// `options` validated; an error names `source`, and the line of the field at fault when
// `line_of` knows it, or says the file does not set it (`unset`: why it has a value then).
absl::StatusOr<RatSlamOptions> Validated(RatSlamOptions options, absl::string_view source,
                                         const FieldLine& line_of = nullptr, absl::string_view unset = "") {
  absl::Status s = ValidateOptions(options);
  if (s.ok()) return options;
  const std::vector<std::string> fields = ViolatedFields(s);
  if (line_of && !fields.empty()) {
    if (const int line = line_of(fields.front()); line > 0) {
      return absl::InvalidArgumentError(absl::StrCat(source, ":", line, ": ", s.message()));
    }
    if (!unset.empty()) {
      return absl::InvalidArgumentError(
          absl::StrCat(source, ": ", s.message(), " (", fields.front(), " is not set in this file: ", unset, ")"));
    }
  }
  return absl::InvalidArgumentError(absl::StrCat(source, ": ", s.message()));
}

// The line a field path (`local_view.vt_match_threshold`) was given on, from what the
// text parser recorded.
int LineInTree(const pb::Message& message, const pb::TextFormat::ParseInfoTree& tree, absl::string_view path) {
  const pb::Message* at = &message;
  const pb::TextFormat::ParseInfoTree* node = &tree;
  const std::vector<absl::string_view> parts = absl::StrSplit(path, '.');
  for (size_t i = 0; i < parts.size(); ++i) {
    const pb::FieldDescriptor* field = at->GetDescriptor()->FindFieldByName(std::string(parts[i]));
    if (field == nullptr || field->is_repeated()) return 0;
    if (i + 1 == parts.size()) {
      const pb::TextFormat::ParseLocation location = node->GetLocation(field, -1);
      return location.line >= 0 ? location.line + 1 : 0;
    }
    if (field->cpp_type() != pb::FieldDescriptor::CPPTYPE_MESSAGE) return 0;
    node = node->GetTreeForNested(field, -1);
    if (node == nullptr) return 0;
    at = &at->GetReflection()->GetMessage(*at, field);
  }
  return 0;
}

// Sets `field` of `message` from an INI value, by the field's type.
absl::Status SetFromIni(pb::Message& message, const pb::FieldDescriptor& field, absl::string_view value) {
  const pb::Reflection& reflection = *message.GetReflection();
  std::string text(value);
  errno = 0;
  char* end = nullptr;
  switch (field.cpp_type()) {
    case pb::FieldDescriptor::CPPTYPE_INT32: {
      long parsed = std::strtol(text.c_str(), &end, 10);
      if (text.empty() || *end != '\0' || errno == ERANGE || parsed < INT32_MIN || parsed > INT32_MAX) {
        return absl::InvalidArgumentError(absl::StrCat("expects an integer, got \"", value, "\""));
      }
      reflection.SetInt32(&message, &field, static_cast<int32_t>(parsed));
      return absl::OkStatus();
    }
    case pb::FieldDescriptor::CPPTYPE_DOUBLE: {
      double parsed = std::strtod(text.c_str(), &end);
      if (text.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(parsed)) {
        return absl::InvalidArgumentError(absl::StrCat("expects a number, got \"", value, "\""));
      }
      reflection.SetDouble(&message, &field, parsed);
      return absl::OkStatus();
    }
    case pb::FieldDescriptor::CPPTYPE_BOOL: {
      std::string lower = absl::AsciiStrToLower(text);
      if (lower == "1" || lower == "true") {
        reflection.SetBool(&message, &field, true);
      } else if (lower == "0" || lower == "false") {
        reflection.SetBool(&message, &field, false);
      } else {
        return absl::InvalidArgumentError(absl::StrCat("expects 0 or 1, got \"", value, "\""));
      }
      return absl::OkStatus();
    }
    default:
      return absl::InternalError(absl::StrCat("no INI conversion for ", field.full_name()));
  }
}

}  // namespace

namespace {

// Which rule a local view message asks for, if it says anything about thresholds.
enum class ThresholdKind { kUnsaid, kFixed, kOne, kTwo, kAdaptive };

ThresholdKind KindOf(const LocalViewOptions& o) {
  if (UsesAdaptiveThresholds(o) || o.has_vt_adaptive()) return ThresholdKind::kAdaptive;
  if (o.has_vt_create_threshold() || o.has_vt_recognize_threshold()) return ThresholdKind::kTwo;
  if (o.has_vt_match_threshold()) return ThresholdKind::kOne;
  return o.has_vt_threshold_mode() ? ThresholdKind::kFixed : ThresholdKind::kUnsaid;
}

}  // namespace

void ClearThresholdRule(LocalViewOptions& options) {
  options.clear_vt_threshold_mode();
  options.clear_vt_adaptive();
  options.clear_vt_match_threshold();
  options.clear_vt_create_threshold();
  options.clear_vt_recognize_threshold();
}

RatSlamOptions MergeOptions(const RatSlamOptions& defaults, const RatSlamOptions& request) {
  RatSlamOptions merged = defaults;
  const ThresholdKind asked = KindOf(request.local_view());
  const ThresholdKind given = KindOf(defaults.local_view());
  const bool same_kind = asked == given || (asked == ThresholdKind::kFixed && given != ThresholdKind::kAdaptive);
  if (asked != ThresholdKind::kUnsaid && !same_kind) ClearThresholdRule(*merged.mutable_local_view());
  merged.MergeFrom(request);
  return merged;
}

absl::Status ValidateOptions(const RatSlamOptions& options) {
  Checker c;
  CheckLocalView(options.local_view(), c);
  CheckPoseCells(options.pose_cells(), c);
  CheckExperienceMap(options.experience_map(), c);
  CheckVisualOdometry(options.visual_odometry(), c);
  CheckPlaceRecognition(options.place_recognition(), c);
  return c.status();
}

absl::Status ParseTextStrict(absl::string_view text, absl::string_view source_name, pb::Message* message,
                             pb::TextFormat::ParseInfoTree* locations) {
  CollectingErrors errors(source_name);
  pb::TextFormat::Parser parser;
  parser.RecordErrorsTo(&errors);
  if (locations != nullptr) parser.WriteLocationsTo(locations);
  if (!parser.ParseFromString(std::string(text), message)) {
    return absl::InvalidArgumentError(errors.first().empty()
                                          ? absl::StrCat(source_name, ": not a ", message->GetTypeName(), " text")
                                          : errors.first());
  }
  return absl::OkStatus();
}

absl::StatusOr<RatSlamOptions> ParseOptionsText(absl::string_view text, absl::string_view source_name) {
  RatSlamOptions options;
  pb::TextFormat::ParseInfoTree locations;
  RATSLAM_RETURN_IF_ERROR(ParseTextStrict(text, source_name, &options, &locations));
  const RatSlamOptions parsed = options;
  return Validated(std::move(options), source_name,
                   [&](absl::string_view field) { return LineInTree(parsed, locations, field); });
}

absl::StatusOr<RatSlamOptions> ParseOpenRatSlamIni(absl::string_view text, absl::string_view source_name) {
  RatSlamOptions options;
  // OpenRatSLAM's code defaults where they differ from ours (see the header).
  options.mutable_local_view()->set_template_x_size(1);
  options.mutable_local_view()->set_template_y_size(1);
  options.mutable_local_view()->set_vt_shift_match(25);
  options.mutable_local_view()->set_vt_step_match(5);

  // The sub-messages an INI section's keys may belong to.
  std::vector<pb::Message*> ratslam_targets = {options.mutable_local_view(), options.mutable_pose_cells(),
                                               options.mutable_experience_map()};
  std::vector<pb::Message*> vo_targets = {options.mutable_visual_odometry()};
  const std::vector<pb::Message*>* targets = nullptr;
  bool ignored_section = false;
  std::vector<std::string> seen;
  std::map<std::string, int, std::less<>> lines;  // "local_view.vt_match_threshold" -> its line

  int line_number = 0;
  for (absl::string_view raw : absl::StrSplit(text, '\n')) {
    ++line_number;
    auto where = [&] { return absl::StrCat(source_name, ":", line_number, ": "); };
    absl::string_view line = absl::StripAsciiWhitespace(raw);
    if (line.empty() || line[0] == '#' || line[0] == ';') continue;
    if (line.front() == '[') {
      if (line.back() != ']') {
        return absl::InvalidArgumentError(absl::StrCat(where(), "malformed section header \"", line, "\""));
      }
      std::string section(absl::StripAsciiWhitespace(line.substr(1, line.size() - 2)));
      ignored_section = section == "general" || section == "draw";
      if (section == "ratslam") {
        targets = &ratslam_targets;
      } else if (section == "visual_odometry") {
        targets = &vo_targets;
      } else if (ignored_section) {
        targets = nullptr;
      } else {
        return absl::InvalidArgumentError(absl::StrCat(
            where(), "unknown section [", section, "]; expected [ratslam], [visual_odometry], [general] or [draw]"));
      }
      continue;
    }
    size_t eq = line.find('=');
    if (eq == absl::string_view::npos) {
      return absl::InvalidArgumentError(absl::StrCat(where(), "expected key = value, got \"", line, "\""));
    }
    std::string key(absl::StripAsciiWhitespace(line.substr(0, eq)));
    absl::string_view value = absl::StripAsciiWhitespace(line.substr(eq + 1));
    if (ignored_section) continue;
    if (targets == nullptr) {
      return absl::InvalidArgumentError(absl::StrCat(where(), "key \"", key, "\" is outside any section"));
    }
    pb::Message* target = nullptr;
    const pb::FieldDescriptor* field = nullptr;
    for (pb::Message* candidate : *targets) {
      field = candidate->GetDescriptor()->FindFieldByName(key);
      if (field != nullptr) {
        target = candidate;
        break;
      }
    }
    if (field == nullptr) {
      std::vector<const pb::Descriptor*> types;
      for (const pb::Message* candidate : *targets) types.push_back(candidate->GetDescriptor());
      return absl::InvalidArgumentError(absl::StrCat(where(), "unknown key \"", key, "\"", NearestField(types, key)));
    }
    std::string qualified = absl::StrCat(target->GetDescriptor()->name(), ".", key);
    if (std::find(seen.begin(), seen.end(), qualified) != seen.end()) {
      return absl::InvalidArgumentError(absl::StrCat(where(), "key \"", key, "\" is given twice"));
    }
    seen.push_back(qualified);
    if (absl::Status s = SetFromIni(*target, *field, value); !s.ok()) {
      return absl::InvalidArgumentError(absl::StrCat(where(), key, " ", s.message()));
    }
    // The path from RatSlamOptions, as the checks name fields.
    const pb::FieldDescriptor* section = nullptr;
    for (int i = 0; i < options.GetDescriptor()->field_count(); ++i) {
      const pb::FieldDescriptor* f = options.GetDescriptor()->field(i);
      if (f->message_type() == target->GetDescriptor()) section = f;
    }
    if (section != nullptr) lines[absl::StrCat(section->name(), ".", key)] = line_number;
  }
  return Validated(
      std::move(options), source_name,
      [&lines](absl::string_view field) {
        auto it = lines.find(field);
        return it == lines.end() ? 0 : it->second;
      },
      "an OpenRatSLAM INI file takes OpenRatSLAM's defaults for the keys it omits (template_x_size and "
      "template_y_size 1, vt_shift_match 25, vt_step_match 5); set the key in [ratslam]");
}

namespace {

// An OpenRatSLAM INI's first meaningful line is a `[section]` header.
bool IsIni(absl::string_view text) {
  for (absl::string_view raw : absl::StrSplit(text, '\n')) {
    absl::string_view line = absl::StripAsciiWhitespace(raw);
    if (line.empty() || line[0] == '#' || line[0] == ';') continue;
    return line[0] == '[';
  }
  return false;
}

}  // namespace

absl::StatusOr<RatSlamOptions> LoadOptionsFile(const std::string& path) {
  RATSLAM_ASSIGN_OR_RETURN(const std::string text, ReadFileToString(path));
  return IsIni(text) ? ParseOpenRatSlamIni(text, path) : ParseOptionsText(text, path);
}

absl::StatusOr<std::optional<std::string>> ReadOpenRatSlamTopicRoot(const std::string& path) {
  RATSLAM_ASSIGN_OR_RETURN(const std::string text, ReadFileToString(path));
  if (!IsIni(text)) return std::nullopt;
  bool in_general = false;
  for (absl::string_view raw : absl::StrSplit(text, '\n')) {
    absl::string_view line = absl::StripAsciiWhitespace(raw);
    if (line.empty() || line[0] == '#' || line[0] == ';') continue;
    if (line[0] == '[') {
      in_general = absl::StripAsciiWhitespace(line.substr(1, line.size() - (line.back() == ']' ? 2 : 1))) == "general";
      continue;
    }
    const size_t eq = line.find('=');
    if (in_general && eq != absl::string_view::npos && absl::StripAsciiWhitespace(line.substr(0, eq)) == "topic_root") {
      return std::string(absl::StripAsciiWhitespace(line.substr(eq + 1)));
    }
  }
  return std::nullopt;
}

}  // namespace ratslam
