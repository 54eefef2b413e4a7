#include "storage/postgres.h"

#include <bit>
#include <cstring>
#include <type_traits>
#include <utility>
#include <variant>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "common/status_macros.h"
#include "storage/open_map_store.h"

namespace ratslam::storage::pg {
namespace {

// Type OIDs (pg_type.dat); libpq ships no header for them.
constexpr Oid kBoolOid = 16;
constexpr Oid kByteaOid = 17;
constexpr Oid kInt8Oid = 20;
constexpr Oid kInt2Oid = 21;
constexpr Oid kInt4Oid = 23;
constexpr Oid kTextOid = 25;
constexpr Oid kFloat8Oid = 701;

uint64_t FromNetwork(const char* bytes, int length) {
  uint64_t v = 0;
  for (int i = 0; i < length; ++i) v = (v << 8) | static_cast<uint8_t>(bytes[i]);
  return v;
}

absl::StatusCode CodeForSqlState(absl::string_view state) {
  if (state.size() != 5) return absl::StatusCode::kUnavailable;  // no server answer at all
  if (absl::StartsWith(state, "08") || state == "57P01" || state == "57P02" || state == "57P03") {
    return absl::StatusCode::kUnavailable;
  }
  if (state == "23505") return absl::StatusCode::kAlreadyExists;
  if (absl::StartsWith(state, "23")) return absl::StatusCode::kFailedPrecondition;
  if (absl::StartsWith(state, "40")) return absl::StatusCode::kAborted;
  if (absl::StartsWith(state, "53")) return absl::StatusCode::kResourceExhausted;
  if (state == "57014") return absl::StatusCode::kDeadlineExceeded;
  if (state == "55P03") return absl::StatusCode::kUnavailable;
  return absl::StatusCode::kInternal;
}

std::string Trimmed(const char* message) {
  return std::string(absl::StripTrailingAsciiWhitespace(message == nullptr ? "" : message));
}

}  // namespace

absl::Status ResultStatus(const PGresult* result, absl::string_view context) {
  if (result == nullptr) return absl::UnavailableError(absl::StrCat(context, ": no result (connection lost)"));
  const ExecStatusType status = PQresultStatus(result);
  if (status == PGRES_COMMAND_OK || status == PGRES_TUPLES_OK || status == PGRES_EMPTY_QUERY) {
    return absl::OkStatus();
  }
  const char* state = PQresultErrorField(result, PG_DIAG_SQLSTATE);
  return absl::Status(CodeForSqlState(state == nullptr ? "" : state),
                      absl::StrCat(context, ": ", Trimmed(PQresultErrorMessage(result))));
}

// ---------------------------------------------------------------------------------------
// Params

void Params::AddNumber(Oid type, uint64_t bits, int length) {
  if (numbers_used_ == numbers_.size()) numbers_.emplace_back();
  std::array<char, 8>& number = numbers_[numbers_used_];
  for (int i = 0; i < length; ++i) {
    number[static_cast<size_t>(i)] = static_cast<char>(bits >> (8 * (length - 1 - i)));
  }
  slots_.push_back({type, nullptr, length, static_cast<int>(numbers_used_++)});
}

Params& Params::Int(int64_t value) {
  AddNumber(kInt8Oid, static_cast<uint64_t>(value), 8);
  return *this;
}

Params& Params::Double(double value) {
  AddNumber(kFloat8Oid, std::bit_cast<uint64_t>(value), 8);
  return *this;
}

Params& Params::Bool(bool value) {
  AddNumber(kBoolOid, value ? 1 : 0, 1);
  return *this;
}

Params& Params::Text(absl::string_view value) {
  slots_.push_back({kTextOid, value.data() == nullptr ? "" : value.data(), static_cast<int>(value.size()), -1});
  return *this;
}

Params& Params::Bytes(std::span<const uint8_t> value) {
  slots_.push_back({kByteaOid, value.empty() ? "" : reinterpret_cast<const char*>(value.data()),
                    static_cast<int>(value.size()), -1});
  return *this;
}

Params& Params::Null() {
  slots_.push_back({0, nullptr, 0, -1});
  return *this;
}

void Params::Clear() {
  slots_.clear();
  numbers_used_ = 0;
}

// ---------------------------------------------------------------------------------------
// Result

int64_t Result::Int(int row, int column) const {
  const char* bytes = PQgetvalue(result_.get(), row, column);
  const int length = PQgetlength(result_.get(), row, column);
  switch (PQftype(result_.get(), column)) {
    case kInt2Oid:
      return static_cast<int16_t>(FromNetwork(bytes, 2));
    case kInt4Oid:
      return static_cast<int32_t>(FromNetwork(bytes, 4));
    case kBoolOid:
      return bytes[0] != 0;
    default:
      return static_cast<int64_t>(FromNetwork(bytes, length < 8 ? length : 8));
  }
}

double Result::Double(int row, int column) const {
  return std::bit_cast<double>(FromNetwork(PQgetvalue(result_.get(), row, column), 8));
}

absl::string_view Result::Bytes(int row, int column) const {
  return absl::string_view(PQgetvalue(result_.get(), row, column),
                           static_cast<size_t>(PQgetlength(result_.get(), row, column)));
}

int64_t Result::affected() const {
  int64_t n = 0;
  return absl::SimpleAtoi(PQcmdTuples(result_.get()), &n) ? n : 0;
}

// ---------------------------------------------------------------------------------------
// Connection

absl::StatusOr<std::unique_ptr<Connection>> Connection::Open(const std::string& uri, const ConnectOptions& options) {
  // libpq takes settings given after the URI over the URI's own (expand_dbname), so these
  // are the server's choices; the statement timeout and the commit durability are set per
  // session so that no server default can weaken them.
  const std::string connect_timeout = absl::StrCat(std::max<int64_t>(1, absl::ToInt64Seconds(options.connect_timeout)));
  const int64_t dead_s = std::max<int64_t>(1, absl::ToInt64Seconds(options.dead_peer_timeout));
  const std::string idle = absl::StrCat(std::max<int64_t>(1, dead_s / 2));
  const std::string interval = absl::StrCat(std::max<int64_t>(1, dead_s / 4));
  const std::string user_timeout = absl::StrCat(dead_s * 1000);
  const std::string pg_options = absl::StrCat(
      "-c synchronous_commit=on -c statement_timeout=", absl::ToInt64Milliseconds(options.statement_timeout),
      " -c idle_in_transaction_session_timeout=", absl::ToInt64Milliseconds(options.idle_in_transaction_timeout),
      " -c TimeZone=UTC");
  const char* keys[] = {"dbname",           "connect_timeout",  "keepalives", "keepalives_idle",  "keepalives_interval",
                        "keepalives_count", "tcp_user_timeout", "options",    "application_name", nullptr};
  const char* values[] = {uri.c_str(),
                          connect_timeout.c_str(),
                          "1",
                          idle.c_str(),
                          interval.c_str(),
                          "2",
                          user_timeout.c_str(),
                          pg_options.c_str(),
                          options.application_name.c_str(),
                          nullptr};
  PGconn* conn = PQconnectdbParams(keys, values, /*expand_dbname=*/1);
  if (conn == nullptr) return absl::ResourceExhaustedError("libpq could not allocate a connection");
  if (PQstatus(conn) != CONNECTION_OK) {
    std::string message = Trimmed(PQerrorMessage(conn));
    PQfinish(conn);
    return absl::UnavailableError(absl::StrCat("cannot connect to PostgreSQL at ", RedactUri(uri), ": ", message));
  }
  // Notices (a NOTICE for "IF NOT EXISTS" on an existing table) are not errors: keep them
  // off stderr.
  PQsetNoticeProcessor(
      conn, [](void*, const char*) {}, nullptr);
  return std::unique_ptr<Connection>(new Connection(conn));
}

Connection::~Connection() { PQfinish(conn_); }

absl::Status Connection::Exec(absl::string_view sql) {
  ++round_trips_;
  const Result result(PQexec(conn_, std::string(sql).c_str()));
  return ResultStatus(result.get(), sql.substr(0, 80));
}

const std::string& Connection::StatementName(const std::string& sql, bool* is_new) {
  auto [it, inserted] = prepared_.try_emplace(sql);
  // Numbered by a counter, not by the map's size: a name forgotten and then given again
  // would clash with one still prepared.
  if (inserted) it->second = absl::StrCat("s", ++statements_named_);
  *is_new = inserted;
  return it->second;
}

void Connection::SetValues(const Params& params) {
  values_.clear();
  lengths_.clear();
  formats_.clear();
  for (const Params::Slot& slot : params.slots_) {
    values_.push_back(slot.number >= 0 ? params.numbers_[static_cast<size_t>(slot.number)].data() : slot.value);
    lengths_.push_back(slot.length);
    formats_.push_back(1);
  }
}

void Connection::SetTypes(const Params& params) {
  types_.clear();
  for (const Params::Slot& slot : params.slots_) types_.push_back(slot.type);
}

absl::StatusOr<Result> Connection::Query(const std::string& sql, const Params& params) {
  bool is_new = false;
  const std::string name = StatementName(sql, &is_new);
  if (is_new) {
    SetTypes(params);
    ++round_trips_;
    const Result prepared(PQprepare(conn_, name.c_str(), sql.c_str(), params.size(), types_.data()));
    if (absl::Status s = ResultStatus(prepared.get(), sql.substr(0, 80)); !s.ok()) {
      prepared_.erase(sql);
      return s;
    }
  }
  SetValues(params);
  ++round_trips_;
  Result result(PQexecPrepared(conn_, name.c_str(), params.size(), values_.data(), lengths_.data(), formats_.data(),
                               /*resultFormat=*/1));
  if (absl::Status s = ResultStatus(result.get(), sql.substr(0, 80)); !s.ok()) {
    // A statement prepared on a connection that was then lost, or invalidated by a
    // schema change, is prepared again next time.
    if (!healthy() || absl::StrContains(s.message(), "does not exist")) prepared_.erase(sql);
    return s;
  }
  return result;
}

namespace {

class PostgresRow final : public sql::Row {
 public:
  PostgresRow(const Result& result, int row) : result_(result), row_(row) {}
  bool IsNull(int column) const override { return result_.IsNull(row_, column); }
  int64_t Int(int column) const override { return result_.Int(row_, column); }
  double Double(int column) const override { return result_.Double(row_, column); }
  absl::string_view Bytes(int column) const override { return result_.Bytes(row_, column); }

 private:
  const Result& result_;
  const int row_;
};

}  // namespace

const std::string& Connection::Rewritten(absl::string_view sql) {
  auto it = rewritten_.find(sql);
  if (it == rewritten_.end()) it = rewritten_.emplace(std::string(sql), sql::Rewrite(sql, '$', kPostgresNow)).first;
  return it->second;
}

void Connection::BindScratch(std::span<const sql::Value> params) {
  scratch_.Clear();
  for (const sql::Value& value : params) {
    std::visit(
        [&](const auto& v) {
          using T = std::decay_t<decltype(v)>;
          if constexpr (std::is_same_v<T, sql::Null>) {
            scratch_.Null();
          } else if constexpr (std::is_same_v<T, sql::Text>) {
            scratch_.Text(v.value);
          } else if constexpr (std::is_same_v<T, sql::Blob>) {
            scratch_.Bytes(v.value);
          } else if constexpr (std::is_same_v<T, double>) {
            scratch_.Double(v);
          } else {
            scratch_.Int(v);
          }
        },
        value);
  }
}

absl::StatusOr<int64_t> Connection::Execute(absl::string_view sql, std::span<const sql::Value> params,
                                            sql::RowCallback row) {
  const std::string& text = Rewritten(sql);
  BindScratch(params);
  RATSLAM_ASSIGN_OR_RETURN(const Result result, Query(text, scratch_));
  for (int i = 0; i < result.rows(); ++i) {
    RATSLAM_RETURN_IF_ERROR(row(PostgresRow(result, i)));
  }
  return result.affected();
}

absl::Status Connection::Queue(absl::string_view sql, std::span<const sql::Value> params, absl::string_view context) {
  if (PQpipelineStatus(conn_) == PQ_PIPELINE_OFF) {
    if (PQenterPipelineMode(conn_) != 1) {
      return absl::UnavailableError(
          absl::StrCat(context, ": cannot start a pipeline: ", Trimmed(PQerrorMessage(conn_))));
    }
    queued_count_ = 0;
    send_failure_ = absl::OkStatus();
  }
  // What libpq could not send, the server never saw: the batch has failed already.
  if (!send_failure_.ok()) return send_failure_;
  auto note = [&](const std::string& text, bool prepare) {
    if (queued_count_ == queued_.size()) queued_.emplace_back();
    Queued& q = queued_[queued_count_++];
    q.context.assign(context.data(), context.size());
    q.sql = text;
    q.prepare = prepare;
  };
  auto sent = [&](int ok) {
    if (ok != 1) send_failure_ = absl::UnavailableError(absl::StrCat(context, ": ", Trimmed(PQerrorMessage(conn_))));
    return send_failure_;
  };
  const std::string& text = Rewritten(sql);
  BindScratch(params);
  bool is_new = false;
  const std::string name = StatementName(text, &is_new);
  if (is_new) {
    SetTypes(scratch_);
    if (absl::Status s = sent(PQsendPrepare(conn_, name.c_str(), text.c_str(), scratch_.size(), types_.data()));
        !s.ok()) {
      prepared_.erase(text);
      return s;
    }
    note(text, /*prepare=*/true);
  }
  SetValues(scratch_);
  RATSLAM_RETURN_IF_ERROR(sent(PQsendQueryPrepared(conn_, name.c_str(), scratch_.size(), values_.data(),
                                                   lengths_.data(), formats_.data(), /*resultFormat=*/1)));
  note(text, /*prepare=*/false);
  return absl::OkStatus();
}

absl::Status Connection::Flush() {
  if (PQpipelineStatus(conn_) == PQ_PIPELINE_OFF) return absl::OkStatus();
  ++round_trips_;
  absl::Status first = send_failure_;
  auto fail = [&first](absl::Status s) {
    if (first.ok()) first = std::move(s);
  };
  if (PQpipelineSync(conn_) != 1)
    fail(absl::UnavailableError(absl::StrCat("ending a pipeline: ", Trimmed(PQerrorMessage(conn_)))));
  // Each queued statement's results end with a null, and the sync's own result ends the
  // pipeline; after a failure the server skips to the sync, and libpq reports each
  // statement it skipped as aborted.
  size_t next = 0;
  for (;;) {
    PGresult* const raw = PQgetResult(conn_);
    if (raw == nullptr) {
      if (PQstatus(conn_) == CONNECTION_BAD || next >= queued_count_) {
        fail(absl::UnavailableError("a pipeline's results: the connection was lost"));
        break;
      }
      ++next;
      continue;
    }
    const Result result(raw);
    const ExecStatusType status = PQresultStatus(raw);
    if (status == PGRES_PIPELINE_SYNC) break;
    if (next >= queued_count_) continue;
    const Queued& q = queued_[next];
    if (status == PGRES_PIPELINE_ABORTED) {
      if (q.prepare) prepared_.erase(q.sql);  // never prepared
      continue;
    }
    if (absl::Status s = ResultStatus(raw, q.context); !s.ok()) {
      // As in Query: a statement that did not prepare, or whose preparation is gone, is
      // prepared again next time.
      if (q.prepare || !healthy() || absl::StrContains(s.message(), "does not exist")) prepared_.erase(q.sql);
      fail(std::move(s));
    }
  }
  queued_count_ = 0;
  send_failure_ = absl::OkStatus();
  if (PQexitPipelineMode(conn_) != 1) {
    broken_ = true;
    fail(absl::InternalError(absl::StrCat("a pipeline that would not end: ", Trimmed(PQerrorMessage(conn_)))));
  }
  return first;
}

absl::StatusOr<int64_t> Connection::QueryInt(const std::string& sql, const Params& params) {
  absl::StatusOr<Result> result = Query(sql, params);
  if (!result.ok()) return result.status();
  if (result->rows() != 1 || PQnfields(result->get()) != 1 || result->IsNull(0, 0)) {
    return absl::InternalError(absl::StrCat(sql.substr(0, 80), ": expected one integer"));
  }
  return result->Int(0, 0);
}

// ---------------------------------------------------------------------------------------
// Transaction

absl::StatusOr<Transaction> Transaction::Begin(Connection& conn, absl::string_view begin) {
  if (absl::Status s = conn.Exec(begin); !s.ok()) return s;
  return Transaction(&conn);
}

Transaction::~Transaction() {
  if (conn_ != nullptr && conn_->healthy() && conn_->in_transaction()) (void)conn_->Exec("ROLLBACK");
}

absl::Status Transaction::Commit() {
  Connection* conn = std::exchange(conn_, nullptr);
  ++conn->round_trips_;
  const Result result(PQexec(conn->conn_, "COMMIT"));
  RATSLAM_RETURN_IF_ERROR(ResultStatus(result.get(), "COMMIT"));
  // A transaction that failed part way answers COMMIT with ROLLBACK, not an error.
  if (absl::string_view(PQcmdStatus(const_cast<PGresult*>(result.get()))) != "COMMIT") {
    return absl::AbortedError("the transaction was rolled back");
  }
  return absl::OkStatus();
}

}  // namespace ratslam::storage::pg
