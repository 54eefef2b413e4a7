#include "storage/map_delta.h"

#include <algorithm>
#include <cstring>

#include "core/adaptive_thresholds.h"

namespace ratslam::storage {
namespace {

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof(double)) == 0; }

}  // namespace

MapDelta::MapDelta(const Map& map)
    : templates_(map.templates().size()),
      experiences_(map.graph().size()),
      links_(static_cast<uint32_t>(map.graph().links().size())),
      places_(map.places().size()) {
  poses_.reserve(map.graph().size());
  for (const Experience& e : map.graph().experiences()) poses_.push_back({e.x, e.y, e.th});
  for (const Pose2D& p : map.solved_poses()) solved_.push_back({p.x, p.y, p.theta});
  // A fresh state needs no writing until it changes (a NULL column loads as one).
  if (map.adaptive_thresholds() != nullptr) map.adaptive_thresholds()->ToProto().AppendToString(&adaptive_written_);
}

void MapDelta::Record(uint32_t session_id, uint64_t frame, const FrameResult& result) {
  if (result.new_template) template_from_[*result.new_template] = {session_id, frame};
  if (result.new_experience) experience_from_[*result.new_experience] = {session_id, frame};
  if (result.new_place) place_from_[*result.new_place] = {session_id, frame};
}

std::optional<MapDelta::Provenance> MapDelta::template_from(uint32_t id) const {
  const auto it = template_from_.find(id);
  if (it == template_from_.end()) return std::nullopt;
  return it->second;
}

std::optional<MapDelta::Provenance> MapDelta::place_from(uint32_t id) const {
  const auto it = place_from_.find(id);
  if (it == place_from_.end()) return std::nullopt;
  return it->second;
}

std::optional<MapDelta::Provenance> MapDelta::experience_from(uint32_t id) const {
  const auto it = experience_from_.find(id);
  if (it == experience_from_.end()) return std::nullopt;
  return it->second;
}

absl::Status MapDelta::Plan(const Map& map, bool poses) {
  const auto experiences = map.graph().experiences();
  const uint32_t template_count = map.templates().size();
  const uint32_t experience_count = static_cast<uint32_t>(experiences.size());
  const uint32_t link_count = static_cast<uint32_t>(map.graph().links().size());
  const uint32_t place_count = map.places().size();
  if (template_count < templates_ || experience_count < experiences_ || link_count < links_ || place_count < places_) {
    return absl::FailedPreconditionError("the map has fewer elements than were already written; wrong map?");
  }
  moved_.clear();
  resolved_.clear();
  adaptive_changed_ = false;
  if (poses) {
    for (uint32_t id = 0; id < experiences_; ++id) {
      const Experience& e = experiences[id];
      const auto& p = poses_[id];
      if (!SameBits(e.x, p[0]) || !SameBits(e.y, p[1]) || !SameBits(e.th, p[2])) moved_.push_back(id);
    }
    const std::span<const Pose2D> solved = map.solved_poses();
    for (uint32_t id = 0; id < solved.size(); ++id) {
      const Pose2D& p = solved[id];
      if (id >= solved_.size() || !SameBits(p.x, solved_[id][0]) || !SameBits(p.y, solved_[id][1]) ||
          !SameBits(p.theta, solved_[id][2])) {
        resolved_.push_back(id);
      }
    }
    if (map.adaptive_thresholds() != nullptr) {
      adaptive_buffer_.clear();
      map.adaptive_thresholds()->ToProto().AppendToString(&adaptive_buffer_);
      adaptive_changed_ = adaptive_buffer_ != adaptive_written_;
    }
  }
  changes_map_ = template_count > templates_ || experience_count > experiences_ || link_count > links_ ||
                 place_count > places_ || !moved_.empty() || !resolved_.empty() || adaptive_changed_;
  // The map's updated_at is written at checkpoints only: rewriting the maps row with every
  // commit costs a third of a commit (an extra page in SQLite's log).
  touch_ = poses && (changes_map_ || changed_since_checkpoint_);
  return absl::OkStatus();
}

void MapDelta::Written(const Map& map) {
  const auto experiences = map.graph().experiences();
  const uint32_t experience_count = static_cast<uint32_t>(experiences.size());
  const std::span<const Pose2D> solved = map.solved_poses();
  changed_since_checkpoint_ = (changed_since_checkpoint_ || changes_map_) && !touch_;
  poses_.resize(experience_count);
  for (uint32_t id : moved_) poses_[id] = {experiences[id].x, experiences[id].y, experiences[id].th};
  solved_.resize(std::max(solved_.size(), solved.size()));
  for (uint32_t id : resolved_) solved_[id] = {solved[id].x, solved[id].y, solved[id].theta};
  for (uint32_t id = experiences_; id < experience_count; ++id) {
    poses_[id] = {experiences[id].x, experiences[id].y, experiences[id].th};
  }
  templates_ = map.templates().size();
  experiences_ = experience_count;
  links_ = static_cast<uint32_t>(map.graph().links().size());
  places_ = map.places().size();
  template_from_.clear();
  experience_from_.clear();
  place_from_.clear();
  if (adaptive_changed_) std::swap(adaptive_written_, adaptive_buffer_);
  adaptive_changed_ = false;
}

double TemplateMean(std::span<const uint8_t> cells) {
  uint64_t sum = 0;
  for (uint8_t c : cells) sum += c;
  return cells.empty() ? 0.0 : static_cast<double>(sum) / (255.0 * static_cast<double>(cells.size()));
}

}  // namespace ratslam::storage
