#include "storage/map_store.h"

#include <cstdint>
#include <filesystem>
#include <limits>
#include <system_error>

#include "absl/strings/ascii.h"
#include "absl/strings/cord.h"
#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/field_error.h"
#include "common/status_macros.h"
#include "core/adaptive_thresholds.h"

namespace ratslam::storage {

absl::Status FinishExport(absl::Status status, const std::string& partial, const std::string& path,
                          absl::string_view map) {
  std::error_code ec;
  if (status.ok()) {
    std::filesystem::rename(partial, path, ec);
    if (ec) status = absl::InternalError(absl::StrCat("renaming ", partial, " to ", path, ": ", ec.message()));
  }
  if (!status.ok()) {
    std::filesystem::remove(partial, ec);
    return WithContext(status, absl::StrCat("exporting map '", map, "' to ", path));
  }
  return absl::OkStatus();
}

absl::StatusOr<uint32_t> StoredId(int64_t value, absl::string_view column) {
  if (value < 0 || value > int64_t{std::numeric_limits<uint32_t>::max()}) {
    return absl::DataLossError(absl::StrCat(column, " holds ", value, ", which is no id (0 to 4294967295)"));
  }
  return static_cast<uint32_t>(value);
}

absl::StatusOr<uint32_t> RebuildPlaceIndex(MapStore& store, absl::string_view name) {
  RATSLAM_ASSIGN_OR_RETURN(std::unique_ptr<Map> map, store.LoadMap(name));
  RATSLAM_ASSIGN_OR_RETURN(std::unique_ptr<MapWriter> writer, store.OpenWriter(name, *map));
  absl::StatusOr<uint32_t> rebuilt = map->RebuildPlaces();
  if (!rebuilt.ok()) {
    return absl::Status(rebuilt.status().code(), absl::StrCat("map '", name, "': ", rebuilt.status().message()));
  }
  // A checkpoint, not a commit: the map's update time says it changed.
  RATSLAM_RETURN_IF_ERROR(writer->Checkpoint(*map, {}));
  return *rebuilt;
}

std::string FormatBytes(uint64_t bytes) {
  if (bytes < 10 * 1024) return absl::StrFormat("%d B", bytes);
  if (bytes < 10 * 1024 * 1024) return absl::StrFormat("%.1f KiB", static_cast<double>(bytes) / 1024);
  return absl::StrFormat("%.1f MiB", static_cast<double>(bytes) / (1024 * 1024));
}

absl::Status SetStoredThresholds(absl::string_view map, absl::string_view options_bytes,
                                 std::optional<absl::string_view> adaptive_state, MapStats& stats) {
  RatSlamOptions options;
  if (!options.ParseFromArray(options_bytes.data(), static_cast<int>(options_bytes.size()))) {
    return absl::DataLossError(absl::StrCat("the options of map '", map, "' do not parse"));
  }
  stats.thresholds = ConfiguredThresholds(options.local_view());
  stats.adaptive_thresholds = UsesAdaptiveThresholds(options.local_view());
  if (!stats.adaptive_thresholds || !adaptive_state) return absl::OkStatus();
  v1::AdaptiveThresholdState state;
  absl::StatusOr<AdaptiveThresholds> adaptive =
      state.ParseFromArray(adaptive_state->data(), static_cast<int>(adaptive_state->size()))
          ? AdaptiveThresholds::FromProto(options.local_view(), state)
          : absl::StatusOr<AdaptiveThresholds>(absl::InvalidArgumentError("it does not parse"));
  if (!adaptive.ok()) {
    return absl::DataLossError(
        absl::StrCat("the adaptive threshold state of map '", map, "' is damaged: ", adaptive.status().message()));
  }
  stats.thresholds = adaptive->thresholds();
  stats.threshold_samples = adaptive->samples();
  return absl::OkStatus();
}

const char* SessionModeName(SessionMode mode) {
  return mode == SessionMode::kLocalization ? "localization" : "mapping";
}

absl::Status WithContext(const absl::Status& status, absl::string_view context) {
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat(context, ": ", status.message()));
}

SessionMode SessionModeFromInt(int64_t value) {
  return value == static_cast<int64_t>(SessionMode::kLocalization) ? SessionMode::kLocalization : SessionMode::kMapping;
}

absl::Status ImportNameTaken(absl::string_view name) {
  return absl::AlreadyExistsError(
      absl::StrCat("a map named '", name, "' already exists here; import it under another name or replace it"));
}

absl::Status ValidateMapName(absl::string_view name) {
  if (name.empty() || name.size() > 128) {
    return FieldError("map", absl::StrCat("map name must be 1 to 128 characters, not ", name.size()));
  }
  if (name.front() == '.' || name.front() == '-') {
    return FieldError("map", absl::StrCat("map name '", name, "' must not start with '.' or '-'"));
  }
  for (char c : name) {
    if (!absl::ascii_isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_' && c != '-') {
      return FieldError("map", absl::StrCat("map name '", absl::CHexEscape(name),
                                            "' may hold only letters, digits, '.', '_' and '-'"));
    }
  }
  return absl::OkStatus();
}

std::optional<std::string> OwnerAddress(const absl::Status& status) {
  const auto payload = status.GetPayload(kOwnerAddressPayload);
  if (!payload || payload->empty()) return std::nullopt;
  return std::string(*payload);
}

}  // namespace ratslam::storage
