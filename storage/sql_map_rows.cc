#include "storage/sql_map_rows.h"

#include <array>
#include <initializer_list>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/status_macros.h"
#include "core/agent.h"
#include "core/options.h"
#include "ratslam/v1/state.pb.h"

namespace ratslam::storage::sql {
namespace {

absl::Status Ok() { return absl::OkStatus(); }

// A session's latest agent state: ?1 the map, ?2 the session, ?3 the state.
constexpr char kUpsertAgentState[] =
    "INSERT INTO agent_states (map_id, session_id, saved_at, state) VALUES (?1, ?2, {now}, ?3) ON CONFLICT (map_id, "
    "session_id) DO UPDATE SET saved_at = excluded.saved_at, state = excluded.state";

// Parses `bytes` into `message`; false when they do not parse.
template <typename Message>
bool Parse(absl::string_view bytes, Message& message) {
  return message.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()));
}

Blob AsBlob(absl::string_view bytes) {
  return Blob{std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size())};
}

// Reads the rows of `sql` (ordered by id, the id in column `id_column`) into `add`,
// DataLoss when an id is not the next one: a map's ids run densely from zero.
absl::Status ReadDense(Connection& conn, absl::string_view sql, int64_t map_id, int id_column, absl::string_view what,
                       absl::FunctionRef<absl::Status(const Row&)> add) {
  int64_t expected = 0;
  return conn
      .ForEachRow(sql, {map_id},
                  [&](const Row& row) {
                    if (const int64_t id = row.Int(id_column); id != expected) {
                      return absl::DataLossError(
                          absl::StrCat(what, " ids are not dense: ", id, " where ", expected, " was expected"));
                    }
                    ++expected;
                    return add(row);
                  })
      .status();
}

// The columns of a map's rows besides map_id, the same in every store, tables in an order
// that keeps every foreign key satisfied as they are copied.
enum class ColumnType { kInt, kDouble, kText, kBytes };
struct Column {
  const char* name;
  ColumnType type;
};
struct Table {
  const char* name;
  std::vector<Column> columns;
};
constexpr ColumnType kInt = ColumnType::kInt, kDouble = ColumnType::kDouble, kText = ColumnType::kText,
                     kBytes = ColumnType::kBytes;
const std::vector<Table>& MapTables() {
  static const auto* tables = new std::vector<Table>{
      {"sessions",
       {{"id", kInt},
        {"client_name", kText},
        {"mode", kInt},
        {"started_at", kText},
        {"ended_at", kText},
        {"closed_cleanly", kInt},
        {"frames", kInt},
        {"resumed_from", kInt},
        {"write_access", kInt}}},
      {"agent_states", {{"session_id", kInt}, {"saved_at", kText}, {"state", kBytes}}},
      {"templates",
       {{"id", kInt},
        {"width", kInt},
        {"height", kInt},
        {"mean", kDouble},
        {"cells", kBytes},
        {"pc_x", kDouble},
        {"pc_y", kDouble},
        {"pc_th", kDouble},
        {"session_id", kInt},
        {"frame", kInt}}},
      {"experiences",
       {{"id", kInt},
        {"x", kDouble},
        {"y", kDouble},
        {"th", kDouble},
        {"template_id", kInt},
        {"pc_x", kDouble},
        {"pc_y", kDouble},
        {"pc_th", kDouble},
        {"session_id", kInt},
        {"frame", kInt},
        {"solved_x", kDouble},
        {"solved_y", kDouble},
        {"solved_th", kDouble}}},
      {"links",
       {{"id", kInt},
        {"from_id", kInt},
        {"to_id", kInt},
        {"d", kDouble},
        {"heading", kDouble},
        {"facing", kDouble},
        {"dt", kDouble},
        {"kind", kInt}}},
      {"places",
       {{"id", kInt},
        {"cells", kBytes},
        {"experience_id", kInt},
        {"run", kInt},
        {"distance", kDouble},
        {"session_id", kInt},
        {"frame", kInt}}},
  };
  return *tables;
}

// One table's INSERT of several rows in one statement, in each chunk size 1, 2, 4, ...,
// kMaxChunk: a commit queues a table's new rows a chunk at a time, so that the server
// parses, binds and runs a few statements rather than one per row, and the texts (each
// prepared once per connection) stay few.
class RowsInsert {
 public:
  static constexpr int kSizes = 7;
  static constexpr uint32_t kMaxChunk = 1u << (kSizes - 1);

  // `head` is the statement up to VALUES; `row` one row's values in the dialect, with
  // parameters ?1 to ?`params`.
  RowsInsert(absl::string_view head, absl::string_view row, int params) {
    for (int k = 0; k < kSizes; ++k) {
      std::string& text = texts_[static_cast<size_t>(k)];
      text = absl::StrCat(head, " VALUES ");
      for (int r = 0; r < (1 << k); ++r) {
        if (r > 0) text += ", ";
        // Row r's ?n is the statement's ?(r * params + n).
        for (size_t i = 0; i < row.size(); ++i) {
          text.push_back(row[i]);
          if (row[i] != '?') continue;
          size_t end = i + 1;
          int n = 0;
          while (end < row.size() && row[end] >= '0' && row[end] <= '9') n = n * 10 + (row[end++] - '0');
          absl::StrAppend(&text, r * params + n);
          i = end - 1;
        }
      }
    }
  }

  // The largest chunk size up to `rows`, as a power of two.
  static int ChunkFor(uint32_t rows) {
    int k = 0;
    while (k + 1 < kSizes && (2u << k) <= rows) ++k;
    return k;
  }
  const std::string& Text(int k) const { return texts_[static_cast<size_t>(k)]; }

 private:
  std::array<std::string, kSizes> texts_;
};

// Queues `insert` for rows `first` to `end` - 1 of a table (`what` names one row in
// messages), a chunk per statement; `add(id, values)` appends row `id`'s parameters.
absl::Status QueueRows(Connection& conn, const RowsInsert& insert, uint32_t first, uint32_t end, absl::string_view what,
                       std::vector<Value>& values, absl::FunctionRef<void(uint32_t, std::vector<Value>&)> add) {
  for (uint32_t id = first; id < end;) {
    const int k = RowsInsert::ChunkFor(end - id);
    const uint32_t rows = 1u << k;
    values.clear();
    for (uint32_t i = 0; i < rows; ++i) add(id + i, values);
    RATSLAM_RETURN_IF_ERROR(conn.Queue(insert.Text(k), values,
                                       rows == 1 ? absl::StrCat("storing ", what, " ", id)
                                                 : absl::StrCat("storing ", what, "s ", id, " to ", id + rows - 1)));
    id += rows;
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::unique_ptr<Map>> LoadMapRows(Connection& conn, int64_t map_id, absl::string_view name) {
  v1::MapSnapshot snapshot;
  bool found = false;
  RATSLAM_RETURN_IF_ERROR(conn.ForEachRow("SELECT options, adaptive_thresholds FROM maps WHERE id = ?1", {map_id},
                                          [&](const Row& row) {
                                            found = true;
                                            if (!Parse(row.Bytes(0), *snapshot.mutable_options())) {
                                              return absl::DataLossError("its options do not parse");
                                            }
                                            // NULL until the first checkpoint of an adaptive map: its thresholds start
                                            // afresh.
                                            if (!row.IsNull(1) &&
                                                !Parse(row.Bytes(1), *snapshot.mutable_adaptive_thresholds())) {
                                              return absl::DataLossError("its adaptive threshold state does not parse");
                                            }
                                            return Ok();
                                          })
                              .status());
  if (!found) return absl::NotFoundError(absl::StrCat("no map named '", name, "'"));

  RATSLAM_ASSIGN_OR_RETURN(const int64_t templates,
                           conn.SelectInt("SELECT count(*) FROM templates WHERE map_id = ?1", {map_id}));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t experiences,
                           conn.SelectInt("SELECT count(*) FROM experiences WHERE map_id = ?1", {map_id}));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t links,
                           conn.SelectInt("SELECT count(*) FROM links WHERE map_id = ?1", {map_id}));
  snapshot.mutable_templates()->Reserve(static_cast<int>(templates));
  snapshot.mutable_experiences()->Reserve(static_cast<int>(experiences));
  snapshot.mutable_links()->Reserve(static_cast<int>(links));

  RATSLAM_RETURN_IF_ERROR(ReadDense(conn,
                                    "SELECT id, cells, pc_x, pc_y, pc_th FROM templates WHERE map_id = ?1 ORDER BY id",
                                    map_id, 0, "template", [&](const Row& row) {
                                      v1::TemplateRecord* t = snapshot.add_templates();
                                      t->set_id(static_cast<uint32_t>(row.Int(0)));
                                      const absl::string_view cells = row.Bytes(1);
                                      t->set_cells(cells.data(), cells.size());
                                      t->set_pc_x(row.Double(2));
                                      t->set_pc_y(row.Double(3));
                                      t->set_pc_th(row.Double(4));
                                      return Ok();
                                    }));
  RATSLAM_RETURN_IF_ERROR(ReadDense(conn,
                                    "SELECT id, x, y, th, template_id, pc_x, pc_y, pc_th, solved_x, solved_y, "
                                    "solved_th FROM experiences WHERE map_id = ?1 ORDER BY id",
                                    map_id, 0, "experience", [&](const Row& row) {
                                      RATSLAM_ASSIGN_OR_RETURN(const uint32_t template_id,
                                                               StoredId(row.Int(4), "experiences.template_id"));
                                      v1::ExperienceRecord* e = snapshot.add_experiences();
                                      e->set_id(static_cast<uint32_t>(row.Int(0)));
                                      e->set_x(row.Double(1));
                                      e->set_y(row.Double(2));
                                      e->set_th(row.Double(3));
                                      e->set_template_id(template_id);
                                      e->set_pc_x(row.Double(5));
                                      e->set_pc_y(row.Double(6));
                                      e->set_pc_th(row.Double(7));
                                      if (!row.IsNull(8)) e->set_solved_x(row.Double(8));
                                      if (!row.IsNull(9)) e->set_solved_y(row.Double(9));
                                      if (!row.IsNull(10)) e->set_solved_th(row.Double(10));
                                      return Ok();
                                    }));
  RATSLAM_RETURN_IF_ERROR(ReadDense(
      conn, "SELECT from_id, to_id, d, heading, facing, dt, kind, id FROM links WHERE map_id = ?1 ORDER BY id", map_id,
      7, "link", [&](const Row& row) {
        RATSLAM_ASSIGN_OR_RETURN(const uint32_t from, StoredId(row.Int(0), "links.from_id"));
        RATSLAM_ASSIGN_OR_RETURN(const uint32_t to, StoredId(row.Int(1), "links.to_id"));
        v1::LinkRecord* l = snapshot.add_links();
        l->set_from(from);
        l->set_to(to);
        l->set_d(row.Double(2));
        l->set_heading(row.Double(3));
        l->set_facing(row.Double(4));
        l->set_dt(row.Double(5));
        l->set_kind(row.Int(6) == v1::LINK_KIND_LOOP_CLOSURE ? v1::LINK_KIND_LOOP_CLOSURE : v1::LINK_KIND_ODOMETRY);
        return Ok();
      }));
  RATSLAM_RETURN_IF_ERROR(
      ReadDense(conn, "SELECT id, cells, experience_id, run, distance FROM places WHERE map_id = ?1 ORDER BY id",
                map_id, 0, "place", [&](const Row& row) {
                  RATSLAM_ASSIGN_OR_RETURN(const uint32_t experience, StoredId(row.Int(2), "places.experience_id"));
                  RATSLAM_ASSIGN_OR_RETURN(const uint32_t run, StoredId(row.Int(3), "places.run"));
                  v1::PlaceRecord* p = snapshot.add_places();
                  const absl::string_view cells = row.Bytes(1);
                  p->set_cells(cells.data(), cells.size());
                  p->set_experience(experience);
                  p->set_run(run);
                  p->set_distance(row.Double(4));
                  return Ok();
                }));
  absl::StatusOr<std::unique_ptr<Map>> map = Map::FromSnapshot(snapshot);
  // What the store holds should always rebuild: anything else is damage.
  if (!map.ok()) return absl::DataLossError(map.status().message());
  return map;
}

void CheckMapRows(Connection& conn, int64_t map_id, absl::string_view name, CheckReport& report) {
  auto problem = [&](absl::string_view what) { report.problems.push_back(absl::StrCat("map '", name, "': ", what)); };
  // A count, or -1 with the failure noted.
  auto count = [&](absl::string_view sql, std::initializer_list<Value> params) -> int64_t {
    absl::StatusOr<int64_t> n = conn.SelectInt(sql, params);
    if (!n.ok()) {
      problem(n.status().message());
      return -1;
    }
    return *n;
  };
  // Dense ids: as many rows as the largest id plus one (ids are unique per map).
  for (const auto& [table, first] : std::initializer_list<std::pair<const char*, int>>{
           {"templates", 0}, {"experiences", 0}, {"links", 0}, {"places", 0}, {"sessions", 1}}) {
    const int64_t gaps = count(absl::StrCat("SELECT count(*) != coalesce(max(id) + 1 - ?2, 0) OR coalesce(min(id), ?2) "
                                            "!= ?2 FROM ",
                                            table, " WHERE map_id = ?1"),
                               {map_id, int64_t{first}});
    if (gaps != 0) problem(absl::StrCat(table, " ids are not dense from ", first));
  }
  // The foreign keys say as much where the database enforces them; not every one does.
  if (const int64_t n = count("SELECT count(*) FROM experiences e LEFT JOIN templates t ON t.map_id = e.map_id AND "
                              "t.id = e.template_id WHERE e.map_id = ?1 AND t.id IS NULL",
                              {map_id});
      n > 0) {
    problem(absl::StrCat(n, " experiences refer to templates that do not exist"));
  }
  if (const int64_t n = count("SELECT count(*) FROM links l WHERE l.map_id = ?1 AND (l.from_id = l.to_id OR NOT EXISTS "
                              "(SELECT 1 FROM experiences e WHERE e.map_id = l.map_id AND e.id = l.from_id) OR NOT "
                              "EXISTS (SELECT 1 FROM experiences e WHERE e.map_id = l.map_id AND e.id = l.to_id))",
                              {map_id});
      n > 0) {
    problem(absl::StrCat(n, " links have an end that does not exist"));
  }
  if (const int64_t n = count("SELECT count(*) FROM places p WHERE p.map_id = ?1 AND NOT EXISTS (SELECT 1 FROM "
                              "experiences e WHERE e.map_id = p.map_id AND e.id = p.experience_id)",
                              {map_id});
      n > 0) {
    problem(absl::StrCat(n, " places refer to experiences that do not exist"));
  }
  RatSlamOptions options;
  bool found = false;
  bool parsed = false;
  if (absl::Status s = conn.ForEachRow("SELECT options FROM maps WHERE id = ?1", {map_id},
                                       [&](const Row& row) {
                                         found = true;
                                         parsed = Parse(row.Bytes(0), options);
                                         return Ok();
                                       })
                           .status();
      !s.ok()) {
    return problem(s.message());
  }
  if (!found) return problem("its row vanished");
  if (!parsed) return problem("options do not parse");
  if (absl::Status s = ValidateOptions(options); !s.ok()) return problem(absl::StrCat("options: ", s.message()));
  const int64_t w = options.local_view().template_x_size();
  const int64_t h = options.local_view().template_y_size();
  if (const int64_t n = count("SELECT count(*) FROM templates WHERE map_id = ?1 AND (width != ?2 OR height != ?3 OR "
                              "length(cells) != ?4)",
                              {map_id, w, h, w * h});
      n > 0) {
    problem(absl::StrCat(n, " templates are not ", w, "x", h));
  }
  if (const int64_t n = count("SELECT count(*) FROM places WHERE map_id = ?1 AND length(cells) != ?2", {map_id, w * h});
      n > 0) {
    problem(absl::StrCat(n, " place descriptors are not ", w, "x", h));
  }
  const int64_t templates = count("SELECT count(*) FROM templates WHERE map_id = ?1", {map_id});
  const int64_t experiences = count("SELECT count(*) FROM experiences WHERE map_id = ?1", {map_id});
  if (absl::Status s =
          conn.ForEachRow("SELECT session_id, state FROM agent_states WHERE map_id = ?1 ORDER BY session_id", {map_id},
                          [&](const Row& row) {
                            v1::AgentState state;
                            if (!Parse(row.Bytes(1), state)) {
                              problem(absl::StrCat("the agent state of session ", row.Int(0), " does not parse"));
                            } else if (absl::StatusOr<Agent> agent =
                                           AgentFromState(state, options, static_cast<uint32_t>(templates),
                                                          static_cast<uint32_t>(experiences));
                                       !agent.ok()) {
                              problem(absl::StrCat("the agent state of session ", row.Int(0), ": ",
                                                   agent.status().message()));
                            }
                            return Ok();
                          })
              .status();
      !s.ok()) {
    return problem(s.message());
  }
  // Finally, the map must rebuild in the engine (finite numbers, no duplicate links, ...).
  if (report.problems.empty()) {
    if (absl::StatusOr<std::unique_ptr<Map>> map = LoadMapRows(conn, map_id, name); !map.ok()) {
      problem(map.status().message());
    }
  }
}

absl::Status CheckRowCounts(Connection& conn, int64_t map_id, absl::string_view name, const Map& map) {
  std::array<int64_t, 4> counts{};
  const std::array<const char*, 4> tables = {"templates", "experiences", "links", "places"};
  for (size_t i = 0; i < tables.size(); ++i) {
    RATSLAM_ASSIGN_OR_RETURN(
        counts[i], conn.SelectInt(absl::StrCat("SELECT count(*) FROM ", tables[i], " WHERE map_id = ?1"), {map_id}));
  }
  if (counts[0] != int64_t{map.templates().size()} || counts[1] != int64_t{map.graph().size()} ||
      counts[2] != static_cast<int64_t>(map.graph().links().size()) || counts[3] != int64_t{map.places().size()}) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "map '%s' in memory (%d templates, %d experiences, %d links, %d places) is not what the store holds (%d, %d, "
        "%d, %d)",
        std::string(name), map.templates().size(), map.graph().size(), map.graph().links().size(), map.places().size(),
        counts[0], counts[1], counts[2], counts[3]));
  }
  return absl::OkStatus();
}

absl::Status WriteMapRows(Connection& conn, int64_t map_id, const MapDelta& delta, const Map& map,
                          std::span<const SessionCheckpoint> sessions, std::string& buffer) {
  const auto experiences = map.graph().experiences();
  const auto links = map.graph().links();
  const std::span<const Pose2D> solved = map.solved_poses();
  const int64_t width = map.options().local_view().template_x_size();
  const int64_t height = map.options().local_view().template_y_size();
  auto session_of = [](const std::optional<MapDelta::Provenance>& from) {
    return from ? Value(int64_t{from->session_id}) : Value(Null{});
  };
  auto frame_of = [](const std::optional<MapDelta::Provenance>& from) {
    return from ? Value(static_cast<int64_t>(from->frame)) : Value(Null{});
  };
  static const auto* const template_rows = new RowsInsert(
      "INSERT INTO templates (map_id, id, width, height, mean, cells, pc_x, pc_y, pc_th, session_id, frame)",
      "(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, CAST(?10 AS BIGINT), CAST(?11 AS BIGINT))", 11);
  static const auto* const experience_rows = new RowsInsert(
      "INSERT INTO experiences (map_id, id, x, y, th, template_id, pc_x, pc_y, pc_th, session_id, frame)",
      "(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, CAST(?10 AS BIGINT), CAST(?11 AS BIGINT))", 11);
  static const auto* const link_rows =
      new RowsInsert("INSERT INTO links (map_id, id, from_id, to_id, d, heading, facing, dt, kind)",
                     "(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)", 9);
  static const auto* const place_rows =
      new RowsInsert("INSERT INTO places (map_id, id, cells, experience_id, run, distance, session_id, frame)",
                     "(?1, ?2, ?3, ?4, ?5, ?6, CAST(?7 AS BIGINT), CAST(?8 AS BIGINT))", 8);
  std::vector<Value> values;
  values.reserve(RowsInsert::kMaxChunk * 11);
  RATSLAM_RETURN_IF_ERROR(QueueRows(conn, *template_rows, delta.first_template(), map.templates().size(), "template",
                                    values, [&](uint32_t id, std::vector<Value>& row) {
                                      const auto cells = map.templates().cells(id);
                                      const TemplateInfo& info = map.template_info(id);
                                      const auto from = delta.template_from(id);
                                      row.insert(row.end(),
                                                 {map_id, int64_t{id}, width, height, TemplateMean(cells), Blob{cells},
                                                  info.pc_x, info.pc_y, info.pc_th, session_of(from), frame_of(from)});
                                    }));
  RATSLAM_RETURN_IF_ERROR(
      QueueRows(conn, *experience_rows, delta.first_experience(), static_cast<uint32_t>(experiences.size()),
                "experience", values, [&](uint32_t id, std::vector<Value>& row) {
                  const Experience& e = experiences[id];
                  const auto from = delta.experience_from(id);
                  row.insert(row.end(), {map_id, int64_t{id}, e.x, e.y, e.th, int64_t{e.template_id}, e.pc_x, e.pc_y,
                                         e.pc_th, session_of(from), frame_of(from)});
                }));
  RATSLAM_RETURN_IF_ERROR(QueueRows(conn, *link_rows, delta.first_link(), static_cast<uint32_t>(links.size()), "link",
                                    values, [&](uint32_t id, std::vector<Value>& row) {
                                      const Link& l = links[id];
                                      const int64_t kind = l.kind == LinkKind::kLoopClosure ? v1::LINK_KIND_LOOP_CLOSURE
                                                                                            : v1::LINK_KIND_ODOMETRY;
                                      row.insert(row.end(), {map_id, int64_t{id}, int64_t{l.from}, int64_t{l.to}, l.d,
                                                             l.heading, l.facing, l.dt, kind});
                                    }));
  const PlaceIndex& places = map.places();
  RATSLAM_RETURN_IF_ERROR(QueueRows(conn, *place_rows, delta.first_place(), places.size(), "place", values,
                                    [&](uint32_t id, std::vector<Value>& row) {
                                      const Place& p = places.place(id);
                                      const auto from = delta.place_from(id);
                                      row.insert(row.end(), {map_id, int64_t{id}, Blob{places.descriptor(id)},
                                                             int64_t{p.experience}, int64_t{p.run}, p.distance,
                                                             session_of(from), frame_of(from)});
                                    }));
  for (uint32_t id : delta.moved()) {
    const Experience& e = experiences[id];
    RATSLAM_RETURN_IF_ERROR(conn.Queue("UPDATE experiences SET x = ?3, y = ?4, th = ?5 WHERE map_id = ?1 AND id = ?2",
                                       {map_id, int64_t{id}, e.x, e.y, e.th}, absl::StrCat("moving experience ", id)));
  }
  for (uint32_t id : delta.resolved()) {
    const Pose2D& p = solved[id];
    RATSLAM_RETURN_IF_ERROR(conn.Queue(
        "UPDATE experiences SET solved_x = ?3, solved_y = ?4, solved_th = ?5 WHERE map_id = ?1 AND id = ?2",
        {map_id, int64_t{id}, p.x, p.y, p.theta}, absl::StrCat("storing the solved pose of experience ", id)));
  }
  if (const std::string* adaptive = delta.adaptive()) {
    RATSLAM_RETURN_IF_ERROR(conn.Queue("UPDATE maps SET adaptive_thresholds = ?2 WHERE id = ?1",
                                       {map_id, AsBlob(*adaptive)}, "storing the adaptive thresholds"));
  }
  for (const SessionCheckpoint& session : sessions) {
    // SaveAgentState's check that the session exists reads a result, which a queued
    // statement has not: here the state's foreign key to its session is that check, and
    // fails the commit. A driver that sends the parameters as they are queued (every
    // one) lets `buffer` serve each session in turn.
    const int64_t id = session.session_id;
    RATSLAM_RETURN_IF_ERROR(conn.Queue("UPDATE sessions SET frames = ?3 WHERE map_id = ?1 AND id = ?2",
                                       {map_id, id, static_cast<int64_t>(session.state->frames())},
                                       absl::StrCat("counting the frames of session ", id)));
    buffer.clear();
    session.state->AppendToString(&buffer);
    RATSLAM_RETURN_IF_ERROR(conn.Queue(kUpsertAgentState, {map_id, id, AsBlob(buffer)},
                                       absl::StrCat("saving the agent state of session ", id)));
  }
  if (delta.touch()) {
    RATSLAM_RETURN_IF_ERROR(
        conn.Queue("UPDATE maps SET updated_at = {now} WHERE id = ?1", {map_id}, "noting the map's update"));
  }
  return absl::OkStatus();
}

absl::Status SaveAgentState(Connection& conn, int64_t map_id, uint32_t session_id, const v1::AgentState& state,
                            std::string& buffer) {
  RATSLAM_ASSIGN_OR_RETURN(const int64_t updated,
                           conn.Run("UPDATE sessions SET frames = ?3 WHERE map_id = ?1 AND id = ?2",
                                    {map_id, int64_t{session_id}, static_cast<int64_t>(state.frames())}));
  if (updated != 1) return absl::NotFoundError(absl::StrCat("no session ", session_id, " on this map"));
  buffer.clear();
  state.AppendToString(&buffer);
  return conn.Run(kUpsertAgentState, {map_id, int64_t{session_id}, AsBlob(buffer)}).status();
}

absl::StatusOr<MapStats> ReadMapStats(Connection& conn, int64_t map_id, absl::string_view name,
                                      absl::FunctionRef<absl::StatusOr<int64_t>(absl::string_view table)> table_bytes) {
  MapStats stats;
  struct Share {
    const char* table;
    uint64_t* count;
    uint64_t* bytes;
  };
  uint64_t agent_states = 0;
  const std::array<Share, 6> shares = {{{"templates", &stats.templates, &stats.template_bytes},
                                        {"experiences", &stats.experiences, &stats.graph_bytes},
                                        {"links", &stats.links, &stats.graph_bytes},
                                        {"places", &stats.places, &stats.place_bytes},
                                        {"sessions", &stats.sessions, &stats.session_bytes},
                                        {"agent_states", &agent_states, &stats.session_bytes}}};
  for (const Share& share : shares) {
    int64_t mine = 0;
    int64_t all = 0;
    RATSLAM_RETURN_IF_ERROR(
        conn.ForEachRow(absl::StrCat("SELECT count(*) FILTER (WHERE map_id = ?1), count(*) FROM ", share.table),
                        {map_id},
                        [&](const Row& row) {
                          mine = row.Int(0);
                          all = row.Int(1);
                          return Ok();
                        })
            .status());
    *share.count = static_cast<uint64_t>(mine);
    if (all == 0) continue;
    RATSLAM_ASSIGN_OR_RETURN(const int64_t bytes, table_bytes(share.table));
    *share.bytes +=
        static_cast<uint64_t>(static_cast<double>(bytes) * static_cast<double>(mine) / static_cast<double>(all));
  }
  stats.map_bytes = stats.template_bytes + stats.graph_bytes + stats.place_bytes + stats.session_bytes;
  RATSLAM_ASSIGN_OR_RETURN(
      const int64_t open,
      conn.SelectInt("SELECT count(*) FROM sessions WHERE ended_at IS NULL AND map_id = ?1", {map_id}));
  stats.open_sessions = static_cast<uint64_t>(open);
  bool found = false;
  RATSLAM_RETURN_IF_ERROR(
      conn.ForEachRow("SELECT updated_at, options, adaptive_thresholds FROM maps WHERE id = ?1", {map_id},
                      [&](const Row& row) {
                        found = true;
                        stats.last_update = std::string(row.Bytes(0));
                        return SetStoredThresholds(name, row.Bytes(1),
                                                   row.IsNull(2) ? std::nullopt : std::optional(row.Bytes(2)), stats);
                      })
          .status());
  if (!found) return absl::NotFoundError(absl::StrCat("no map named '", name, "'"));
  return stats;
}

absl::StatusOr<int64_t> CopyMapRow(Connection& from, int64_t from_id, Connection& to, absl::string_view name) {
  std::optional<int64_t> to_id;
  RATSLAM_RETURN_IF_ERROR(
      from.ForEachRow("SELECT created_at, updated_at, options, adaptive_thresholds FROM maps WHERE id = ?1", {from_id},
                      [&](const Row& m) -> absl::Status {
                        RATSLAM_ASSIGN_OR_RETURN(
                            to_id, to.SelectInt("INSERT INTO maps (name, created_at, updated_at, options, "
                                                "adaptive_thresholds) VALUES (?1, ?2, ?3, ?4, ?5) RETURNING id",
                                                {Text{name}, Text{m.Bytes(0)}, Text{m.Bytes(1)}, AsBlob(m.Bytes(2)),
                                                 m.IsNull(3) ? Value(Null{}) : Value(AsBlob(m.Bytes(3)))}));
                        return absl::OkStatus();
                      })
          .status());
  if (!to_id) return absl::NotFoundError(absl::StrCat("map '", name, "' vanished while it was copied"));
  return *to_id;
}

absl::Status CopyMapRows(Connection& from, int64_t from_id, Connection& to, int64_t to_id) {
  std::vector<Value> values;
  for (const Table& table : MapTables()) {
    std::string columns;
    std::string placeholders = "?1";
    int index = 2;
    for (const Column& c : table.columns) {
      absl::StrAppend(&columns, columns.empty() ? "" : ", ", c.name);
      // An integer that may be NULL: the dialect's typed parameter (sql.h).
      absl::StrAppend(&placeholders,
                      c.type == kInt ? absl::StrCat(", CAST(?", index, " AS BIGINT)") : absl::StrCat(", ?", index));
      ++index;
    }
    const std::string select = absl::StrCat("SELECT ", columns, " FROM ", table.name, " WHERE map_id = ?1 ORDER BY 1");
    const std::string insert =
        absl::StrCat("INSERT INTO ", table.name, " (map_id, ", columns, ") VALUES (", placeholders, ")");
    RATSLAM_RETURN_IF_ERROR(WithContext(
        from.ForEachRow(select, {from_id},
                        [&](const Row& row) {
                          values.clear();
                          values.emplace_back(to_id);
                          int col = 0;
                          for (const Column& c : table.columns) {
                            if (row.IsNull(col)) {
                              values.emplace_back(Null{});
                            } else if (c.type == kInt) {
                              values.emplace_back(row.Int(col));
                            } else if (c.type == kDouble) {
                              values.emplace_back(row.Double(col));
                            } else if (c.type == kText) {
                              values.emplace_back(Text{row.Bytes(col)});
                            } else {
                              values.emplace_back(AsBlob(row.Bytes(col)));
                            }
                            ++col;
                          }
                          return to.Execute(insert, values, [](const Row&) { return absl::OkStatus(); }).status();
                        })
            .status(),
        absl::StrCat("copying ", table.name)));
  }
  return absl::OkStatus();
}

}  // namespace ratslam::storage::sql
