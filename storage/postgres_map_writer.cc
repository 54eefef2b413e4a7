// The PostgreSQL store's writer: the lease on a map (an epoch every commit checks in its own
// transaction) and the commits of what a map gained.
#include "storage/postgres_map_store_internal.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/status_macros.h"
#include "core/agent.h"

namespace ratslam::storage::postgres_internal {

absl::StatusOr<std::unique_ptr<MapWriter>> PostgresMapStore::OpenWriter(absl::string_view name, const Map& map) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(pg::Transaction txn, pg::Transaction::Begin(*conn));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(*conn, name));
  std::array<int64_t, 4> counts{};
  const std::array<const char*, 4> tables = {"templates", "experiences", "links", "places"};
  Params p;
  p.Int(map_id);
  for (size_t i = 0; i < tables.size(); ++i) {
    RATSLAM_ASSIGN_OR_RETURN(counts[i],
                             conn->QueryInt(absl::StrCat("SELECT count(*) FROM ", tables[i], " WHERE map_id = $1"), p));
  }
  if (counts[0] != int64_t{map.templates().size()} || counts[1] != int64_t{map.graph().size()} ||
      counts[2] != static_cast<int64_t>(map.graph().links().size()) || counts[3] != int64_t{map.places().size()}) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "map '%s' in memory (%d templates, %d experiences, %d links, %d places) is not what the store holds (%d, "
        "%d, %d, %d)",
        std::string(name), map.templates().size(), map.graph().size(), map.graph().links().size(), map.places().size(),
        counts[0], counts[1], counts[2], counts[3]));
  }
  // Noted before the lease is taken, so that the renewer never lets go of it meanwhile.
  {
    MutexLock lock(&mu_);
    if (!writing_.insert(map_id).second) {
      return absl::FailedPreconditionError(absl::StrCat("map '", name, "' already has a writer in this process"));
    }
  }
  struct Unnote {
    PostgresMapStore* store;
    int64_t map_id;
    bool keep = false;
    ~Unnote() {
      if (keep) return;
      MutexLock lock(&store->mu_);
      store->writing_.erase(map_id);
    }
  } unnote{this, map_id};
  // Take the lease unless a live one is held, by another process or by this one.
  p.Clear();
  p.Int(map_id).Text(name_).Int(absl::ToInt64Milliseconds(lease_));
  RATSLAM_ASSIGN_OR_RETURN(
      Result taken, conn->Query("UPDATE maps SET writer_epoch = writer_epoch + 1, writer = $2, writer_expires_at = "
                                "now() + $3 * interval '1 millisecond' WHERE id = $1 AND (writer IS NULL OR "
                                "writer_expires_at <= now()) RETURNING writer_epoch",
                                p));
  if (taken.rows() == 0) {
    p.Clear();
    p.Int(map_id);
    RATSLAM_ASSIGN_OR_RETURN(
        Result holder,
        conn->Query("SELECT m.writer, to_char(m.writer_expires_at AT TIME ZONE 'UTC', "
                    "'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"'), r.address FROM maps m LEFT JOIN replicas r ON r.name = "
                    "m.writer AND r.expires_at > now() WHERE m.id = $1",
                    p));
    const bool known = holder.rows() == 1;
    // Unavailable, for a while: the lease either goes on being renewed, and then the
    // payload below says where the map is served, or it runs out (its writer died, or
    // withdrew and is letting go), and then a retry takes it over.
    absl::Status held = absl::UnavailableError(
        absl::StrCat("map '", name, "' already has a writer (", known && !holder.IsNull(0, 0) ? holder.Text(0, 0) : "?",
                     ", its lease runs to ", known && !holder.IsNull(0, 1) ? holder.Text(0, 1) : "?", "); try again"));
    // Another process's, serving it where it advertised: calls for the map go there.
    if (known && !holder.IsNull(0, 2) && holder.Text(0, 0) != name_) {
      held.SetPayload(kOwnerAddressPayload, absl::Cord(holder.Text(0, 2)));
    }
    return held;
  }
  const int64_t epoch = taken.Int(0, 0);
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  unnote.keep = true;
  return std::unique_ptr<MapWriter>(new PostgresMapWriter(this, std::string(name), map_id, epoch, map));
}

void PostgresMapStore::ReleaseWriter(int64_t map_id, int64_t epoch) {
  {
    MutexLock lock(&mu_);
    writing_.erase(map_id);
  }
  absl::StatusOr<Pool::Handle> conn = pool_.Acquire();
  if (!conn.ok()) return;  // the renewer lets go of it, or it passes by itself
  Params p;
  p.Int(map_id).Int(epoch);
  (void)(*conn)->Query("UPDATE maps SET writer = NULL, writer_expires_at = NULL WHERE id = $1 AND writer_epoch = $2",
                       p);
}

// ---------------------------------------------------------------------------------------
// Writing

PostgresMapWriter::~PostgresMapWriter() { store_->ReleaseWriter(map_id_, epoch_); }

absl::Status PostgresMapWriter::Write(const Map& map, std::span<const SessionCheckpoint> sessions, bool poses) {
  RATSLAM_RETURN_IF_ERROR(delta_.Plan(map, poses));
  if (!delta_.changes_map() && sessions.empty()) return absl::OkStatus();
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, store_->pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(pg::Transaction txn, pg::Transaction::Begin(*conn));
  // The fencing check: the lease's epoch is still ours, and FOR SHARE keeps another
  // process from taking the map (which updates this row) until this transaction ends.
  params_.Clear();
  params_.Int(map_id_);
  RATSLAM_ASSIGN_OR_RETURN(const int64_t epoch,
                           conn->QueryInt("SELECT writer_epoch FROM maps WHERE id = $1 FOR SHARE", params_));
  if (epoch != epoch_) {
    return absl::AbortedError(absl::StrCat("this process lost its lease on map '", name_, "' to another writer (epoch ",
                                           epoch, ", ours ", epoch_, "); nothing of this commit was written"));
  }
  RATSLAM_RETURN_IF_ERROR(WriteRows(*conn, map, sessions));
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  delta_.Written(map);  // only now does the database hold it
  return absl::OkStatus();
}

absl::Status PostgresMapWriter::WriteRows(Connection& conn, const Map& map,
                                          std::span<const SessionCheckpoint> sessions) {
  const auto experiences = map.graph().experiences();
  const auto links = map.graph().links();
  const std::span<const Pose2D> solved = map.solved_poses();
  const int64_t width = map.options().local_view().template_x_size();
  const int64_t height = map.options().local_view().template_y_size();
  auto run = [&](const char* sql) { return conn.Query(sql, params_).status(); };
  for (uint32_t id = delta_.first_template(); id < map.templates().size(); ++id) {
    const auto cells = map.templates().cells(id);
    const TemplateInfo& info = map.template_info(id);
    const auto from = delta_.template_from(id);
    params_.Clear();
    params_.Int(map_id_).Int(id).Int(width).Int(height).Double(TemplateMean(cells)).Bytes(cells);
    params_.Double(info.pc_x).Double(info.pc_y).Double(info.pc_th);
    if (from) {
      params_.Int(from->session_id).Int(static_cast<int64_t>(from->frame));
    } else {
      params_.Null().Null();
    }
    RATSLAM_RETURN_IF_ERROR(WithContext(run("INSERT INTO templates (map_id, id, width, height, mean, cells, pc_x, "
                                            "pc_y, pc_th, session_id, frame) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, "
                                            "$9, $10::bigint, $11::bigint)"),
                                        absl::StrCat("storing template ", id)));
  }
  for (uint32_t id = delta_.first_experience(); id < experiences.size(); ++id) {
    const Experience& e = experiences[id];
    const auto from = delta_.experience_from(id);
    params_.Clear();
    params_.Int(map_id_).Int(id).Double(e.x).Double(e.y).Double(e.th).Int(e.template_id);
    params_.Double(e.pc_x).Double(e.pc_y).Double(e.pc_th);
    if (from) {
      params_.Int(from->session_id).Int(static_cast<int64_t>(from->frame));
    } else {
      params_.Null().Null();
    }
    RATSLAM_RETURN_IF_ERROR(WithContext(run("INSERT INTO experiences (map_id, id, x, y, th, template_id, pc_x, pc_y, "
                                            "pc_th, session_id, frame) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, "
                                            "$10::bigint, $11::bigint)"),
                                        absl::StrCat("storing experience ", id)));
  }
  for (uint32_t id = delta_.first_link(); id < links.size(); ++id) {
    const Link& l = links[id];
    params_.Clear();
    params_.Int(map_id_).Int(id).Int(l.from).Int(l.to).Double(l.d).Double(l.heading).Double(l.facing).Double(l.dt);
    params_.Int(l.kind == LinkKind::kLoopClosure ? v1::LINK_KIND_LOOP_CLOSURE : v1::LINK_KIND_ODOMETRY);
    RATSLAM_RETURN_IF_ERROR(WithContext(run("INSERT INTO links (map_id, id, from_id, to_id, d, heading, facing, dt, "
                                            "kind) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)"),
                                        absl::StrCat("storing link ", id)));
  }
  const PlaceIndex& places = map.places();
  for (uint32_t id = delta_.first_place(); id < places.size(); ++id) {
    const Place& place = places.place(id);
    const auto from = delta_.place_from(id);
    params_.Clear();
    params_.Int(map_id_).Int(id).Bytes(places.descriptor(id)).Int(place.experience).Int(place.run);
    params_.Double(place.distance);
    if (from) {
      params_.Int(from->session_id).Int(static_cast<int64_t>(from->frame));
    } else {
      params_.Null().Null();
    }
    RATSLAM_RETURN_IF_ERROR(WithContext(run("INSERT INTO places (map_id, id, cells, experience_id, run, distance, "
                                            "session_id, frame) VALUES ($1, $2, $3, $4, $5, $6, $7::bigint, "
                                            "$8::bigint)"),
                                        absl::StrCat("storing place ", id)));
  }
  for (uint32_t id : delta_.moved()) {
    const Experience& e = experiences[id];
    params_.Clear();
    params_.Int(map_id_).Int(id).Double(e.x).Double(e.y).Double(e.th);
    RATSLAM_RETURN_IF_ERROR(run("UPDATE experiences SET x = $3, y = $4, th = $5 WHERE map_id = $1 AND id = $2"));
  }
  for (uint32_t id : delta_.resolved()) {
    const Pose2D& p = solved[id];
    params_.Clear();
    params_.Int(map_id_).Int(id).Double(p.x).Double(p.y).Double(p.theta);
    RATSLAM_RETURN_IF_ERROR(
        run("UPDATE experiences SET solved_x = $3, solved_y = $4, solved_th = $5 WHERE map_id = $1 AND id = $2"));
  }
  if (const std::string* adaptive = delta_.adaptive()) {
    params_.Clear();
    params_.Int(map_id_).Bytes(*adaptive);
    RATSLAM_RETURN_IF_ERROR(
        WithContext(run("UPDATE maps SET adaptive_thresholds = $2 WHERE id = $1"), "storing the adaptive thresholds"));
  }
  for (const SessionCheckpoint& session : sessions) {
    RATSLAM_RETURN_IF_ERROR(
        PostgresMapStore::SaveAgentState(conn, map_id_, session.session_id, *session.state, state_buffer_));
  }
  if (delta_.touch()) {
    params_.Clear();
    params_.Int(map_id_);
    static const std::string touch = absl::StrCat("UPDATE maps SET updated_at = ", kNow, " WHERE id = $1");
    RATSLAM_RETURN_IF_ERROR(conn.Query(touch, params_).status());
  }
  return absl::OkStatus();
}

}  // namespace ratslam::storage::postgres_internal
