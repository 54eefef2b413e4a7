// The PostgreSQL store's export and import, through the SQLite file format, so that a map
// moves between the two stores.
#include "storage/postgres_map_store_internal.h"

#include <filesystem>
#include <system_error>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "storage/schema.h"
#include "storage/sql_map_rows.h"
#include "storage/sqlite.h"
#include "storage/sqlite_map_store.h"

namespace ratslam::storage::postgres_internal {
namespace {

namespace fs = std::filesystem;

}  // namespace

// ---------------------------------------------------------------------------------------
// Export and import, in the SQLite file format

absl::Status PostgresMapStore::ExportMap(absl::string_view map, const std::string& path) {
  std::error_code ec;
  if (fs::exists(path, ec)) {
    return absl::AlreadyExistsError(absl::StrCat(path, " already exists; export never overwrites a file"));
  }
  // Built under a temporary name and renamed when complete: the file appears whole or not
  // at all, as the SQLite store's export does.
  const std::string partial = absl::StrCat(path, ".partial");
  fs::remove(partial, ec);
  absl::Status status = [&]() -> absl::Status {
    RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
    RATSLAM_ASSIGN_OR_RETURN(pg::Transaction read,
                             pg::Transaction::Begin(*conn, "BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY"));
    RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(*conn, map));
    RATSLAM_ASSIGN_OR_RETURN(Database out, Database::Open(partial, {.read_only = false, .create = true}));
    RATSLAM_RETURN_IF_ERROR(out.Exec("PRAGMA foreign_keys = ON"));
    RATSLAM_RETURN_IF_ERROR(PrepareSchema(out, false));
    RATSLAM_ASSIGN_OR_RETURN(Transaction write, Transaction::Begin(out));
    RATSLAM_ASSIGN_OR_RETURN(const int64_t out_id, sql::CopyMapRow(*conn, map_id, out, map));
    RATSLAM_RETURN_IF_ERROR(sql::CopyMapRows(*conn, map_id, out, out_id));
    RATSLAM_RETURN_IF_ERROR(write.Commit());
    return read.Commit();
  }();
  return FinishExport(status, partial, path, map);
}

absl::StatusOr<MapInfo> PostgresMapStore::ImportMap(const std::string& path, const ImportOptions& options) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  // The file is untrusted: the SQLite store's import checks it (schema, integrity, every
  // invariant, the caller's caps), with its deadline and cancellation, into a scratch
  // database beside it; its rows then copy into PostgreSQL as they are.
  const std::string checked = absl::StrCat(path, ".checked");
  std::error_code ec;
  fs::remove(checked, ec);
  struct Remove {
    const std::string& path;
    ~Remove() {
      std::error_code ignored;
      fs::remove(path, ignored);
      fs::remove(path + "-wal", ignored);
      fs::remove(path + "-shm", ignored);
    }
  } remove{checked};
  std::string name;
  {
    RATSLAM_ASSIGN_OR_RETURN(std::unique_ptr<MapStore> scratch, OpenSqliteMapStore(checked, {}));
    ImportOptions scratch_options = options;
    scratch_options.replace = false;
    RATSLAM_ASSIGN_OR_RETURN(MapInfo info, scratch->ImportMap(path, scratch_options));
    name = info.name;
  }
  RATSLAM_ASSIGN_OR_RETURN(Database in, Database::Open(checked, {.read_only = true, .create = false}));
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(pg::Transaction txn, pg::Transaction::Begin(*conn));
  Params p;
  p.Text(name);
  RATSLAM_ASSIGN_OR_RETURN(Result existing, conn->Query("SELECT id, writer IS NOT NULL AND writer_expires_at > now() "
                                                        "FROM maps WHERE name = $1 FOR UPDATE",
                                                        p));
  if (existing.rows() == 1) {
    if (!options.replace) return ImportNameTaken(name);
    if (existing.Int(0, 1) != 0) {
      return absl::FailedPreconditionError(
          absl::StrCat("map '", name, "' is open for mapping; close its sessions before replacing it"));
    }
    RATSLAM_RETURN_IF_ERROR(DeleteRows(*conn, existing.Int(0, 0)));
  }
  RATSLAM_ASSIGN_OR_RETURN(const int64_t in_id, in.SelectInt("SELECT id FROM maps"));  // the one map
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, sql::CopyMapRow(in, in_id, *conn, name));
  RATSLAM_RETURN_IF_ERROR(sql::CopyMapRows(in, in_id, *conn, map_id));
  p.Clear();
  p.Int(map_id);
  RATSLAM_ASSIGN_OR_RETURN(Result inserted,
                           conn->Query(absl::StrCat("SELECT ", kMapInfoColumns, " FROM maps m WHERE m.id = $1"), p));
  RATSLAM_ASSIGN_OR_RETURN(MapInfo info, ReadMapInfo(inserted, 0));
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return info;
}

}  // namespace ratslam::storage::postgres_internal
