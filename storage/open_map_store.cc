// Opening whichever store a location names, and the checks of the options every store is
// opened with (in one place, so that a bad value is refused the same way by the server,
// the tools and each backend).
#include "storage/open_map_store.h"

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "common/field_error.h"
#include "common/status_macros.h"
#include "storage/postgres_map_store.h"
#include "storage/sqlite_map_store.h"

namespace ratslam::storage {

absl::Status ValidatePostgresqlOptions(const v1::PostgresqlOptions& options) {
  if (options.uri().empty()) return FieldError("store.postgresql.uri", "store.postgresql.uri is required");
  if (options.pool_size() < 1 || options.pool_size() > 1000) {
    return FieldError("store.postgresql.pool_size", "store.postgresql.pool_size must be in [1, 1000]");
  }
  if (options.connect_timeout_ms() < 100 || options.connect_timeout_ms() > 600000) {
    return FieldError("store.postgresql.connect_timeout_ms",
                      "store.postgresql.connect_timeout_ms must be in [100, 600000]");
  }
  if (options.statement_timeout_ms() > 3600000) {
    return FieldError("store.postgresql.statement_timeout_ms",
                      "store.postgresql.statement_timeout_ms must be at most 3600000 (0: none)");
  }
  if (options.writer_lease_ms() < 300 || options.writer_lease_ms() > 3600000) {
    return FieldError("store.postgresql.writer_lease_ms", "store.postgresql.writer_lease_ms must be in [300, 3600000]");
  }
  return absl::OkStatus();
}

absl::Status ValidateStoreOptions(const StoreOptions& options) {
  if (options.synchronous() == StoreOptions::SYNCHRONOUS_UNSPECIFIED) {
    return FieldError("store.synchronous", "store.synchronous must be SYNCHRONOUS_NORMAL or SYNCHRONOUS_FULL");
  }
  if (options.checkpoint_every_frames() == 0) {
    return FieldError("store.checkpoint_every_frames", "store.checkpoint_every_frames must be at least 1");
  }
  if (options.cache_size_kib() < 64 || options.cache_size_kib() > (16u << 20)) {
    return FieldError("store.cache_size_kib", "store.cache_size_kib must be in [64, 16777216]");
  }
  if (options.state_save_interval_ms() > 3600000) {
    return FieldError("store.state_save_interval_ms", "store.state_save_interval_ms must be at most 3600000 (an hour)");
  }
  if (options.busy_timeout_ms() > 600000) {
    return FieldError("store.busy_timeout_ms", "store.busy_timeout_ms must be at most 600000 (10 minutes)");
  }
  if (options.has_postgresql()) return ValidatePostgresqlOptions(options.postgresql());
  return absl::OkStatus();
}

bool IsPostgresUri(const std::string& location) {
  return absl::StartsWith(location, "postgresql://") || absl::StartsWith(location, "postgres://");
}

absl::StatusOr<std::unique_ptr<MapStore>> OpenMapStore(const std::string& location, const OpenOptions& options) {
  if (!options.store.has_postgresql() && !IsPostgresUri(location)) return OpenSqliteMapStore(location, options);
  RATSLAM_RETURN_IF_ERROR(ValidateStoreOptions(options.store));
  v1::PostgresqlOptions postgresql = options.store.postgresql();
  if (IsPostgresUri(location)) postgresql.set_uri(location);
  return OpenPostgresMapStore(postgresql, "", options.read_only);
}

std::string RedactUri(absl::string_view uri) {
  // postgresql://user:password@host/...: the password is between the first ':' after the
  // scheme and the '@'.
  const size_t scheme = uri.find("://");
  if (scheme == absl::string_view::npos) {
    // key=value form: hide password=...
    const size_t at = uri.find("password=");
    if (at == absl::string_view::npos) return std::string(uri);
    const size_t end = uri.find(' ', at);
    return absl::StrCat(uri.substr(0, at), "password=***", end == absl::string_view::npos ? "" : uri.substr(end));
  }
  const size_t at = uri.find('@', scheme + 3);
  if (at == absl::string_view::npos) return std::string(uri);
  const size_t colon = uri.find(':', scheme + 3);
  if (colon == absl::string_view::npos || colon > at) return std::string(uri);
  return absl::StrCat(uri.substr(0, colon + 1), "***", uri.substr(at));
}

}  // namespace ratslam::storage
