// A map's rows, read, checked and written the same way by every SQL store, over the
// connection of storage/sql.h. The schemas differ in their types and DDL (schema.cc,
// postgres_schema.cc) but hold the same tables and columns; what a map is in rows is
// said once, here. Every function runs inside a transaction its caller holds.
#ifndef RATSLAM_STORAGE_SQL_MAP_ROWS_H_
#define RATSLAM_STORAGE_SQL_MAP_ROWS_H_

#include <cstdint>
#include <memory>
#include <span>
#include <string>

#include "absl/functional/function_ref.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/map.h"
#include "ratslam/v1/store.pb.h"
#include "storage/map_delta.h"
#include "storage/map_store.h"
#include "storage/sql.h"

namespace ratslam::storage::sql {

// Map `map_id` (named `name`, for messages) rebuilt from its rows: NotFound without its
// row, DataLoss for rows that do not make a map.
absl::StatusOr<std::unique_ptr<Map>> LoadMapRows(Connection& conn, int64_t map_id, absl::string_view name);

// Appends to `report` what is wrong with map `map_id`'s rows: ids with gaps, references to
// rows that do not exist, templates and descriptors of another size, agent states that
// do not parse or do not fit, and at last whether the map rebuilds.
void CheckMapRows(Connection& conn, int64_t map_id, absl::string_view name, CheckReport& report);

// FailedPrecondition unless the store holds as many rows of map `map_id` as `map` has
// elements: a writer only ever appends to what is already stored.
absl::Status CheckRowCounts(Connection& conn, int64_t map_id, absl::string_view name, const Map& map);

// Queues (Connection::Queue) the statements that write what `delta` planned for `map`, and
// `sessions`' agent states; the caller flushes them with what it queued around them (its
// transaction's end, on PostgreSQL), so that a commit is one round trip. A session that
// does not exist fails the batch (its agent state's foreign key). `buffer` is scratch for
// the serialized states, kept by the caller so that commits do not allocate.
absl::Status WriteMapRows(Connection& conn, int64_t map_id, const MapDelta& delta, const Map& map,
                          std::span<const SessionCheckpoint> sessions, std::string& buffer);

// Stores `state` as session `session_id`'s latest agent state, and its frame count on the
// session's row: NotFound when the map has no such session.
absl::Status SaveAgentState(Connection& conn, int64_t map_id, uint32_t session_id, const v1::AgentState& state,
                            std::string& buffer);

// Map `map_id`'s statistics, each table's bytes shared out by its rows: `table_bytes` says
// what a table (its indexes included) takes in the database. All but database_bytes,
// which only the store can say.
absl::StatusOr<MapStats> ReadMapStats(Connection& conn, int64_t map_id, absl::string_view name,
                                      absl::FunctionRef<absl::StatusOr<int64_t>(absl::string_view table)> table_bytes);

// Copies map `from_id`'s own row (its name, times, options and thresholds) from `from` to
// `to`, named `name` there; returns its id in `to`.
absl::StatusOr<int64_t> CopyMapRow(Connection& from, int64_t from_id, Connection& to, absl::string_view name);

// Copies the rows of map `from_id` in `from` (its sessions, agent states, templates,
// experiences, links and places, not its own row) to map `to_id` in `to`, as they are, in
// an order that keeps every foreign key satisfied: how a map moves between stores.
absl::Status CopyMapRows(Connection& from, int64_t from_id, Connection& to, int64_t to_id);

}  // namespace ratslam::storage::sql

#endif  // RATSLAM_STORAGE_SQL_MAP_ROWS_H_
