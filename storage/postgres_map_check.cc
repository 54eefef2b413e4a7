// The PostgreSQL store's checks: the invariants of every map (the database keeps its
// foreign keys and pages itself).
#include "storage/postgres_map_store_internal.h"

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"

namespace ratslam::storage::postgres_internal {

// ---------------------------------------------------------------------------------------
// Checks

void PostgresMapStore::CheckMap(Connection& conn, int64_t map_id, const std::string& name, CheckReport& report) {
  auto problem = [&](const std::string& what) { report.problems.push_back(absl::StrCat("map '", name, "': ", what)); };
  Params p;
  p.Int(map_id);
  auto query = [&](const std::string& sql) -> int64_t {
    absl::StatusOr<int64_t> v = conn.QueryInt(sql, p);
    if (!v.ok()) {
      problem(std::string(v.status().message()));
      return -1;
    }
    return *v;
  };
  // Dense ids: as many rows as the largest id plus one (ids are unique per map).
  for (const auto& [table, first] : std::initializer_list<std::pair<const char*, int>>{
           {"templates", 0}, {"experiences", 0}, {"links", 0}, {"places", 0}, {"sessions", 1}}) {
    const int64_t gaps =
        query(absl::StrCat("SELECT (count(*) != coalesce(max(id) + 1 - ", first, ", 0) OR ", "coalesce(min(id), ",
                           first, ") != ", first, ")::int FROM ", table, " WHERE map_id = $1"));
    if (gaps != 0) problem(absl::StrCat(table, " ids are not dense from ", first));
  }
  absl::StatusOr<Result> r = conn.Query("SELECT options FROM maps WHERE id = $1", p);
  if (!r.ok() || r->rows() != 1) return problem("its row vanished");
  RatSlamOptions options;
  const absl::string_view blob = r->Bytes(0, 0);
  if (!options.ParseFromArray(blob.data(), static_cast<int>(blob.size()))) return problem("options do not parse");
  if (absl::Status s = ValidateOptions(options); !s.ok()) return problem(absl::StrCat("options: ", s.message()));
  const int64_t w = options.local_view().template_x_size();
  const int64_t h = options.local_view().template_y_size();
  if (int64_t n = query(absl::StrCat("SELECT count(*) FROM templates WHERE map_id = $1 AND (width != ", w,
                                     " OR height != ", h, " OR length(cells) != ", w * h, ")"));
      n > 0) {
    problem(absl::StrCat(n, " templates are not ", w, "x", h));
  }
  if (int64_t n = query(absl::StrCat("SELECT count(*) FROM places WHERE map_id = $1 AND length(cells) != ", w * h));
      n > 0) {
    problem(absl::StrCat(n, " place descriptors are not ", w, "x", h));
  }
  const int64_t templates = query("SELECT count(*) FROM templates WHERE map_id = $1");
  const int64_t experiences = query("SELECT count(*) FROM experiences WHERE map_id = $1");
  absl::StatusOr<Result> states = conn.Query("SELECT session_id, state FROM agent_states WHERE map_id = $1", p);
  if (!states.ok()) return problem(std::string(states.status().message()));
  for (int i = 0; i < states->rows(); ++i) {
    v1::AgentState state;
    const absl::string_view bytes = states->Bytes(i, 1);
    if (!state.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) {
      problem(absl::StrCat("the agent state of session ", states->Int(i, 0), " does not parse"));
      continue;
    }
    if (absl::StatusOr<Agent> agent =
            AgentFromState(state, options, static_cast<uint32_t>(templates), static_cast<uint32_t>(experiences));
        !agent.ok()) {
      problem(absl::StrCat("the agent state of session ", states->Int(i, 0), ": ", agent.status().message()));
    }
  }
  // Finally, the map must rebuild in the engine (finite numbers, no duplicate links, ...).
  if (report.problems.empty()) {
    if (absl::StatusOr<std::unique_ptr<Map>> map = LoadMapIn(conn, map_id); !map.ok()) {
      problem(std::string(map.status().message()));
    }
  }
}

absl::StatusOr<CheckReport> PostgresMapStore::Check() {
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(pg::Transaction txn,
                           pg::Transaction::Begin(*conn, "BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY"));
  // PostgreSQL enforces the foreign keys itself, and checks its pages with their checksums
  // (initdb --data-checksums) or amcheck: what is left are the map's own invariants.
  RATSLAM_ASSIGN_OR_RETURN(Result maps, conn->Query("SELECT id, name FROM maps ORDER BY name COLLATE \"C\""));
  CheckReport report;
  for (int i = 0; i < maps.rows(); ++i) CheckMap(*conn, maps.Int(i, 0), maps.Text(i, 1), report);
  report.maps = maps.rows();
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return report;
}

}  // namespace ratslam::storage::postgres_internal
