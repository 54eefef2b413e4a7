#include "storage/map_store.h"

#include "absl/strings/ascii.h"
#include "absl/strings/cord.h"
#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/field_error.h"

namespace ratslam::storage {

std::string FormatBytes(uint64_t bytes) {
  if (bytes < 10 * 1024) return absl::StrFormat("%d B", bytes);
  if (bytes < 10 * 1024 * 1024) return absl::StrFormat("%.1f KiB", static_cast<double>(bytes) / 1024);
  return absl::StrFormat("%.1f MiB", static_cast<double>(bytes) / (1024 * 1024));
}

const char* SessionModeName(SessionMode mode) {
  return mode == SessionMode::kLocalization ? "localization" : "mapping";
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
