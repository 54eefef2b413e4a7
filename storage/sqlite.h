// A thin RAII layer over SQLite's C API: a connection, prepared statements, transactions,
// and one place that turns SQLite result codes into absl::Status.
//
// Nothing here knows about maps; storage/sqlite_map_store.cc builds the store on it, and
// Database is the SQLite driver of storage/sql.h.
#ifndef RATSLAM_STORAGE_SQLITE_H_
#define RATSLAM_STORAGE_SQLITE_H_

#include <sqlite3.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>

#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "storage/sql.h"

namespace ratslam::storage {

// The status for SQLite result `rc` (extended codes understood):
//   SQLITE_FULL -> ResourceExhausted (disk or max_page_count full),
//   SQLITE_READONLY, SQLITE_CANTOPEN, SQLITE_PERM -> FailedPrecondition,
//   SQLITE_BUSY, SQLITE_LOCKED -> Unavailable (another writer holds the database),
//   SQLITE_CORRUPT, SQLITE_NOTADB -> DataLoss, SQLITE_CONSTRAINT -> FailedPrecondition,
//   SQLITE_NOMEM -> ResourceExhausted, SQLITE_INTERRUPT -> DeadlineExceeded (a
//   ScopedInterrupt stopped it), anything else -> Internal.
// The message is "`context`: <SQLite's message>".
absl::Status SqliteStatus(int rc, absl::string_view context, sqlite3* db = nullptr);

class Statement;

// The current time as every timestamp column holds it.
inline constexpr char kSqliteNow[] = "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')";

class Database final : public sql::Connection {
 public:
  struct OpenFlags {
    bool read_only = false;
    bool create = true;  // create the file when missing (never with read_only)
  };

  // Opens (or creates) `path`; ":memory:" for an in-memory database. Extended result codes
  // on, and the connection hardened for files it did not write (SQLite's advice for
  // untrusted databases: defensive mode, so no SQL can corrupt the file, and no SQL
  // functions run from a file's schema). The connection is not shared between threads by
  // SQLite's own locking alone: the owner serialises access.
  static absl::StatusOr<Database> Open(const std::string& path, OpenFlags flags);

  Database() = default;
  Database(Database&& other) noexcept;
  Database& operator=(Database&& other) noexcept;
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;
  ~Database() override;

  sqlite3* get() const { return db_; }
  bool read_only() const { return sqlite3_db_readonly(db_, "main") == 1; }

  // Runs one or more statements without results.
  absl::Status Exec(absl::string_view sql);

  // Compiles `sql` (one statement) for repeated use.
  absl::StatusOr<Statement> Prepare(absl::string_view sql) const;

  // The single integer a query like "PRAGMA user_version" returns.
  absl::StatusOr<int64_t> QueryInt(absl::string_view sql) const;

  int64_t last_insert_rowid() const { return sqlite3_last_insert_rowid(db_); }
  int changes() const { return sqlite3_changes(db_); }

  // sql::Connection: each statement is prepared the first time its text is seen and kept
  // for the connection's life.
  absl::StatusOr<int64_t> Execute(absl::string_view sql, std::span<const sql::Value> params,
                                  sql::RowCallback row) override;

 private:
  explicit Database(sqlite3* db) : db_(db) {}
  void Close();

  sqlite3* db_ = nullptr;
  absl::flat_hash_map<std::string, std::unique_ptr<Statement>> cached_;  // the dialect's text -> statement
};

// A prepared statement. Binding indices are 1-based, columns 0-based, as in SQLite.
// Reset() after each use makes it ready for the next; statements are reused across calls.
class Statement {
 public:
  Statement() = default;
  Statement(Statement&& other) noexcept : stmt_(other.stmt_), db_(other.db_) { other.stmt_ = nullptr; }
  Statement& operator=(Statement&& other) noexcept;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  ~Statement();

  Statement& Bind(int index, int64_t value);
  Statement& Bind(int index, double value);
  Statement& Bind(int index, absl::string_view text);
  Statement& BindBlob(int index, std::span<const uint8_t> blob);
  Statement& BindBlob(int index, absl::string_view blob);
  Statement& BindNull(int index);
  template <typename T>
  Statement& Bind(int index, const std::optional<T>& value) {
    return value ? Bind(index, static_cast<int64_t>(*value)) : BindNull(index);
  }

  // Steps once: true with a row, false when done; an error otherwise. The statement is
  // reset automatically after an error or when done.
  absl::StatusOr<bool> Step();
  // Steps to completion (a statement without results).
  absl::Status Run();
  void Reset();

  bool IsNull(int column) const { return sqlite3_column_type(stmt_, column) == SQLITE_NULL; }
  int64_t Int(int column) const { return sqlite3_column_int64(stmt_, column); }
  double Double(int column) const { return sqlite3_column_double(stmt_, column); }
  std::string Text(int column) const;
  std::span<const uint8_t> Blob(int column) const;

 private:
  friend class Database;
  Statement(sqlite3_stmt* stmt, sqlite3* db) : stmt_(stmt), db_(db) {}
  sqlite3_stmt* stmt_ = nullptr;
  sqlite3* db_ = nullptr;
};

// Stops every statement of `db` running while it lives once `deadline` passes or `stop`
// (when given) returns true: the statement fails with SQLITE_INTERRUPT, which SqliteStatus
// makes DeadlineExceeded. Bounds what a statement over untrusted data may cost.
class ScopedInterrupt {
 public:
  ScopedInterrupt(const Database& db, absl::Time deadline, std::function<bool()> stop = {});
  ~ScopedInterrupt();
  ScopedInterrupt(const ScopedInterrupt&) = delete;
  ScopedInterrupt& operator=(const ScopedInterrupt&) = delete;

  // Checks now, between statements (one statement's single step, such as an integrity
  // check's, runs to its end): true when it is time to stop.
  bool Poll() { return Check(this) != 0; }
  // Whether it stopped (a statement, or a Poll), and why (for the status a caller returns).
  bool stopped() const { return stopped_; }
  bool by_stop() const { return by_stop_; }

 private:
  static int Check(void* self);
  sqlite3* db_;
  absl::Time deadline_;
  std::function<bool()> stop_;
  bool stopped_ = false;
  bool by_stop_ = false;
};

// A transaction, rolled back on destruction unless committed. A write transaction takes
// the write lock up front (BEGIN IMMEDIATE), so a busy database fails at Begin rather than
// half way through; a read transaction (BEGIN DEFERRED) sees one consistent snapshot.
class Transaction {
 public:
  enum class Kind { kWrite, kRead };
  static absl::StatusOr<Transaction> Begin(Database& db, Kind kind = Kind::kWrite);
  Transaction(Transaction&& other) noexcept : db_(other.db_) { other.db_ = nullptr; }
  Transaction& operator=(Transaction&&) = delete;
  Transaction(const Transaction&) = delete;
  ~Transaction();
  absl::Status Commit();

 private:
  explicit Transaction(Database* db) : db_(db) {}
  Database* db_;
};

}  // namespace ratslam::storage

#endif  // RATSLAM_STORAGE_SQLITE_H_
