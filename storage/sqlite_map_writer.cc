// The SQLite store's writer: each commit writes what a map gained since the last one, in
// one transaction; a checkpoint adds the poses that moved and the sessions' agent states.
#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "storage/map_delta.h"
#include "storage/sqlite.h"
#include "storage/sqlite_map_store_internal.h"

namespace ratslam::storage::sqlite_internal {

SqliteMapWriter::SqliteMapWriter(SqliteMapStore* store, int64_t map_id, const Map& map)
    : store_(store), map_id_(map_id), delta_(map) {}

SqliteMapWriter::~SqliteMapWriter() { store_->ReleaseWriter(map_id_); }

void SqliteMapWriter::Record(uint32_t session_id, uint64_t frame, const FrameResult& result) {
  delta_.Record(session_id, frame, result);
}

absl::Status SqliteMapWriter::Commit(const Map& map) { return Write(map, {}, false); }

absl::Status SqliteMapWriter::Checkpoint(const Map& map, std::span<const SessionCheckpoint> sessions) {
  return Write(map, sessions, true);
}

absl::Status SqliteMapWriter::SaveStates(const Map& map, std::span<const SessionCheckpoint> sessions) {
  return Write(map, sessions, false);
}

absl::Status SqliteMapWriter::Write(const Map& map, std::span<const SessionCheckpoint> sessions, bool poses) {
  RATSLAM_RETURN_IF_ERROR(delta_.Plan(map, poses));
  if (!delta_.changes_map() && sessions.empty()) return absl::OkStatus();
  const auto experiences = map.graph().experiences();
  const auto links = map.graph().links();
  const std::span<const Pose2D> solved = map.solved_poses();

  MutexLock lock(&store_->mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(store_->db_));
  SqliteMapStore::WriteStatements& sql = store_->write_;
  const int64_t map_id = map_id_;
  const int width = map.options().local_view().template_x_size();
  const int height = map.options().local_view().template_y_size();
  for (uint32_t id = delta_.first_template(); id < map.templates().size(); ++id) {
    const auto cells = map.templates().cells(id);
    const TemplateInfo& info = map.template_info(id);
    Statement& s = sql.insert_template;
    s.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, int64_t{width}).Bind(4, int64_t{height});
    s.Bind(5, TemplateMean(cells)).BindBlob(6, cells).Bind(7, info.pc_x).Bind(8, info.pc_y).Bind(9, info.pc_th);
    if (const auto from = delta_.template_from(id)) {
      s.Bind(10, static_cast<int64_t>(from->session_id)).Bind(11, static_cast<int64_t>(from->frame));
    }
    RATSLAM_RETURN_IF_ERROR(WithContext(s.Run(), absl::StrCat("storing template ", id)));
  }
  for (uint32_t id = delta_.first_experience(); id < experiences.size(); ++id) {
    const Experience& e = experiences[id];
    Statement& s = sql.insert_experience;
    s.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, e.x).Bind(4, e.y).Bind(5, e.th);
    s.Bind(6, static_cast<int64_t>(e.template_id)).Bind(7, e.pc_x).Bind(8, e.pc_y).Bind(9, e.pc_th);
    if (const auto from = delta_.experience_from(id)) {
      s.Bind(10, static_cast<int64_t>(from->session_id)).Bind(11, static_cast<int64_t>(from->frame));
    }
    RATSLAM_RETURN_IF_ERROR(WithContext(s.Run(), absl::StrCat("storing experience ", id)));
  }
  for (uint32_t id = delta_.first_link(); id < links.size(); ++id) {
    const Link& l = links[id];
    Statement& s = sql.insert_link;
    s.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, static_cast<int64_t>(l.from));
    s.Bind(4, static_cast<int64_t>(l.to)).Bind(5, l.d).Bind(6, l.heading).Bind(7, l.facing).Bind(8, l.dt);
    s.Bind(9, int64_t{l.kind == LinkKind::kLoopClosure ? v1::LINK_KIND_LOOP_CLOSURE : v1::LINK_KIND_ODOMETRY});
    RATSLAM_RETURN_IF_ERROR(WithContext(s.Run(), absl::StrCat("storing link ", id)));
  }
  const PlaceIndex& places = map.places();
  for (uint32_t id = delta_.first_place(); id < places.size(); ++id) {
    const Place& p = places.place(id);
    Statement& s = sql.insert_place;
    s.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).BindBlob(3, places.descriptor(id));
    s.Bind(4, static_cast<int64_t>(p.experience)).Bind(5, static_cast<int64_t>(p.run)).Bind(6, p.distance);
    if (const auto from = delta_.place_from(id)) {
      s.Bind(7, static_cast<int64_t>(from->session_id)).Bind(8, static_cast<int64_t>(from->frame));
    }
    RATSLAM_RETURN_IF_ERROR(WithContext(s.Run(), absl::StrCat("storing place ", id)));
  }
  for (uint32_t id : delta_.moved()) {
    const Experience& e = experiences[id];
    sql.update_pose.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, e.x).Bind(4, e.y).Bind(5, e.th);
    RATSLAM_RETURN_IF_ERROR(sql.update_pose.Run());
  }
  for (uint32_t id : delta_.resolved()) {
    const Pose2D& p = solved[id];
    sql.update_solved.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, p.x).Bind(4, p.y).Bind(5, p.theta);
    RATSLAM_RETURN_IF_ERROR(sql.update_solved.Run());
  }
  if (const std::string* adaptive = delta_.adaptive()) {
    sql.update_adaptive.Bind(1, map_id).BindBlob(2, absl::string_view(*adaptive));
    RATSLAM_RETURN_IF_ERROR(WithContext(sql.update_adaptive.Run(), "storing the adaptive thresholds"));
  }
  for (const SessionCheckpoint& session : sessions) {
    RATSLAM_RETURN_IF_ERROR(store_->SaveAgentStateLocked(map_id, session.session_id, *session.state));
  }
  if (delta_.touch()) {
    sql.touch_map.Bind(1, map_id);
    RATSLAM_RETURN_IF_ERROR(sql.touch_map.Run());
  }
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  delta_.Written(map);  // only now does the database hold it
  return absl::OkStatus();
}

}  // namespace ratslam::storage::sqlite_internal
