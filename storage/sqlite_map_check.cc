// The SQLite store's checks (SQLite's own and every map's invariants) and maintenance.
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "storage/sqlite.h"
#include "storage/sqlite_map_store_internal.h"

namespace ratslam::storage::sqlite_internal {

// ---------------------------------------------------------------------------------------
// Checks and maintenance

void SqliteMapStore::CheckMapLocked(int64_t map_id, const std::string& name, CheckReport& report) {
  auto problem = [&](const std::string& what) { report.problems.push_back(absl::StrCat("map '", name, "': ", what)); };
  auto query = [&](const std::string& sql) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) -> int64_t {
    absl::StatusOr<int64_t> v = db_.QueryInt(sql);
    if (!v.ok()) {
      problem(std::string(v.status().message()));
      return -1;
    }
    return *v;
  };
  const std::string where = absl::StrCat(" WHERE map_id = ", map_id);
  // Dense ids: as many rows as the largest id plus one (ids are unique per map).
  for (const auto& [table, first] : std::initializer_list<std::pair<const char*, int>>{
           {"templates", 0}, {"experiences", 0}, {"links", 0}, {"places", 0}, {"sessions", 1}}) {
    const int64_t gaps = query(absl::StrCat("SELECT count(*) != coalesce(max(id) + 1 - ", first, ", 0) OR ",
                                            "coalesce(min(id), ", first, ") != ", first, " FROM ", table, where));
    if (gaps != 0) problem(absl::StrCat(table, " ids are not dense from ", first));
  }
  if (int64_t n = query(absl::StrCat("SELECT count(*) FROM experiences e LEFT JOIN templates t ON t.map_id = "
                                     "e.map_id AND t.id = e.template_id WHERE e.map_id = ",
                                     map_id, " AND t.id IS NULL"));
      n > 0) {
    problem(absl::StrCat(n, " experiences refer to templates that do not exist"));
  }
  if (int64_t n = query(absl::StrCat("SELECT count(*) FROM links l WHERE l.map_id = ", map_id,
                                     " AND (l.from_id = l.to_id OR NOT EXISTS (SELECT 1 FROM experiences e WHERE "
                                     "e.map_id = l.map_id AND e.id = l.from_id) OR NOT EXISTS (SELECT 1 FROM "
                                     "experiences e WHERE e.map_id = l.map_id AND e.id = l.to_id))"));
      n > 0) {
    problem(absl::StrCat(n, " links have an end that does not exist"));
  }
  if (int64_t n = query(absl::StrCat("SELECT count(*) FROM places p WHERE p.map_id = ", map_id,
                                     " AND NOT EXISTS (SELECT 1 FROM experiences e WHERE e.map_id = p.map_id AND "
                                     "e.id = p.experience_id)"));
      n > 0) {
    problem(absl::StrCat(n, " places refer to experiences that do not exist"));
  }
  absl::StatusOr<Statement> stmt = db_.Prepare("SELECT options FROM maps WHERE id = ?1");
  if (!stmt.ok()) return problem(std::string(stmt.status().message()));
  stmt->Bind(1, map_id);
  absl::StatusOr<bool> row = stmt->Step();
  RatSlamOptions options;
  if (!row.ok() || !*row) return problem("its row vanished");
  const auto blob = stmt->Blob(0);
  if (!options.ParseFromArray(blob.data(), static_cast<int>(blob.size()))) return problem("options do not parse");
  stmt->Reset();
  if (absl::Status s = ValidateOptions(options); !s.ok()) return problem(absl::StrCat("options: ", s.message()));
  const int64_t w = options.local_view().template_x_size();
  const int64_t h = options.local_view().template_y_size();
  if (int64_t n = query(absl::StrCat("SELECT count(*) FROM templates", where, " AND (width != ", w, " OR height != ", h,
                                     " OR length(cells) != ", w * h, ")"));
      n > 0) {
    problem(absl::StrCat(n, " templates are not ", w, "x", h));
  }
  if (int64_t n = query(absl::StrCat("SELECT count(*) FROM places", where, " AND length(cells) != ", w * h)); n > 0) {
    problem(absl::StrCat(n, " place descriptors are not ", w, "x", h));
  }
  const int64_t templates = query(absl::StrCat("SELECT count(*) FROM templates", where));
  const int64_t experiences = query(absl::StrCat("SELECT count(*) FROM experiences", where));
  absl::StatusOr<Statement> states = db_.Prepare("SELECT session_id, state FROM agent_states WHERE map_id = ?1");
  if (!states.ok()) return problem(std::string(states.status().message()));
  states->Bind(1, map_id);
  for (;;) {
    absl::StatusOr<bool> more = states->Step();
    if (!more.ok()) return problem(std::string(more.status().message()));
    if (!*more) break;
    v1::AgentState state;
    const auto bytes = states->Blob(1);
    if (!state.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) {
      problem(absl::StrCat("the agent state of session ", states->Int(0), " does not parse"));
      continue;
    }
    if (absl::StatusOr<Agent> agent =
            AgentFromState(state, options, static_cast<uint32_t>(templates), static_cast<uint32_t>(experiences));
        !agent.ok()) {
      problem(absl::StrCat("the agent state of session ", states->Int(0), ": ", agent.status().message()));
    }
  }
  // Finally, the map must rebuild in the engine (finite numbers, no duplicate links, ...).
  if (report.problems.empty()) {
    if (absl::StatusOr<std::unique_ptr<Map>> map = LoadMapLocked(map_id, name); !map.ok()) {
      problem(std::string(map.status().message()));
    }
  }
}

absl::StatusOr<CheckReport> SqliteMapStore::Check() {
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_, Transaction::Kind::kRead));
  CheckReport report;
  {
    RATSLAM_ASSIGN_OR_RETURN(Statement integrity, db_.Prepare("PRAGMA integrity_check"));
    for (;;) {
      RATSLAM_ASSIGN_OR_RETURN(const bool row, integrity.Step());
      if (!row) break;
      if (std::string line = integrity.Text(0); line != "ok") report.problems.push_back("integrity: " + line);
    }
  }
  {
    RATSLAM_ASSIGN_OR_RETURN(Statement fk, db_.Prepare("PRAGMA foreign_key_check"));
    for (;;) {
      RATSLAM_ASSIGN_OR_RETURN(const bool row, fk.Step());
      if (!row) break;
      report.problems.push_back(
          absl::StrCat("foreign key: a row of ", fk.Text(0), " refers to a missing row of ", fk.Text(2)));
    }
  }
  std::vector<std::pair<int64_t, std::string>> maps;
  {
    RATSLAM_ASSIGN_OR_RETURN(Statement list, db_.Prepare("SELECT id, name FROM maps ORDER BY name"));
    for (;;) {
      RATSLAM_ASSIGN_OR_RETURN(const bool row, list.Step());
      if (!row) break;
      maps.emplace_back(list.Int(0), list.Text(1));
    }
  }
  for (const auto& [id, name] : maps) {
    CheckReport one;
    CheckMapLocked(id, name, one);
    report.problems.insert(report.problems.end(), one.problems.begin(), one.problems.end());
  }
  report.maps = static_cast<int>(maps.size());
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return report;
}

absl::Status SqliteMapStore::Vacuum() {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  MutexLock lock(&mu_);
  RATSLAM_RETURN_IF_ERROR(db_.Exec("VACUUM"));
  return db_.Exec("PRAGMA wal_checkpoint(TRUNCATE)");
}

}  // namespace ratslam::storage::sqlite_internal
