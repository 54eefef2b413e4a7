// The contract of storage/sql.h, held by each driver: the same statements, in the shared
// dialect, give the same results on SQLite and on PostgreSQL.
#include <bit>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/sql.h"
#include "storage/sqlite.h"
#include "tests/postgres_server.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"
#ifdef RATSLAM_HAVE_POSTGRESQL
#include "storage/postgres.h"
#endif

namespace ratslam::storage {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;
using ::testing::MatchesRegex;
using ::testing::SizeIs;

// An OK StatusOr whose value `matcher` accepts.
MATCHER_P(IsOkAndHolds, matcher, negation ? "is not OK or holds another value" : "is OK and holds a matching value") {
  if (!arg.ok()) {
    *result_listener << "whose status is " << arg.status();
    return false;
  }
  return ::testing::ExplainMatchResult(matcher, *arg, result_listener);
}

TEST(SqlRewriteTest, NumbersParametersAndSpellsTheTime) {
  EXPECT_EQ(sql::Rewrite("SELECT ?1, ?12 FROM t WHERE at < {now}", '$', "now()"),
            "SELECT $1, $12 FROM t WHERE at < now()");
  EXPECT_EQ(sql::Rewrite("UPDATE t SET a = ?2 WHERE id = ?1", '?', "x"), "UPDATE t SET a = ?2 WHERE id = ?1");
  EXPECT_EQ(sql::Rewrite("", '$', "x"), "");
  EXPECT_EQ(sql::Rewrite("{now", '$', "x"), "{now");  // not the whole token
}

enum class Driver { kSqlite, kPostgres };

struct Row {
  int64_t id = 0;
  double d = 0;
  std::string bytes;
  std::string text;
  bool null = false;
};

class SqlDriverTest : public testing::TempDirTest, public ::testing::WithParamInterface<Driver> {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    if (GetParam() == Driver::kSqlite) {
      // `d` has no declared type, as the schema's doubles (storage/schema.cc).
      absl::StatusOr<Database> db = Database::Open(Path("driver.db"), {});
      ASSERT_THAT(db, IsOk());
      ASSERT_THAT(db->Exec("CREATE TABLE t (id INTEGER NOT NULL, d NOT NULL, b BLOB NOT NULL, s TEXT NOT NULL, "
                           "n INTEGER)"),
                  IsOk());
      sqlite_ = std::make_unique<Database>(*std::move(db));
      conn_ = sqlite_.get();
      return;
    }
#ifdef RATSLAM_HAVE_POSTGRESQL
    if (!ratslam::testing::RequirePostgres()) GTEST_SKIP() << "PostgreSQL is not installed";
    absl::StatusOr<std::unique_ptr<pg::Connection>> conn =
        pg::Connection::Open(testing::NewPostgresDatabase().uri(), pg::ConnectOptions());
    ASSERT_THAT(conn, IsOk());
    ASSERT_THAT((*conn)->Exec("CREATE TABLE t (id bigint NOT NULL, d double precision NOT NULL, b bytea NOT NULL, s "
                              "text NOT NULL, n integer)"),
                IsOk());
    postgres_ = *std::move(conn);
    conn_ = postgres_.get();
#else
    GTEST_SKIP() << "this build has no PostgreSQL driver";
#endif
  }

  absl::StatusOr<int64_t> Insert(int64_t id, double d, absl::string_view bytes, absl::string_view text,
                                 std::optional<int> n) {
    return conn_->Run(
        "INSERT INTO t (id, d, b, s, n) VALUES (?1, ?2, ?3, ?4, CAST(?5 AS BIGINT))",
        {id, d, sql::Blob{std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size())},
         sql::Text{text}, sql::Nullable(n)});
  }

  std::vector<Row> All() {
    std::vector<Row> rows;
    EXPECT_THAT(conn_
                    ->ForEachRow("SELECT id, d, b, s, n FROM t ORDER BY id", {},
                                 [&](const sql::Row& r) {
                                   rows.push_back({r.Int(0), r.Double(1), std::string(r.Bytes(2)),
                                                   std::string(r.Bytes(3)), r.IsNull(4)});
                                   return absl::OkStatus();
                                 })
                    .status(),
                IsOk());
    return rows;
  }

  sql::Connection* conn_ = nullptr;
  std::unique_ptr<Database> sqlite_;
#ifdef RATSLAM_HAVE_POSTGRESQL
  std::unique_ptr<pg::Connection> postgres_;
#endif
};

TEST_P(SqlDriverTest, ValuesComeBackAsTheyWentIn) {
  // Not a NaN: SQLite binds one as NULL (the maps hold finite numbers only).
  const double largest = std::numeric_limits<double>::max();
  const std::string bytes("\x00\x01\xff", 3);
  ASSERT_THAT(Insert(1, -0.0, bytes, "héllo", std::nullopt), IsOk());
  ASSERT_THAT(Insert(2, largest, "", "", 7), IsOk());
  ASSERT_THAT(Insert(3, std::numeric_limits<double>::denorm_min(), "x", "'; DROP TABLE t; --", -1), IsOk());
  const std::vector<Row> rows = All();
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(std::bit_cast<uint64_t>(rows[0].d), std::bit_cast<uint64_t>(-0.0));
  EXPECT_EQ(rows[0].bytes, bytes);
  EXPECT_EQ(rows[0].text, "héllo");
  EXPECT_TRUE(rows[0].null);
  EXPECT_EQ(rows[1].d, largest);
  EXPECT_FALSE(rows[1].null);
  EXPECT_EQ(rows[2].d, std::numeric_limits<double>::denorm_min());
  EXPECT_EQ(rows[2].text, "'; DROP TABLE t; --");
  EXPECT_THAT(conn_->SelectInt("SELECT count(*) FROM t WHERE n IS NULL"), IsOkAndHolds(1));
}

TEST_P(SqlDriverTest, SaysHowManyRowsAStatementTouched) {
  ASSERT_THAT(Insert(1, 1, "", "a", 1), IsOkAndHolds(1));
  ASSERT_THAT(Insert(2, 2, "", "a", 1), IsOkAndHolds(1));
  EXPECT_THAT(conn_->Run("UPDATE t SET n = ?2 WHERE s = ?1", {sql::Text{"a"}, int64_t{5}}), IsOkAndHolds(2));
  EXPECT_THAT(conn_->Run("DELETE FROM t WHERE id = ?1", {int64_t{9}}), IsOkAndHolds(0));
  // The statements are kept prepared: the same text again, other values.
  EXPECT_THAT(conn_->Run("UPDATE t SET n = ?2 WHERE s = ?1", {sql::Text{"b"}, int64_t{5}}), IsOkAndHolds(0));
}

TEST_P(SqlDriverTest, ComparisonsReadAsIntegersAndTheTimeAsTheStoresFormat) {
  EXPECT_THAT(conn_->SelectInt("SELECT 1 = 1"), IsOkAndHolds(1));
  EXPECT_THAT(conn_->SelectInt("SELECT 2 < ?1", {int64_t{1}}), IsOkAndHolds(0));
  std::string now;
  ASSERT_THAT(conn_
                  ->ForEachRow("SELECT {now}", {},
                               [&](const sql::Row& r) {
                                 now = std::string(r.Bytes(0));
                                 return absl::OkStatus();
                               })
                  .status(),
              IsOk());
  EXPECT_THAT(now, MatchesRegex("[0-9]{4}-[0-9]{2}-[0-9]{2}T[0-9]{2}:[0-9]{2}:[0-9]{2}\\.[0-9]{3}Z"));
}

TEST_P(SqlDriverTest, ErrorsStopTheRowsAndLeaveTheStatementReusable) {
  for (int64_t id = 1; id <= 3; ++id) ASSERT_THAT(Insert(id, 0, "", "", 0), IsOk());
  int seen = 0;
  const char* const select = "SELECT id FROM t WHERE id >= ?1 ORDER BY id";
  EXPECT_THAT(conn_
                  ->ForEachRow(select, {int64_t{1}},
                               [&](const sql::Row&) {
                                 ++seen;
                                 return absl::DataLossError("enough");
                               })
                  .status(),
              StatusIs(absl::StatusCode::kDataLoss, "enough"));
  EXPECT_EQ(seen, 1);
  seen = 0;
  EXPECT_THAT(conn_->ForEachRow(select, {int64_t{2}},
                                [&](const sql::Row&) {
                                  ++seen;
                                  return absl::OkStatus();
                                }),
              IsOk());
  EXPECT_EQ(seen, 2);
  EXPECT_THAT(conn_->SelectInt("SELECT id FROM t WHERE id > 10"),
              StatusIs(absl::StatusCode::kInternal, HasSubstr("no row")));
  EXPECT_THAT(conn_->SelectInt("SELECT id FROM t"), StatusIs(absl::StatusCode::kInternal, HasSubstr("one integer")));
  EXPECT_FALSE(conn_->Run("SELECT nonsense FROM nowhere").ok());
}

// A batch in a transaction stops at its first failure, whichever driver runs it (at once
// or in a pipeline): nothing of it stays once the transaction is rolled back, and the
// connection runs statements again, queued or not.
TEST_P(SqlDriverTest, AQueuedBatchStopsAtItsFirstFailureAndLeavesTheConnectionUsable) {
  static constexpr uint8_t kByte[] = {7};
  auto queue_inserts = [&](int64_t first, int64_t last, int64_t failing) -> absl::Status {
    RATSLAM_RETURN_IF_ERROR(conn_->Queue("BEGIN", {}, "BEGIN"));
    for (int64_t id = first; id <= last; ++id) {
      // NULL where `s` may not be.
      RATSLAM_RETURN_IF_ERROR(
          conn_->Queue("INSERT INTO t (id, d, b, s, n) VALUES (?1, 0, ?2, ?3, 0)",
                       {id, sql::Blob{kByte}, id == failing ? sql::Value(sql::Null{}) : sql::Value(sql::Text{"x"})},
                       absl::StrCat("inserting ", id)));
    }
    return conn_->Queue("COMMIT", {}, "COMMIT");
  };
  absl::Status queued = queue_inserts(1, 6, 3);
  const absl::Status flushed = conn_->Flush();
  const absl::Status failed = queued.ok() ? flushed : queued;
  EXPECT_FALSE(failed.ok());
  EXPECT_THAT(failed.message(), HasSubstr("inserting 3: "));
  EXPECT_THAT(conn_->Run("ROLLBACK"), IsOk());
  EXPECT_THAT(All(), SizeIs(0));

  // The same statements again, all good: prepared in the failed batch or not, they run.
  EXPECT_THAT(queue_inserts(1, 6, 0), IsOk());
  EXPECT_THAT(conn_->Flush(), IsOk());
  EXPECT_THAT(All(), SizeIs(6));
  EXPECT_THAT(conn_->Flush(), IsOk());  // nothing queued
}

#ifdef RATSLAM_HAVE_POSTGRESQL
// On PostgreSQL a batch is one round trip however long, the first preparation of its
// statements included; a statement on its own is one (two the first time: PREPARE).
TEST_P(SqlDriverTest, OnPostgresqlABatchIsOneRoundTrip) {
  static constexpr uint8_t kByte[] = {7};
  if (GetParam() != Driver::kPostgres) GTEST_SKIP() << "round trips are PostgreSQL's";
  for (int batch = 0; batch < 2; ++batch) {
    const int64_t before = postgres_->round_trips();
    ASSERT_THAT(conn_->Queue("BEGIN", {}, "BEGIN"), IsOk());
    for (int64_t id = 0; id < 100; ++id) {
      ASSERT_THAT(conn_->Queue("INSERT INTO t (id, d, b, s) VALUES (?1 + ?2, ?3, ?4, ?5)",
                               {id, int64_t{batch * 100}, 0.5, sql::Blob{kByte}, sql::Text{std::string(1000, 'x')}},
                               "inserting"),
                  IsOk());
    }
    ASSERT_THAT(conn_->Queue("COMMIT", {}, "COMMIT"), IsOk());
    ASSERT_THAT(conn_->Flush(), IsOk());
    EXPECT_EQ(postgres_->round_trips() - before, 1);
  }
  const int64_t before = postgres_->round_trips();
  EXPECT_THAT(conn_->SelectInt("SELECT count(*) FROM t"), IsOkAndHolds(200));
  EXPECT_EQ(postgres_->round_trips() - before, 2);
}
#endif

INSTANTIATE_TEST_SUITE_P(Drivers, SqlDriverTest, ::testing::Values(Driver::kSqlite, Driver::kPostgres),
                         [](const ::testing::TestParamInfo<Driver>& param) {
                           return param.param == Driver::kSqlite ? "Sqlite" : "Postgres";
                         });

}  // namespace
}  // namespace ratslam::storage
