// The PostgreSQL store's entry point in a build without it (RATSLAM_WITH_POSTGRESQL=OFF):
// options are checked as in any build, and opening says how to get the store.
#include "common/status_macros.h"
#include "storage/postgres_map_store.h"

namespace ratslam::storage {

bool HavePostgresMapStore() { return false; }

absl::StatusOr<std::unique_ptr<MapStore>> OpenPostgresMapStore(const v1::PostgresqlOptions& options,
                                                               const std::string& /*name*/, bool /*read_only*/) {
  RATSLAM_RETURN_IF_ERROR(ValidatePostgresqlOptions(options));
  return absl::UnimplementedError(
      "this build has no PostgreSQL map store: configure with -DRATSLAM_WITH_POSTGRESQL=ON, with libpq-dev "
      "installed (scripts/debian-packages.txt)");
}

}  // namespace ratslam::storage
