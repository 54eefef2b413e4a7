#include "storage/schema.h"

#include <array>
#include <string>
#include <tuple>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace ratslam::storage {
namespace {

// Columns holding doubles have no declared type on purpose: a column with REAL affinity
// stores an integral double as an integer and so turns -0.0 into 0, and a resumed run
// must continue bit-exactly (atan2 of -0.0 and of 0 differ). Untyped columns keep the
// 8-byte IEEE value as given.
//
// Ids are dense per map from 0, never reused. Sessions are numbered per map from 1, so a
// map's rows copy to another database by replacing map_id alone.
constexpr absl::string_view kVersion1 = R"sql(
CREATE TABLE maps (
  id          INTEGER PRIMARY KEY,
  name        TEXT NOT NULL UNIQUE,
  created_at  TEXT NOT NULL,           -- ISO 8601, UTC
  options     BLOB NOT NULL            -- ratslam.v1.RatSlamOptions, serialized
);
CREATE TABLE sessions (
  map_id          INTEGER NOT NULL REFERENCES maps(id),
  id              INTEGER NOT NULL,
  client_name     TEXT NOT NULL,
  mode            INTEGER NOT NULL,    -- 1 mapping, 2 localisation
  started_at      TEXT NOT NULL,
  ended_at        TEXT,
  closed_cleanly  INTEGER NOT NULL DEFAULT 0,
  frames          INTEGER NOT NULL DEFAULT 0,
  PRIMARY KEY (map_id, id)
);
CREATE TABLE templates (
  map_id      INTEGER NOT NULL REFERENCES maps(id),
  id          INTEGER NOT NULL,
  width       INTEGER NOT NULL,
  height      INTEGER NOT NULL,
  mean,                                -- mean intensity in [0, 1]
  cells       BLOB NOT NULL,           -- width * height levels 0..255, row-major
  pc_x, pc_y, pc_th,                   -- pose-cell peak at creation, cells
  session_id  INTEGER,                 -- the session and frame (0-based) that created it
  frame       INTEGER,
  PRIMARY KEY (map_id, id),
  FOREIGN KEY (map_id, session_id) REFERENCES sessions(map_id, id)
);
CREATE TABLE experiences (
  map_id       INTEGER NOT NULL REFERENCES maps(id),
  id           INTEGER NOT NULL,
  x, y, th,                            -- metres, radians; experience-map frame
  template_id  INTEGER NOT NULL,
  pc_x, pc_y, pc_th,
  session_id   INTEGER,
  frame        INTEGER,
  PRIMARY KEY (map_id, id),
  FOREIGN KEY (map_id, template_id) REFERENCES templates(map_id, id),
  FOREIGN KEY (map_id, session_id) REFERENCES sessions(map_id, id)
);
CREATE INDEX experiences_by_template ON experiences (map_id, template_id);
CREATE TABLE links (
  map_id   INTEGER NOT NULL REFERENCES maps(id),
  id       INTEGER NOT NULL,           -- creation order: relaxation visits links in it
  from_id  INTEGER NOT NULL,
  to_id    INTEGER NOT NULL,
  d, heading, facing, dt,              -- metres, radians, radians, seconds
  kind     INTEGER NOT NULL,           -- 1 odometry, 2 loop closure
  PRIMARY KEY (map_id, id),
  FOREIGN KEY (map_id, from_id) REFERENCES experiences(map_id, id),
  FOREIGN KEY (map_id, to_id) REFERENCES experiences(map_id, id)
);
CREATE INDEX links_from ON links (map_id, from_id);
CREATE INDEX links_to ON links (map_id, to_id);
)sql";

// Version 2: sessions can be resumed (the agent state saved at each checkpoint and at
// close), maps record when they last changed, and a session records the one it resumed.
constexpr absl::string_view kVersion2 = R"sql(
CREATE TABLE agent_states (
  map_id      INTEGER NOT NULL,
  session_id  INTEGER NOT NULL,
  saved_at    TEXT NOT NULL,
  state       BLOB NOT NULL,           -- ratslam.v1.AgentState, serialized
  PRIMARY KEY (map_id, session_id),
  FOREIGN KEY (map_id, session_id) REFERENCES sessions(map_id, id)
);
ALTER TABLE maps ADD COLUMN updated_at TEXT;
UPDATE maps SET updated_at = created_at;
ALTER TABLE sessions ADD COLUMN resumed_from INTEGER;
)sql";

// Version 3: a map whose thresholds are adaptive keeps their state, and every map the
// least-squares poses of its graph as of the last session end or export (the map as
// kept; x, y, th stay the engine's own). Both are written at checkpoints, as poses are.
constexpr absl::string_view kVersion3 = R"sql(
ALTER TABLE maps ADD COLUMN adaptive_thresholds BLOB;  -- ratslam.v1.AdaptiveThresholdState; NULL for fixed ones
ALTER TABLE experiences ADD COLUMN solved_x;
ALTER TABLE experiences ADD COLUMN solved_y;
ALTER TABLE experiences ADD COLUMN solved_th;
)sql";

// Version 4: a session records whether it was opened with write access, so that a client
// holding only the read-only token cannot change what a read-write client resumes from.
// Earlier localisation sessions may have been read-only: counted as such.
constexpr absl::string_view kVersion4 = R"sql(
ALTER TABLE sessions ADD COLUMN write_access INTEGER NOT NULL DEFAULT 1;
UPDATE sessions SET write_access = 0 WHERE mode = 2;
)sql";

// Version 5: the place index (core/place_index.h), one row per place a mapping session
// laid: its descriptor (a patch-normalised view), the experience it was at, its run and
// how far along the run. Maps mapped before have none: they load with an empty index and
// localise by their landmarks alone until mapped on (ratslam-map info says so).
constexpr absl::string_view kVersion5 = R"sql(
CREATE TABLE places (
  map_id         INTEGER NOT NULL REFERENCES maps(id),
  id             INTEGER NOT NULL,
  cells          BLOB NOT NULL,        -- template_x_size * template_y_size descriptor levels 0..255
  experience_id  INTEGER NOT NULL,
  run            INTEGER NOT NULL,     -- places of one run follow one mapping session
  distance,                            -- metres of odometry along its run
  session_id     INTEGER,              -- the session and frame (0-based) that laid it
  frame          INTEGER,
  PRIMARY KEY (map_id, id),
  FOREIGN KEY (map_id, experience_id) REFERENCES experiences(map_id, id),
  FOREIGN KEY (map_id, session_id) REFERENCES sessions(map_id, id)
);
)sql";

constexpr std::array<absl::string_view, kSchemaVersion> kMigrations = {kVersion1, kVersion2, kVersion3, kVersion4,
                                                                       kVersion5};

using SchemaRow = std::tuple<std::string, std::string, std::string, std::string>;  // type, name, table, sql

absl::StatusOr<std::vector<SchemaRow>> SchemaRows(const Database& db, absl::string_view schema) {
  absl::StatusOr<Statement> stmt = db.Prepare(absl::StrCat("SELECT type, name, tbl_name, coalesce(sql, '') FROM ",
                                                           schema, ".sqlite_schema ORDER BY type, name"));
  if (!stmt.ok()) return stmt.status();
  std::vector<SchemaRow> rows;
  for (;;) {
    absl::StatusOr<bool> row = stmt->Step();
    if (!row.ok()) return row.status();
    if (!*row) return rows;
    rows.emplace_back(stmt->Text(0), stmt->Text(1), stmt->Text(2), stmt->Text(3));
  }
}

// The schema PrepareSchema gives a new database, read back as SQLite keeps it.
const std::vector<SchemaRow>& CurrentSchema() {
  static const std::vector<SchemaRow>* rows = [] {
    auto* out = new std::vector<SchemaRow>();
    absl::StatusOr<Database> db = Database::Open(":memory:", {});
    if (db.ok() && PrepareSchema(*db, false).ok()) {
      if (absl::StatusOr<std::vector<SchemaRow>> read = SchemaRows(*db, "main"); read.ok()) *out = std::move(*read);
    }
    return out;
  }();
  return *rows;
}

}  // namespace

std::span<const absl::string_view> Migrations() { return kMigrations; }

absl::Status CheckSchemaIsExactlyOurs(const Database& db, absl::string_view schema) {
  absl::StatusOr<std::vector<SchemaRow>> rows = SchemaRows(db, schema);
  if (!rows.ok())
    return absl::InvalidArgumentError(absl::StrCat("its schema does not read: ", rows.status().message()));
  const std::vector<SchemaRow>& ours = CurrentSchema();
  if (ours.empty()) return absl::InternalError("this build's own schema does not read back");
  for (const SchemaRow& row : *rows) {
    if (std::get<0>(row) != "table" && std::get<0>(row) != "index") {
      return absl::InvalidArgumentError(absl::StrCat("it holds a ", std::get<0>(row), " ('",
                                                     absl::CHexEscape(std::get<1>(row).substr(0, 64)),
                                                     "'); a map database has tables and indexes only"));
    }
  }
  if (*rows != ours) {
    for (size_t i = 0; i < std::max(rows->size(), ours.size()); ++i) {
      if (i >= rows->size() || i >= ours.size() || (*rows)[i] != ours[i]) {
        const SchemaRow& differs = i < rows->size() ? (*rows)[i] : ours[i];
        return absl::InvalidArgumentError(absl::StrCat("its schema is not a map database's: ", std::get<0>(differs),
                                                       " '", absl::CHexEscape(std::get<1>(differs).substr(0, 64)), "' ",
                                                       i < rows->size() ? "differs" : "is missing"));
      }
    }
  }
  return absl::OkStatus();
}

absl::Status PrepareSchema(Database& db, bool read_only) {
  // Reading the header is the first access to the file: a file that is not SQLite at all
  // fails here (DataLoss, "file is not a database").
  absl::StatusOr<int64_t> application_id = db.QueryInt("PRAGMA application_id");
  if (!application_id.ok()) return application_id.status();
  absl::StatusOr<int64_t> version = db.QueryInt("PRAGMA user_version");
  if (!version.ok()) return version.status();
  absl::StatusOr<int64_t> tables = db.QueryInt("SELECT count(*) FROM sqlite_schema");
  if (!tables.ok()) return tables.status();

  if (*application_id != kApplicationId) {
    if (*application_id != 0 || *tables != 0) {
      return absl::FailedPreconditionError(
          absl::StrFormat("not a RatSLAM map database (application_id 0x%08x, %d schema objects); refusing to touch it",
                          static_cast<uint32_t>(*application_id), *tables));
    }
    if (read_only) return absl::FailedPreconditionError("the database is empty and was opened read-only");
  }
  if (*version > kSchemaVersion) {
    return absl::FailedPreconditionError(absl::StrCat("the database has schema version ", *version,
                                                      ", newer than this build's ", kSchemaVersion,
                                                      "; use a newer ratslam"));
  }
  if (*version == kSchemaVersion) return absl::OkStatus();
  if (read_only) {
    return absl::FailedPreconditionError(absl::StrCat("the database has schema version ", *version,
                                                      " and needs migrating to ", kSchemaVersion,
                                                      ", which a read-only open cannot do"));
  }

  absl::StatusOr<Transaction> txn = Transaction::Begin(db);
  if (!txn.ok()) return txn.status();
  // Another process may have migrated while this one waited for the write lock.
  version = db.QueryInt("PRAGMA user_version");
  if (!version.ok()) return version.status();
  if (*version >= kSchemaVersion) return txn->Commit();
  for (int64_t v = *version; v < kSchemaVersion; ++v) {
    if (absl::Status s = db.Exec(kMigrations[static_cast<size_t>(v)]); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat("migrating to schema version ", v + 1, ": ", s.message()));
    }
  }
  if (absl::Status s =
          db.Exec(absl::StrCat("PRAGMA application_id = ", kApplicationId, "; PRAGMA user_version = ", kSchemaVersion));
      !s.ok()) {
    return s;
  }
  return txn->Commit();
}

}  // namespace ratslam::storage
