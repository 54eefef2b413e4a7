// The SQLite store's writer: each commit writes what a map gained since the last one, in
// one transaction; a checkpoint adds the poses that moved and the sessions' agent states.
#include <algorithm>
#include <array>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "core/adaptive_thresholds.h"
#include "storage/sqlite.h"
#include "storage/sqlite_map_store_internal.h"

namespace ratslam::storage::sqlite_internal {
namespace {

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof(double)) == 0; }

}  // namespace

SqliteMapWriter::SqliteMapWriter(SqliteMapStore* store, int64_t map_id, const Map& map)
    : store_(store),
      map_id_(map_id),
      templates_(map.templates().size()),
      experiences_(map.graph().size()),
      links_(static_cast<uint32_t>(map.graph().links().size())) {
  poses_.reserve(map.graph().size());
  for (const Experience& e : map.graph().experiences()) poses_.push_back({e.x, e.y, e.th});
  for (const Pose2D& p : map.solved_poses()) solved_.push_back({p.x, p.y, p.theta});
  // A map given to OpenWriter holds what the store holds; a fresh state needs no writing
  // until it changes (a NULL column loads as one).
  if (map.adaptive_thresholds() != nullptr) map.adaptive_thresholds()->ToProto().AppendToString(&adaptive_written_);
}

SqliteMapWriter::~SqliteMapWriter() { store_->ReleaseWriter(map_id_); }

void SqliteMapWriter::Record(uint32_t session_id, uint64_t frame, const FrameResult& result) {
  if (result.new_template) template_from_[*result.new_template] = {session_id, frame};
  if (result.new_experience) experience_from_[*result.new_experience] = {session_id, frame};
}

absl::Status SqliteMapWriter::Commit(const Map& map) { return Write(map, {}, false); }

absl::Status SqliteMapWriter::Checkpoint(const Map& map, std::span<const SessionCheckpoint> sessions) {
  return Write(map, sessions, true);
}

absl::Status SqliteMapWriter::Write(const Map& map, std::span<const SessionCheckpoint> sessions, bool poses) {
  const uint32_t template_count = map.templates().size();
  const auto experiences = map.graph().experiences();
  const auto links = map.graph().links();
  const uint32_t experience_count = static_cast<uint32_t>(experiences.size());
  const uint32_t link_count = static_cast<uint32_t>(links.size());
  if (template_count < templates_ || experience_count < experiences_ || link_count < links_) {
    return absl::FailedPreconditionError("the map has fewer elements than were already written; wrong map?");
  }
  moved_.clear();
  resolved_.clear();
  const std::span<const Pose2D> solved = map.solved_poses();
  if (poses) {
    for (uint32_t id = 0; id < experiences_; ++id) {
      const Experience& e = experiences[id];
      const auto& p = poses_[id];
      if (!SameBits(e.x, p[0]) || !SameBits(e.y, p[1]) || !SameBits(e.th, p[2])) moved_.push_back(id);
    }
    for (uint32_t id = 0; id < solved.size(); ++id) {
      const Pose2D& p = solved[id];
      if (id >= solved_.size() || !SameBits(p.x, solved_[id][0]) || !SameBits(p.y, solved_[id][1]) ||
          !SameBits(p.theta, solved_[id][2])) {
        resolved_.push_back(id);
      }
    }
  }
  bool adaptive_changed = false;
  if (poses && map.adaptive_thresholds() != nullptr) {
    adaptive_buffer_.clear();
    map.adaptive_thresholds()->ToProto().AppendToString(&adaptive_buffer_);
    adaptive_changed = adaptive_buffer_ != adaptive_written_;
  }
  const bool changes_map = template_count > templates_ || experience_count > experiences_ || link_count > links_ ||
                           !moved_.empty() || !resolved_.empty() || adaptive_changed;
  if (!changes_map && sessions.empty()) return absl::OkStatus();

  MutexLock lock(&store_->mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(store_->db_));
  SqliteMapStore::WriteStatements& sql = store_->write_;
  const int64_t map_id = map_id_;
  const int width = map.options().local_view().template_x_size();
  const int height = map.options().local_view().template_y_size();
  for (uint32_t id = templates_; id < template_count; ++id) {
    const auto cells = map.templates().cells(id);
    uint64_t sum = 0;
    for (uint8_t c : cells) sum += c;
    const TemplateInfo& info = map.template_info(id);
    Statement& s = sql.insert_template;
    s.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, int64_t{width}).Bind(4, int64_t{height});
    s.Bind(5, cells.empty() ? 0.0 : static_cast<double>(sum) / (255.0 * static_cast<double>(cells.size())));
    s.BindBlob(6, cells).Bind(7, info.pc_x).Bind(8, info.pc_y).Bind(9, info.pc_th);
    if (auto it = template_from_.find(id); it != template_from_.end()) {
      s.Bind(10, static_cast<int64_t>(it->second.session_id)).Bind(11, static_cast<int64_t>(it->second.frame));
    }
    RATSLAM_RETURN_IF_ERROR(WithContext(s.Run(), absl::StrCat("storing template ", id)));
  }
  for (uint32_t id = experiences_; id < experience_count; ++id) {
    const Experience& e = experiences[id];
    Statement& s = sql.insert_experience;
    s.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, e.x).Bind(4, e.y).Bind(5, e.th);
    s.Bind(6, static_cast<int64_t>(e.template_id)).Bind(7, e.pc_x).Bind(8, e.pc_y).Bind(9, e.pc_th);
    if (auto it = experience_from_.find(id); it != experience_from_.end()) {
      s.Bind(10, static_cast<int64_t>(it->second.session_id)).Bind(11, static_cast<int64_t>(it->second.frame));
    }
    RATSLAM_RETURN_IF_ERROR(WithContext(s.Run(), absl::StrCat("storing experience ", id)));
  }
  for (uint32_t id = links_; id < link_count; ++id) {
    const Link& l = links[id];
    Statement& s = sql.insert_link;
    s.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, static_cast<int64_t>(l.from));
    s.Bind(4, static_cast<int64_t>(l.to)).Bind(5, l.d).Bind(6, l.heading).Bind(7, l.facing).Bind(8, l.dt);
    s.Bind(9, int64_t{l.kind == LinkKind::kLoopClosure ? v1::LINK_KIND_LOOP_CLOSURE : v1::LINK_KIND_ODOMETRY});
    RATSLAM_RETURN_IF_ERROR(WithContext(s.Run(), absl::StrCat("storing link ", id)));
  }
  for (uint32_t id : moved_) {
    const Experience& e = experiences[id];
    sql.update_pose.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, e.x).Bind(4, e.y).Bind(5, e.th);
    RATSLAM_RETURN_IF_ERROR(sql.update_pose.Run());
  }
  for (uint32_t id : resolved_) {
    const Pose2D& p = solved[id];
    sql.update_solved.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, p.x).Bind(4, p.y).Bind(5, p.theta);
    RATSLAM_RETURN_IF_ERROR(sql.update_solved.Run());
  }
  if (adaptive_changed) {
    sql.update_adaptive.Bind(1, map_id).BindBlob(2, absl::string_view(adaptive_buffer_));
    RATSLAM_RETURN_IF_ERROR(WithContext(sql.update_adaptive.Run(), "storing the adaptive thresholds"));
  }
  for (const SessionCheckpoint& session : sessions) {
    RATSLAM_RETURN_IF_ERROR(store_->SaveAgentStateLocked(map_id, session.session_id, *session.state));
  }
  // The map's updated_at is written at checkpoints only: rewriting the maps row with every
  // commit costs a third of a commit (an extra page in the log).
  const bool touch = poses && (changes_map || changed_since_checkpoint_);
  if (touch) {
    sql.touch_map.Bind(1, map_id);
    RATSLAM_RETURN_IF_ERROR(sql.touch_map.Run());
  }
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  changed_since_checkpoint_ = (changed_since_checkpoint_ || changes_map) && !touch;

  // Only now does the database hold it.
  poses_.resize(experience_count);
  for (uint32_t id : moved_) poses_[id] = {experiences[id].x, experiences[id].y, experiences[id].th};
  solved_.resize(std::max(solved_.size(), solved.size()));
  for (uint32_t id : resolved_) solved_[id] = {solved[id].x, solved[id].y, solved[id].theta};
  for (uint32_t id = experiences_; id < experience_count; ++id) {
    poses_[id] = {experiences[id].x, experiences[id].y, experiences[id].th};
  }
  templates_ = template_count;
  experiences_ = experience_count;
  links_ = link_count;
  template_from_.clear();
  experience_from_.clear();
  if (adaptive_changed) std::swap(adaptive_written_, adaptive_buffer_);
  return absl::OkStatus();
}

}  // namespace ratslam::storage::sqlite_internal
