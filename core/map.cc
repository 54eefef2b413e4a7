#include "core/map.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <vector>

#include "absl/strings/str_cat.h"

namespace ratslam {
namespace {

v1::LinkKind ToProto(LinkKind kind) {
  return kind == LinkKind::kLoopClosure ? v1::LINK_KIND_LOOP_CLOSURE : v1::LINK_KIND_ODOMETRY;
}

bool AllFinite(std::initializer_list<double> values) {
  for (double v : values) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

}  // namespace

absl::Status CheckPlace(const Map& map, int64_t index, size_t descriptor_size, uint32_t experience, uint32_t run,
                        double distance) {
  const PlaceIndex& places = map.places();
  if (descriptor_size != places.descriptor_size()) {
    return absl::InvalidArgumentError(absl::StrCat("place ", index, " has a descriptor of ", descriptor_size,
                                                   " cells, the map's templates have ", places.descriptor_size()));
  }
  if (experience >= map.graph().size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("place ", index, " refers to experience ", experience, ", which does not exist"));
  }
  if (run > places.run_count()) {
    return absl::InvalidArgumentError(absl::StrCat("place ", index, " is in run ", run,
                                                   " but the places before it have ", places.run_count(),
                                                   " runs; runs are numbered as they begin"));
  }
  if (!std::isfinite(distance) || distance < 0) {
    return absl::InvalidArgumentError(absl::StrCat("place ", index, " is at distance ", distance,
                                                   " along its run; distances are finite and not negative"));
  }
  if (run < places.run_count() && !(distance > places.place(places.run(run).back()).distance)) {
    return absl::InvalidArgumentError(absl::StrCat("place ", index, " is at distance ", distance, " along run ", run,
                                                   ", not after the run's previous place (",
                                                   places.place(places.run(run).back()).distance, ")"));
  }
  return absl::OkStatus();
}

Map::Map(const RatSlamOptions& options)
    : options_(options),
      matcher_(options.local_view()),
      fixed_thresholds_(ConfiguredThresholds(options.local_view())),
      templates_(options.local_view().template_x_size() * options.local_view().template_y_size()),
      places_(static_cast<size_t>(templates_.cell_count())) {
  if (UsesAdaptiveThresholds(options.local_view())) adaptive_.emplace(options.local_view());
}

absl::StatusOr<uint32_t> Map::RebuildPlaces() {
  if (graph_.size() == 0) return absl::FailedPreconditionError("the map has no experiences to rebuild places from");
  if (!places_.empty()) {
    return absl::FailedPreconditionError(absl::StrCat(
        "the map has a place index already (", places_.size(),
        " places); if it was mapped on after places existed, its older part has none, and only mapping that "
        "part again lays them"));
  }
  if (!options_.place_recognition().enabled()) {
    return absl::FailedPreconditionError(
        "the map was made with place_recognition.enabled false: it is localised by its landmarks alone");
  }
  // With a gap between the thresholds, frames in it made no experience: on Nordland such
  // maps keep one experience per 2.5-6 frames, too few for a sequence to tell places
  // apart, and their rebuilt places were confidently wrong (docs/localisation.md).
  const Thresholds thresholds = this->thresholds();
  const bool adaptive = adaptive_.has_value();
  if (ThresholdsLeaveAGap(thresholds, adaptive)) {
    return absl::FailedPreconditionError(absl::StrCat(
        "the map's thresholds leave a gap (s_m ", thresholds.recognize, ", s_c ", thresholds.create,
        adaptive ? ", adaptive" : "",
        "): the frames in it made no experience, and the few left are too sparse to rebuild places from (on "
        "Nordland such places were confidently wrong); map the route again for a place index"));
  }
  const LocalViewOptions& lv = options_.local_view();
  const PlaceDescriber describer(lv.template_x_size(), lv.template_y_size(), options_.place_recognition().patch_size());
  std::vector<uint8_t> descriptor(describer.size());
  const auto links = graph_.links();
  places_.Reserve(graph_.size());
  std::optional<uint32_t> run;
  double distance = 0;
  for (uint32_t id = 0; id < graph_.size(); ++id) {
    const Experience& e = graph_.experience(id);
    // The link that created this experience from the one before: the run goes on.
    const auto from_previous = std::find_if(e.links_to.begin(), e.links_to.end(), [&](uint32_t l) {
      return links[l].from + 1 == id && links[l].kind == LinkKind::kOdometry;
    });
    if (run && from_previous != e.links_to.end()) {
      distance += std::abs(links[*from_previous].d);
      // Distances along a run rise strictly: an experience laid where the last place is
      // adds nothing the sequence could tell apart.
      if (!(distance > places_.place(places_.run(*run).back()).distance)) continue;
    } else {
      run = places_.run_count();
      distance = 0;
    }
    describer.Describe(templates_.cells(e.template_id), descriptor);
    places_.Add(descriptor, Place{id, *run, distance});
  }
  return places_.size();
}

void Map::SolveKeptPoses() {
  // Poses move only when an experience or a link is added (relaxation follows them), and
  // the least-squares poses of the same links are the same: nothing to do.
  if (solved_poses_.size() == graph_.size() && solved_links_ == graph_.links().size()) return;
  solved_links_ = graph_.links().size();
  ExperienceGraph solved = graph_;
  solved.SolveLeastSquares();
  solved_poses_.clear();
  solved_poses_.reserve(solved.size());
  for (const Experience& e : solved.experiences()) solved_poses_.push_back({e.x, e.y, e.th});
}

void Map::ObserveView(std::span<const uint8_t> view) {
  if (adaptive_) adaptive_->Observe(matcher_, templates_, view);
}

uint32_t Map::AddTemplate(std::span<const uint8_t> cells, double pc_x, double pc_y, double pc_th) {
  const uint32_t id = templates_.Add(cells, matcher_.Bounds(cells));
  template_infos_.push_back(TemplateInfo{pc_x, pc_y, pc_th});
  first_experience_.push_back(kNoExperience);
  return id;
}

void Map::AttachExperience(uint32_t template_id, uint32_t experience_id) {
  uint32_t& first = first_experience_[template_id];
  if (first == kNoExperience) {
    first = experience_id;
    return;
  }
  auto [it, added] = more_experiences_.try_emplace(template_id);
  if (added) it->second.push_back(first);
  it->second.push_back(experience_id);
}

std::span<const uint32_t> Map::template_experiences(uint32_t id) const {
  if (first_experience_[id] == kNoExperience) return {};
  if (auto it = more_experiences_.find(id); it != more_experiences_.end()) return it->second;
  return {&first_experience_[id], 1};
}

size_t Map::template_bytes() const {
  size_t total = templates_.bytes() + template_infos_.size() * sizeof(TemplateInfo) +
                 first_experience_.capacity() * sizeof(uint32_t);
  // A slot of the hash map is a key and a vector, plus a control byte.
  total += more_experiences_.capacity() * (sizeof(uint32_t) + sizeof(std::vector<uint32_t>) + 1);
  for (const auto& [id, list] : more_experiences_) total += list.capacity() * sizeof(uint32_t);
  return total;
}

v1::MapSnapshot Map::ToSnapshot() const {
  v1::MapSnapshot snapshot;
  *snapshot.mutable_options() = options_;
  for (uint32_t id = 0; id < templates_.size(); ++id) {
    v1::TemplateRecord* t = snapshot.add_templates();
    t->set_id(id);
    const auto cells = templates_.cells(id);
    t->set_cells(cells.data(), cells.size());
    t->set_pc_x(template_infos_[id].pc_x);
    t->set_pc_y(template_infos_[id].pc_y);
    t->set_pc_th(template_infos_[id].pc_th);
  }
  const auto experiences = graph_.experiences();
  for (uint32_t id = 0; id < experiences.size(); ++id) {
    const Experience& e = experiences[id];
    v1::ExperienceRecord* r = snapshot.add_experiences();
    r->set_id(id);
    r->set_x(e.x);
    r->set_y(e.y);
    r->set_th(e.th);
    r->set_template_id(e.template_id);
    r->set_pc_x(e.pc_x);
    r->set_pc_y(e.pc_y);
    r->set_pc_th(e.pc_th);
    if (id < solved_poses_.size()) {
      r->set_solved_x(solved_poses_[id].x);
      r->set_solved_y(solved_poses_[id].y);
      r->set_solved_th(solved_poses_[id].theta);
    }
  }
  if (adaptive_) *snapshot.mutable_adaptive_thresholds() = adaptive_->ToProto();
  for (const Link& l : graph_.links()) {
    v1::LinkRecord* r = snapshot.add_links();
    r->set_from(l.from);
    r->set_to(l.to);
    r->set_d(l.d);
    r->set_heading(l.heading);
    r->set_facing(l.facing);
    r->set_dt(l.dt);
    r->set_kind(ToProto(l.kind));
  }
  for (uint32_t id = 0; id < places_.size(); ++id) {
    v1::PlaceRecord* r = snapshot.add_places();
    const auto descriptor = places_.descriptor(id);
    r->set_cells(descriptor.data(), descriptor.size());
    r->set_experience(places_.place(id).experience);
    r->set_run(places_.place(id).run);
    r->set_distance(places_.place(id).distance);
  }
  return snapshot;
}

absl::StatusOr<std::unique_ptr<Map>> Map::FromSnapshot(const v1::MapSnapshot& snapshot) {
  if (absl::Status s = ValidateOptions(snapshot.options()); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("map snapshot options: ", s.message()));
  }
  auto map = std::make_unique<Map>(snapshot.options());
  if (snapshot.has_adaptive_thresholds()) {
    if (!map->adaptive_) {
      return absl::InvalidArgumentError(
          "the snapshot has adaptive threshold state, but its options fix the thresholds");
    }
    absl::StatusOr<AdaptiveThresholds> adaptive =
        AdaptiveThresholds::FromProto(snapshot.options().local_view(), snapshot.adaptive_thresholds());
    if (!adaptive.ok()) return adaptive.status();
    map->adaptive_ = std::move(*adaptive);
  }
  map->templates_.Reserve(static_cast<uint32_t>(snapshot.templates_size()));
  map->template_infos_.reserve(static_cast<size_t>(snapshot.templates_size()));
  map->first_experience_.reserve(static_cast<size_t>(snapshot.templates_size()));
  map->graph_.Reserve(static_cast<uint32_t>(snapshot.experiences_size()), static_cast<uint32_t>(snapshot.links_size()));
  const size_t cell_count = static_cast<size_t>(map->templates_.cell_count());
  for (int i = 0; i < snapshot.templates_size(); ++i) {
    const v1::TemplateRecord& t = snapshot.templates(i);
    if (t.id() != static_cast<uint32_t>(i)) {
      return absl::InvalidArgumentError(absl::StrCat("template ", i, " has id ", t.id(), "; ids must be dense from 0"));
    }
    if (t.cells().size() != cell_count) {
      return absl::InvalidArgumentError(
          absl::StrCat("template ", i, " has ", t.cells().size(), " cells, the map's templates have ", cell_count));
    }
    if (!AllFinite({t.pc_x(), t.pc_y(), t.pc_th()})) {
      return absl::InvalidArgumentError(absl::StrCat("template ", i, " has non-finite pose-cell coordinates"));
    }
    const auto* data = reinterpret_cast<const uint8_t*>(t.cells().data());
    map->AddTemplate({data, cell_count}, t.pc_x(), t.pc_y(), t.pc_th());
  }
  for (int i = 0; i < snapshot.experiences_size(); ++i) {
    const v1::ExperienceRecord& r = snapshot.experiences(i);
    if (r.id() != static_cast<uint32_t>(i)) {
      return absl::InvalidArgumentError(
          absl::StrCat("experience ", i, " has id ", r.id(), "; ids must be dense from 0"));
    }
    if (r.template_id() >= map->templates_.size()) {
      return absl::InvalidArgumentError(
          absl::StrCat("experience ", i, " refers to template ", r.template_id(), ", which does not exist"));
    }
    if (!AllFinite({r.x(), r.y(), r.th(), r.pc_x(), r.pc_y(), r.pc_th()})) {
      return absl::InvalidArgumentError(absl::StrCat("experience ", i, " has non-finite coordinates"));
    }
    Experience e;
    e.x = r.x();
    e.y = r.y();
    e.th = r.th();
    e.template_id = r.template_id();
    e.pc_x = r.pc_x();
    e.pc_y = r.pc_y();
    e.pc_th = r.pc_th();
    map->AttachExperience(e.template_id, map->graph_.AddExperience(e));
    // Solved poses cover a prefix of the experiences: those there at the last solve.
    const int parts = r.has_solved_x() + r.has_solved_y() + r.has_solved_th();
    if (parts != 0 && (parts != 3 || static_cast<size_t>(i) != map->solved_poses_.size())) {
      return absl::InvalidArgumentError(absl::StrCat(
          "experience ", i, " has a solved pose where an earlier experience has none, or only part of one"));
    }
    if (parts == 3) {
      if (!AllFinite({r.solved_x(), r.solved_y(), r.solved_th()})) {
        return absl::InvalidArgumentError(absl::StrCat("experience ", i, " has a non-finite solved pose"));
      }
      map->solved_poses_.push_back({r.solved_x(), r.solved_y(), r.solved_th()});
    }
  }
  for (int i = 0; i < snapshot.links_size(); ++i) {
    const v1::LinkRecord& r = snapshot.links(i);
    const uint32_t n = map->graph_.size();
    if (r.from() >= n || r.to() >= n || r.from() == r.to()) {
      return absl::InvalidArgumentError(
          absl::StrCat("link ", i, " joins experiences ", r.from(), " and ", r.to(), "; both must exist and differ"));
    }
    if (!AllFinite({r.d(), r.heading(), r.facing(), r.dt()})) {
      return absl::InvalidArgumentError(absl::StrCat("link ", i, " has non-finite measurements"));
    }
    Link l;
    l.from = r.from();
    l.to = r.to();
    l.d = r.d();
    l.heading = r.heading();
    l.facing = r.facing();
    l.dt = r.dt();
    l.kind = r.kind() == v1::LINK_KIND_LOOP_CLOSURE ? LinkKind::kLoopClosure : LinkKind::kOdometry;
    if (!map->graph_.AddLink(l)) {
      return absl::InvalidArgumentError(
          absl::StrCat("link ", i, " duplicates an earlier link between ", r.from(), " and ", r.to()));
    }
  }
  map->places_.Reserve(static_cast<uint32_t>(snapshot.places_size()));
  for (int i = 0; i < snapshot.places_size(); ++i) {
    const v1::PlaceRecord& r = snapshot.places(i);
    if (absl::Status s = CheckPlace(*map, i, r.cells().size(), r.experience(), r.run(), r.distance()); !s.ok()) {
      return s;
    }
    map->places_.Add({reinterpret_cast<const uint8_t*>(r.cells().data()), r.cells().size()},
                     Place{r.experience(), r.run(), r.distance()});
  }
  return map;
}

}  // namespace ratslam
