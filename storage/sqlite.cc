#include "storage/sqlite.h"

#include <memory>
#include <type_traits>
#include <utility>
#include <variant>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"

namespace ratslam::storage {

absl::Status SqliteStatus(int rc, absl::string_view context, sqlite3* db) {
  if (rc == SQLITE_OK || rc == SQLITE_DONE || rc == SQLITE_ROW) return absl::OkStatus();
  // The connection's message is more specific than the code's when it describes `rc`.
  std::string detail = sqlite3_errstr(rc);
  if (db != nullptr && sqlite3_extended_errcode(db) == rc) detail = sqlite3_errmsg(db);
  const std::string message = absl::StrCat(context, ": ", detail);
  switch (rc & 0xff) {
    case SQLITE_FULL:
      return absl::ResourceExhaustedError(absl::StrCat(message, " (the disk or the database's size limit is full)"));
    case SQLITE_NOMEM:
      return absl::ResourceExhaustedError(message);
    case SQLITE_READONLY:
    case SQLITE_CANTOPEN:
    case SQLITE_PERM:
    case SQLITE_CONSTRAINT:
      return absl::FailedPreconditionError(message);
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return absl::UnavailableError(absl::StrCat(message, " (another connection holds the database)"));
    case SQLITE_IOERR:
      // The file system refused a read or write: remounted read-only, failing, or gone.
      // Nothing half-written stays (the transaction rolls back); retry once it is back.
      return absl::UnavailableError(absl::StrCat(message, " (the disk refused a read or write)"));
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
      return absl::DataLossError(message);
    case SQLITE_INTERRUPT:
      return absl::DeadlineExceededError(message);
    default:
      return absl::InternalError(message);
  }
}

absl::StatusOr<Database> Database::Open(const std::string& path, OpenFlags flags) {
  int mode = SQLITE_OPEN_NOMUTEX | SQLITE_OPEN_URI;
  if (flags.read_only) {
    mode |= SQLITE_OPEN_READONLY;
  } else {
    mode |= SQLITE_OPEN_READWRITE;
    if (flags.create) mode |= SQLITE_OPEN_CREATE;
  }
  sqlite3* raw = nullptr;
  const int rc = sqlite3_open_v2(path.c_str(), &raw, mode, nullptr);
  Database db(raw);  // closes `raw` on every path below
  if (rc != SQLITE_OK) return SqliteStatus(rc, absl::StrCat("cannot open ", path), raw);
  sqlite3_extended_result_codes(raw, 1);
  // No statement of ours needs what these forbid; a crafted file could use them.
  sqlite3_db_config(raw, SQLITE_DBCONFIG_DEFENSIVE, 1, nullptr);
  sqlite3_db_config(raw, SQLITE_DBCONFIG_TRUSTED_SCHEMA, 0, nullptr);
  sqlite3_db_config(raw, SQLITE_DBCONFIG_ENABLE_TRIGGER, 0, nullptr);
  sqlite3_db_config(raw, SQLITE_DBCONFIG_ENABLE_VIEW, 0, nullptr);
  return db;
}

ScopedInterrupt::ScopedInterrupt(const Database& db, absl::Time deadline, std::function<bool()> stop)
    : db_(db.get()), deadline_(deadline), stop_(std::move(stop)) {
  // Every 1000 virtual-machine steps: some microseconds of work, against a clock read.
  sqlite3_progress_handler(db_, 1000, &ScopedInterrupt::Check, this);
}

ScopedInterrupt::~ScopedInterrupt() { sqlite3_progress_handler(db_, 0, nullptr, nullptr); }

int ScopedInterrupt::Check(void* self) {
  auto* s = static_cast<ScopedInterrupt*>(self);
  if (s->stop_ && s->stop_()) s->by_stop_ = true;
  if (s->by_stop_ || absl::Now() >= s->deadline_) s->stopped_ = true;
  return s->stopped_ ? 1 : 0;
}

Database::Database(Database&& other) noexcept
    : db_(std::exchange(other.db_, nullptr)), cached_(std::move(other.cached_)) {}

Database& Database::operator=(Database&& other) noexcept {
  if (this != &other) {
    Close();
    db_ = std::exchange(other.db_, nullptr);
    cached_ = std::move(other.cached_);
  }
  return *this;
}

Database::~Database() { Close(); }

void Database::Close() {
  cached_.clear();  // statements first: a connection closes once they are finalized
  if (db_ != nullptr) sqlite3_close_v2(db_);
  db_ = nullptr;
}

namespace {

class SqliteRow final : public sql::Row {
 public:
  explicit SqliteRow(const Statement& stmt) : stmt_(stmt) {}
  bool IsNull(int column) const override { return stmt_.IsNull(column); }
  int64_t Int(int column) const override { return stmt_.Int(column); }
  double Double(int column) const override { return stmt_.Double(column); }
  absl::string_view Bytes(int column) const override {
    const std::span<const uint8_t> bytes = stmt_.Blob(column);
    return absl::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size());
  }

 private:
  const Statement& stmt_;
};

}  // namespace

absl::StatusOr<int64_t> Database::Execute(absl::string_view sql, std::span<const sql::Value> params,
                                          sql::RowCallback row) {
  auto it = cached_.find(sql);
  if (it == cached_.end()) {
    RATSLAM_ASSIGN_OR_RETURN(Statement prepared, Prepare(sql::Rewrite(sql, '?', kSqliteNow)));
    it = cached_.emplace(std::string(sql), std::make_unique<Statement>(std::move(prepared))).first;
  }
  Statement& stmt = *it->second;
  for (size_t i = 0; i < params.size(); ++i) {
    const int index = static_cast<int>(i) + 1;
    std::visit(
        [&](const auto& v) {
          using T = std::decay_t<decltype(v)>;
          if constexpr (std::is_same_v<T, sql::Null>) {
            stmt.BindNull(index);
          } else if constexpr (std::is_same_v<T, sql::Text>) {
            stmt.Bind(index, v.value);
          } else if constexpr (std::is_same_v<T, sql::Blob>) {
            stmt.BindBlob(index, v.value);
          } else {
            stmt.Bind(index, v);
          }
        },
        params[i]);
  }
  const SqliteRow view(stmt);
  for (;;) {
    RATSLAM_ASSIGN_OR_RETURN(const bool more, stmt.Step());
    if (!more) break;
    if (absl::Status s = row(view); !s.ok()) {
      stmt.Reset();
      return s;
    }
  }
  return int64_t{sqlite3_changes(db_)};
}

absl::Status Database::Exec(absl::string_view sql) {
  const std::string text(sql);
  const int rc = sqlite3_exec(db_, text.c_str(), nullptr, nullptr, nullptr);
  return SqliteStatus(rc, absl::StrCat("`", absl::string_view(text).substr(0, 60), "`"), db_);
}

absl::StatusOr<Statement> Database::Prepare(absl::string_view sql) const {
  sqlite3_stmt* stmt = nullptr;
  const int rc =
      sqlite3_prepare_v3(db_, sql.data(), static_cast<int>(sql.size()), SQLITE_PREPARE_PERSISTENT, &stmt, nullptr);
  if (rc != SQLITE_OK) return SqliteStatus(rc, absl::StrCat("preparing `", sql.substr(0, 60), "`"), db_);
  return Statement(stmt, db_);
}

absl::StatusOr<int64_t> Database::QueryInt(absl::string_view sql) const {
  absl::StatusOr<Statement> stmt = Prepare(sql);
  if (!stmt.ok()) return stmt.status();
  absl::StatusOr<bool> row = stmt->Step();
  if (!row.ok()) return row.status();
  if (!*row) return absl::InternalError(absl::StrCat("`", sql, "` returned no row"));
  return stmt->Int(0);
}

Statement& Statement::operator=(Statement&& other) noexcept {
  if (this != &other) {
    if (stmt_ != nullptr) sqlite3_finalize(stmt_);
    stmt_ = std::exchange(other.stmt_, nullptr);
    db_ = other.db_;
  }
  return *this;
}

Statement::~Statement() {
  if (stmt_ != nullptr) sqlite3_finalize(stmt_);
}

Statement& Statement::Bind(int index, int64_t value) {
  sqlite3_bind_int64(stmt_, index, value);
  return *this;
}

Statement& Statement::Bind(int index, double value) {
  sqlite3_bind_double(stmt_, index, value);
  return *this;
}

Statement& Statement::Bind(int index, absl::string_view text) {
  sqlite3_bind_text(stmt_, index, text.data(), static_cast<int>(text.size()), SQLITE_TRANSIENT);
  return *this;
}

Statement& Statement::BindBlob(int index, std::span<const uint8_t> blob) {
  // SQLITE_STATIC: every caller steps the statement before the data goes away.
  sqlite3_bind_blob(stmt_, index, blob.data(), static_cast<int>(blob.size()), SQLITE_STATIC);
  return *this;
}

Statement& Statement::BindBlob(int index, absl::string_view blob) {
  sqlite3_bind_blob(stmt_, index, blob.data(), static_cast<int>(blob.size()), SQLITE_STATIC);
  return *this;
}

Statement& Statement::BindNull(int index) {
  sqlite3_bind_null(stmt_, index);
  return *this;
}

absl::StatusOr<bool> Statement::Step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) {
    Reset();
    return false;
  }
  absl::Status status =
      SqliteStatus(rc, absl::StrCat("`", absl::string_view(sqlite3_sql(stmt_)).substr(0, 60), "`"), db_);
  Reset();
  return status;
}

absl::Status Statement::Run() {
  for (;;) {
    absl::StatusOr<bool> row = Step();
    if (!row.ok()) return row.status();
    if (!*row) return absl::OkStatus();
  }
}

void Statement::Reset() {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

std::string Statement::Text(int column) const {
  const auto* text = sqlite3_column_text(stmt_, column);
  return text == nullptr ? std::string()
                         : std::string(reinterpret_cast<const char*>(text),
                                       static_cast<size_t>(sqlite3_column_bytes(stmt_, column)));
}

std::span<const uint8_t> Statement::Blob(int column) const {
  const auto* data = static_cast<const uint8_t*>(sqlite3_column_blob(stmt_, column));
  return {data, static_cast<size_t>(sqlite3_column_bytes(stmt_, column))};
}

absl::StatusOr<Transaction> Transaction::Begin(Database& db, Kind kind) {
  RATSLAM_RETURN_IF_ERROR(db.Exec(kind == Kind::kWrite ? "BEGIN IMMEDIATE" : "BEGIN DEFERRED"));
  return Transaction(&db);
}

Transaction::~Transaction() {
  // A failed COMMIT may already have rolled back; ROLLBACK then fails harmlessly.
  if (db_ != nullptr) sqlite3_exec(db_->get(), "ROLLBACK", nullptr, nullptr, nullptr);
}

absl::Status Transaction::Commit() {
  absl::Status s = db_->Exec("COMMIT");
  if (s.ok()) db_ = nullptr;
  return s;
}

}  // namespace ratslam::storage
