// The PostgreSQL store's export and import, through the SQLite file format, so that a map
// moves between the two stores.
#include "storage/postgres_map_store_internal.h"

#include <filesystem>
#include <system_error>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "storage/schema.h"
#include "storage/sqlite.h"
#include "storage/sqlite_map_store.h"

namespace ratslam::storage::postgres_internal {
namespace {

namespace fs = std::filesystem;

// The columns a map's rows hold besides map_id, in both stores, in an order that keeps
// every foreign key satisfied as they are copied.
enum class ColumnType { kInt, kDouble, kText, kBytes };
struct Column {
  const char* name;
  ColumnType type;
};
struct Table {
  const char* name;
  std::vector<Column> columns;
};
const std::vector<Table>& MapTables() {
  using T = ColumnType;
  static const auto* tables = new std::vector<Table>{
      {"sessions",
       {{"id", T::kInt},
        {"client_name", T::kText},
        {"mode", T::kInt},
        {"started_at", T::kText},
        {"ended_at", T::kText},
        {"closed_cleanly", T::kInt},
        {"frames", T::kInt},
        {"resumed_from", T::kInt},
        {"write_access", T::kInt}}},
      {"agent_states", {{"session_id", T::kInt}, {"saved_at", T::kText}, {"state", T::kBytes}}},
      {"templates",
       {{"id", T::kInt},
        {"width", T::kInt},
        {"height", T::kInt},
        {"mean", T::kDouble},
        {"cells", T::kBytes},
        {"pc_x", T::kDouble},
        {"pc_y", T::kDouble},
        {"pc_th", T::kDouble},
        {"session_id", T::kInt},
        {"frame", T::kInt}}},
      {"experiences",
       {{"id", T::kInt},
        {"x", T::kDouble},
        {"y", T::kDouble},
        {"th", T::kDouble},
        {"template_id", T::kInt},
        {"pc_x", T::kDouble},
        {"pc_y", T::kDouble},
        {"pc_th", T::kDouble},
        {"session_id", T::kInt},
        {"frame", T::kInt},
        {"solved_x", T::kDouble},
        {"solved_y", T::kDouble},
        {"solved_th", T::kDouble}}},
      {"links",
       {{"id", T::kInt},
        {"from_id", T::kInt},
        {"to_id", T::kInt},
        {"d", T::kDouble},
        {"heading", T::kDouble},
        {"facing", T::kDouble},
        {"dt", T::kDouble},
        {"kind", T::kInt}}},
      {"places",
       {{"id", T::kInt},
        {"cells", T::kBytes},
        {"experience_id", T::kInt},
        {"run", T::kInt},
        {"distance", T::kDouble},
        {"session_id", T::kInt},
        {"frame", T::kInt}}},
  };
  return *tables;
}

std::string ColumnList(const Table& table) {
  std::string out;
  for (const Column& c : table.columns) absl::StrAppend(&out, out.empty() ? "" : ", ", c.name);
  return out;
}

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
    Params p;
    p.Int(map_id);
    RATSLAM_ASSIGN_OR_RETURN(
        Result m,
        conn->Query("SELECT name, created_at, updated_at, options, adaptive_thresholds FROM maps WHERE id = $1", p));
    RATSLAM_ASSIGN_OR_RETURN(
        Statement insert_map,
        out.Prepare("INSERT INTO maps (name, created_at, updated_at, options, adaptive_thresholds) "
                    "VALUES (?1, ?2, ?3, ?4, ?5)"));
    insert_map.Bind(1, m.Bytes(0, 0)).Bind(2, m.Bytes(0, 1)).Bind(3, m.Bytes(0, 2)).BindBlob(4, m.Bytes(0, 3));
    if (m.IsNull(0, 4)) {
      insert_map.BindNull(5);
    } else {
      insert_map.BindBlob(5, m.Bytes(0, 4));
    }
    RATSLAM_RETURN_IF_ERROR(insert_map.Run());
    const int64_t out_id = out.last_insert_rowid();
    for (const Table& table : MapTables()) {
      const std::string columns = ColumnList(table);
      RATSLAM_ASSIGN_OR_RETURN(
          Result rows,
          conn->Query(absl::StrCat("SELECT ", columns, " FROM ", table.name, " WHERE map_id = $1 ORDER BY 1"), p));
      std::string placeholders = "?1";
      for (size_t c = 0; c < table.columns.size(); ++c) absl::StrAppend(&placeholders, ", ?", c + 2);
      RATSLAM_ASSIGN_OR_RETURN(Statement insert, out.Prepare(absl::StrCat("INSERT INTO ", table.name, " (map_id, ",
                                                                          columns, ") VALUES (", placeholders, ")")));
      for (int row = 0; row < rows.rows(); ++row) {
        insert.Bind(1, out_id);
        for (size_t c = 0; c < table.columns.size(); ++c) {
          const int col = static_cast<int>(c);
          const int index = col + 2;
          if (rows.IsNull(row, col)) {
            insert.BindNull(index);
            continue;
          }
          switch (table.columns[c].type) {
            case ColumnType::kInt:
              insert.Bind(index, rows.Int(row, col));
              break;
            case ColumnType::kDouble:
              insert.Bind(index, rows.Double(row, col));
              break;
            case ColumnType::kText:
              insert.Bind(index, rows.Bytes(row, col));
              break;
            case ColumnType::kBytes:
              insert.BindBlob(index, rows.Bytes(row, col));
              break;
          }
        }
        RATSLAM_RETURN_IF_ERROR(WithContext(insert.Run(), absl::StrCat("writing ", table.name)));
      }
    }
    RATSLAM_RETURN_IF_ERROR(write.Commit());
    return read.Commit();
  }();
  if (status.ok()) {
    fs::rename(partial, path, ec);
    if (ec) status = absl::InternalError(absl::StrCat("renaming ", partial, " to ", path, ": ", ec.message()));
  }
  if (!status.ok()) {
    fs::remove(partial, ec);
    return WithContext(status, absl::StrCat("exporting map '", map, "' to ", path));
  }
  return absl::OkStatus();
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
  RATSLAM_ASSIGN_OR_RETURN(
      Statement m, in.Prepare("SELECT id, name, created_at, updated_at, options, adaptive_thresholds FROM maps"));
  RATSLAM_ASSIGN_OR_RETURN(const bool found, m.Step());
  if (!found) return absl::InternalError("the checked copy holds no map");
  const int64_t in_id = m.Int(0);
  const std::string text_name = m.Text(1), created = m.Text(2), updated = m.Text(3);
  const auto options_blob = m.Blob(4);
  p.Clear();
  p.Text(text_name).Text(created).Text(updated).Bytes(options_blob);
  if (m.IsNull(5)) {
    p.Null();
  } else {
    p.Bytes(m.Blob(5));
  }
  RATSLAM_ASSIGN_OR_RETURN(
      Result inserted,
      conn->Query("INSERT INTO maps (name, created_at, updated_at, options, adaptive_thresholds) VALUES "
                  "($1, $2, $3, $4, $5::bytea) RETURNING name, created_at, updated_at, options, NULL::text, id",
                  p));
  m.Reset();
  const int64_t map_id = inserted.Int(0, 5);
  for (const Table& table : MapTables()) {
    const std::string columns = ColumnList(table);
    RATSLAM_ASSIGN_OR_RETURN(Statement rows, in.Prepare(absl::StrCat("SELECT ", columns, " FROM ", table.name,
                                                                     " WHERE map_id = ?1 ORDER BY 1")));
    rows.Bind(1, in_id);
    std::string placeholders = "$1";
    const char* casts[] = {"::bigint", "::float8", "::text", "::bytea"};
    for (size_t c = 0; c < table.columns.size(); ++c) {
      absl::StrAppend(&placeholders, ", $", c + 2, casts[static_cast<int>(table.columns[c].type)]);
    }
    const std::string insert =
        absl::StrCat("INSERT INTO ", table.name, " (map_id, ", columns, ") VALUES (", placeholders, ")");
    for (;;) {
      RATSLAM_ASSIGN_OR_RETURN(const bool row, rows.Step());
      if (!row) break;
      p.Clear();
      p.Int(map_id);
      for (size_t c = 0; c < table.columns.size(); ++c) {
        const int col = static_cast<int>(c);
        if (rows.IsNull(col)) {
          p.Null();
          continue;
        }
        switch (table.columns[c].type) {
          case ColumnType::kInt:
            p.Int(rows.Int(col));
            break;
          case ColumnType::kDouble:
            p.Double(rows.Double(col));
            break;
          case ColumnType::kText: {
            const auto text = rows.Blob(col);
            p.Text(absl::string_view(reinterpret_cast<const char*>(text.data()), text.size()));
            break;
          }
          case ColumnType::kBytes:
            p.Bytes(rows.Blob(col));
            break;
        }
      }
      RATSLAM_RETURN_IF_ERROR(WithContext(conn->Query(insert, p).status(), absl::StrCat("copying ", table.name)));
    }
  }
  RATSLAM_ASSIGN_OR_RETURN(MapInfo info, ReadMapInfo(inserted, 0));
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return info;
}

}  // namespace ratslam::storage::postgres_internal
