// A SQL connection as the code both SQL stores share sees it (storage/sql_map_rows.h):
// statements run one at a time or queued to be sent together, parameters bound in order,
// rows read by column. SQLite's Database and PostgreSQL's Connection are its two drivers; a
// third database would be a third driver, not a copy of the map's rows.
//
// Statements are written once, in one dialect both databases take after a rewrite:
//   - parameters are ?1, ?2, ... (PostgreSQL's $1, $2, ... after the rewrite);
//   - {now} is the current UTC time in the stores' timestamp format (ISO 8601, ms, "Z");
//   - a parameter that may be NULL is written CAST(?n AS BIGINT): PostgreSQL types a
//     prepared statement's parameters from their first use, and a NULL has no type;
//   - no ? or {now} stands anywhere else (in a string literal, say);
//   - everything else is SQL both understand (count(*) FILTER, ON CONFLICT, length() of a
//     blob; a comparison reads back as an integer).
// Each driver rewrites a statement's text once and keeps it prepared, keyed by the text.
// Doubles keep every bit, -0.0 included, in a SQLite column declared without a type (REAL
// affinity stores -0.0 as the integer 0; storage/schema.cc says so). SQLite binds a NaN as NULL: the maps' numbers
// are finite (Map::FromSnapshot refuses others), so no store writes one.
#ifndef RATSLAM_STORAGE_SQL_H_
#define RATSLAM_STORAGE_SQL_H_

#include <cstdint>
#include <initializer_list>
#include <optional>
#include <span>
#include <string>
#include <variant>

#include "absl/functional/function_ref.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace ratslam::storage::sql {

struct Text {
  absl::string_view value;
};
struct Blob {
  std::span<const uint8_t> value;
};
struct Null {};

// One parameter. Integers of every width go in as int64_t (a uint64_t must be cast: the
// variant refuses it rather than narrow it silently).
using Value = std::variant<Null, int64_t, double, Text, Blob>;

// A nullable integer column: the value, or NULL.
template <typename T>
Value Nullable(const std::optional<T>& value) {
  return value ? Value(static_cast<int64_t>(*value)) : Value(Null{});
}

// A row of a result, valid during the callback that receives it.
class Row {
 public:
  virtual bool IsNull(int column) const = 0;
  // An integer or boolean column.
  virtual int64_t Int(int column) const = 0;
  virtual double Double(int column) const = 0;
  // A text or blob column: its bytes as stored.
  virtual absl::string_view Bytes(int column) const = 0;

 protected:
  ~Row() = default;
};

using RowCallback = absl::FunctionRef<absl::Status(const Row&)>;

class Connection {
 public:
  virtual ~Connection() = default;

  // Runs one statement of the dialect above with `params`, calling `row` for each row of
  // its result in order until one returns an error, which is then returned. Returns the
  // rows an INSERT, UPDATE or DELETE touched. A callback may run other statements, on this
  // connection or another, but not this one again: its rows are still being read.
  virtual absl::StatusOr<int64_t> Execute(absl::string_view sql, std::span<const Value> params, RowCallback row) = 0;

  absl::StatusOr<int64_t> ForEachRow(absl::string_view sql, std::initializer_list<Value> params, RowCallback row) {
    return Execute(sql, std::span<const Value>(params.begin(), params.size()), row);
  }

  // A statement without rows: the rows it touched.
  absl::StatusOr<int64_t> Run(absl::string_view sql, std::initializer_list<Value> params = {});

  // A statement without rows whose result its caller does not wait for: a driver may send
  // it with the statements queued after it and wait once, at Flush, for all their results
  // (PostgreSQL's pipeline: a commit's statements in one round trip instead of one each),
  // or run it at once (SQLite, in this process, has no round trips to save; the default).
  // So no queued statement may depend on another's result, only on its success: the first
  // to fail stops those after it (PostgreSQL skips them; SQLite's Queue returns the error,
  // and its caller queues no more), and the transaction around them must not commit. That
  // is how a check made in SQL (a foreign key, the writer's lease) keeps what follows it
  // from being written. Its error, from here or from Flush, starts with `context`. The
  // parameters may go as soon as this returns.
  virtual absl::Status Queue(absl::string_view sql, std::span<const Value> params, absl::string_view context);
  absl::Status Queue(absl::string_view sql, std::initializer_list<Value> params, absl::string_view context) {
    return Queue(sql, std::span<const Value>(params.begin(), params.size()), context);
  }
  // Waits for every statement queued since the last Flush: the first failure among them,
  // or OK. The connection takes statements of either kind again after it, failed or not.
  virtual absl::Status Flush() { return absl::OkStatus(); }
  // The single integer `sql` returns; Internal when it returns no row or a NULL.
  absl::StatusOr<int64_t> SelectInt(absl::string_view sql, std::initializer_list<Value> params = {});
};

// `sql` in a database's own dialect: ?n becomes `param_prefix`n, {now} becomes `now`.
std::string Rewrite(absl::string_view sql, char param_prefix, absl::string_view now);

}  // namespace ratslam::storage::sql

#endif  // RATSLAM_STORAGE_SQL_H_
