// A thin RAII layer over PostgreSQL's C API (libpq): a connection with a per-connection
// cache of prepared statements, parameters and results in binary format, and one place
// that turns SQLSTATEs into absl::Status.
//
// Binary format both ways, so that doubles travel as their 8 IEEE bytes (a resumed run
// must continue bit-exactly; -0.0 and NaN payloads included) and no text is parsed.
//
// Nothing here knows about maps; storage/postgres_map_*.cc build the store on it, and
// Connection is the PostgreSQL driver of storage/sql.h.
#ifndef RATSLAM_STORAGE_POSTGRES_H_
#define RATSLAM_STORAGE_POSTGRES_H_

#include <libpq-fe.h>

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "storage/sql.h"

namespace ratslam::storage::pg {

// The status for a failed result (SQLSTATE classes understood):
//   08 connection exception, 57P01..57P03 server shutting down -> Unavailable,
//   23505 unique violation -> AlreadyExists, other 23 integrity violations -> FailedPrecondition,
//   40 serialization failure or deadlock -> Aborted (retry the transaction),
//   53 insufficient resources (disk full, out of memory) -> ResourceExhausted,
//   57014 query cancelled (statement_timeout) -> DeadlineExceeded,
//   55P03 lock not available -> Unavailable, 42 syntax or access -> Internal,
//   anything else -> Internal.
// The message is "`context`: <PostgreSQL's message>".
absl::Status ResultStatus(const PGresult* result, absl::string_view context);

// Query parameters, bound in order ($1, $2, ...). Reuse one with Clear(): its storage keeps
// its capacity, so a hot loop binds without allocating. Text and byte views must outlive
// the Exec that uses them.
class Params {
 public:
  Params& Int(int64_t value);  // int8
  Params& Double(double value);
  Params& Bool(bool value);
  Params& Text(absl::string_view value);
  Params& Bytes(std::span<const uint8_t> value);  // bytea
  Params& Bytes(absl::string_view value) {
    return Bytes(std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(value.data()), value.size()));
  }
  Params& Null();
  template <typename T>
  Params& Optional(const std::optional<T>& value) {
    if (!value) return Null();
    return Int(static_cast<int64_t>(*value));
  }
  void Clear();
  int size() const { return static_cast<int>(slots_.size()); }

 private:
  friend class Connection;
  struct Slot {
    Oid type;
    const char* value;  // null for NULL, or for a number (then `number` indexes numbers_)
    int length;
    int number;
  };
  void AddNumber(Oid type, uint64_t bits, int length);
  std::vector<Slot> slots_;
  std::vector<std::array<char, 8>> numbers_;  // in network byte order
  size_t numbers_used_ = 0;
};

// One result; columns are read by index, in the binary format.
class Result {
 public:
  Result() = default;
  explicit Result(PGresult* result) : result_(result) {}

  const PGresult* get() const { return result_.get(); }
  int rows() const { return PQntuples(result_.get()); }
  bool IsNull(int row, int column) const { return PQgetisnull(result_.get(), row, column) != 0; }
  // int2, int4, int8 or bool columns.
  int64_t Int(int row, int column) const;
  double Double(int row, int column) const;  // float8
  // text and bytea columns: the bytes as stored.
  absl::string_view Bytes(int row, int column) const;
  std::string Text(int row, int column) const { return std::string(Bytes(row, column)); }
  // The number of rows an INSERT, UPDATE or DELETE touched.
  int64_t affected() const;

 private:
  struct Clear {
    void operator()(PGresult* r) const { PQclear(r); }
  };
  std::unique_ptr<PGresult, Clear> result_;
};

struct ConnectOptions {
  absl::Duration connect_timeout = absl::Seconds(10);
  // Every statement is cancelled past this (DeadlineExceeded); zero for none.
  absl::Duration statement_timeout = absl::ZeroDuration();
  // The server ends this connection when it sits in a transaction this long between
  // statements (its process paused mid-commit, say), so that its locks do not hold up
  // others; zero for never.
  absl::Duration idle_in_transaction_timeout = absl::ZeroDuration();
  // TCP keepalive and user timeout: a server (or network) that vanishes without closing
  // the connection is noticed within about this long, instead of a read blocking forever.
  absl::Duration dead_peer_timeout = absl::Seconds(10);
  std::string application_name = "ratslam";
};

// The current time as every timestamp column holds it, the SQLite store's format.
inline constexpr char kPostgresNow[] = R"(to_char(now() AT TIME ZONE 'UTC', 'YYYY-MM-DD"T"HH24:MI:SS.MS"Z"'))";

class Connection final : public sql::Connection {
 public:
  // Connects to `uri` (postgresql://user@host:port/db?..., or key=value pairs). Unavailable
  // when the server cannot be reached, with libpq's reason; the password never appears in
  // a message.
  static absl::StatusOr<std::unique_ptr<Connection>> Open(const std::string& uri, const ConnectOptions& options);
  ~Connection() override;
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  // Runs one or more statements without parameters or results (DDL, BEGIN, COMMIT).
  absl::Status Exec(absl::string_view sql);
  // Runs one statement with `params`; it is prepared on this connection the first time
  // this text is seen and reused after.
  absl::StatusOr<Result> Query(const std::string& sql, const Params& params);
  absl::StatusOr<Result> Query(const std::string& sql) { return Query(sql, Params()); }
  // The single integer `sql` returns.
  absl::StatusOr<int64_t> QueryInt(const std::string& sql, const Params& params);
  absl::StatusOr<int64_t> QueryInt(const std::string& sql) { return QueryInt(sql, Params()); }

  // False once the connection is lost (the server restarted or the network dropped): the
  // owner discards it and opens another.
  bool healthy() const { return !broken_ && PQstatus(conn_) == CONNECTION_OK; }
  bool in_transaction() const { return PQtransactionStatus(conn_) != PQTRANS_IDLE; }
  // The server's process id, for pg_terminate_backend in tests.
  int backend_pid() const { return PQbackendPID(conn_); }

  // sql::Connection, on Query: each text is rewritten once, and prepared once.
  absl::StatusOr<int64_t> Execute(absl::string_view sql, std::span<const sql::Value> params,
                                  sql::RowCallback row) override;

  // sql::Connection's batch, in libpq's pipeline mode: each statement goes into libpq's
  // send buffer as it is queued (its PREPARE before it, in the same pipeline, the first
  // time), which the socket drains as it fills; Flush ends the pipeline with a sync and
  // reads every result. One round trip for the batch, however long, and the server stops
  // at the first failure. A batch may hold BEGIN and COMMIT; one that failed inside a
  // transaction leaves it open and failed (in_transaction()) for its owner to roll back.
  // Nothing else may run on the connection between Queue and Flush.
  using sql::Connection::Queue;
  absl::Status Queue(absl::string_view sql, std::span<const sql::Value> params, absl::string_view context) override;
  absl::Status Flush() override;

  // How many times this connection has waited for the server's answer since it opened:
  // once for each statement run on its own, once for each batch. For tests that hold a
  // commit to one round trip.
  int64_t round_trips() const { return round_trips_; }

 private:
  friend class Transaction;
  explicit Connection(PGconn* conn) : conn_(conn) {}
  // `sql`'s prepared statement, named and noted; `*is_new` when it is not yet prepared.
  const std::string& StatementName(const std::string& sql, bool* is_new);
  // `sql` of the shared dialect in PostgreSQL's, rewritten once.
  const std::string& Rewritten(absl::string_view sql);
  void BindScratch(std::span<const sql::Value> params);  // into scratch_
  void SetTypes(const Params& params);                   // into types_
  void SetValues(const Params& params);                  // into values_, lengths_ and formats_
  // Every statement of a pipeline, in the order its results come back.
  struct Queued {
    std::string context;  // what its error says first
    std::string sql;      // its text, to forget the prepared statement should that be gone
    bool prepare;         // its PREPARE, rather than the statement itself
  };
  PGconn* const conn_;
  bool broken_ = false;  // a pipeline that would not end: libpq's state is not to be trusted
  int64_t round_trips_ = 0;
  int64_t statements_named_ = 0;
  absl::flat_hash_map<std::string, std::string> prepared_;  // SQL -> statement name
  std::vector<Queued> queued_;  // the pipeline's first queued_count_ entries; kept for their capacity
  size_t queued_count_ = 0;
  absl::Status send_failure_;  // the first statement of the pipeline libpq could not send
  // Scratch for Query, reused.
  std::vector<Oid> types_;
  std::vector<const char*> values_;
  std::vector<int> lengths_;
  std::vector<int> formats_;
  absl::flat_hash_map<std::string, std::string> rewritten_;  // the dialect's text -> PostgreSQL's
  Params scratch_;                                           // Execute's parameters
};

// A transaction on `conn`: BEGIN now, ROLLBACK unless committed.
class Transaction {
 public:
  static absl::StatusOr<Transaction> Begin(Connection& conn, absl::string_view begin = "BEGIN");
  Transaction(Transaction&& other) noexcept : conn_(other.conn_) { other.conn_ = nullptr; }
  Transaction& operator=(Transaction&&) = delete;
  ~Transaction();
  absl::Status Commit();

 private:
  explicit Transaction(Connection* conn) : conn_(conn) {}
  Connection* conn_;
};

}  // namespace ratslam::storage::pg

#endif  // RATSLAM_STORAGE_POSTGRES_H_
