// The engine without the simulator or pictures from files: options, snapshots and agent
// states that do not fit are refused, and a loop of views made here runs frame by frame.
// The engine on realistic frames is tests/eval/engine_sim_test.cc (the simulated loop, in
// eval_tests) and tests/core/real_images_test.cc (a KITTI clip, in core_image_tests).
#include "core/engine.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <memory>
#include <random>
#include <span>
#include <utility>
#include <vector>

#include "core/angles.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/engine_run.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

using ::ratslam::testing::EngineRun;
using ::ratslam::testing::IsOk;
using ::ratslam::testing::RestoredThroughBytes;
using ::ratslam::testing::StartEngineRun;
using ::ratslam::testing::StatusIs;
using ::ratslam::testing::StepFrames;
using ::testing::HasSubstr;

// Frames made here, with neither the simulator nor files: `places` places around a circle,
// each with a view of its own (seeded noise), driven `laps` times at a steady speed and
// turn rate with exact odometry, so that every lap after the first sees the first lap's
// views again. Enough to run the engine frame by frame in core_tests; how well it maps is
// for the simulated loop (tests/eval/engine_sim_test.cc).
class SyntheticLoop {
 public:
  static constexpr int kWidth = 64;
  static constexpr int kHeight = 24;
  static constexpr double kSecondsPerFrame = 0.2;

  // Laps after the first see their views with uniform noise of up to +-revisit_noise grey
  // levels, as a revisit sees its place again.
  SyntheticLoop(int places, int frames_per_place, int laps, int revisit_noise = 0)
      : frames_per_place_(frames_per_place), frames_(static_cast<size_t>(places * frames_per_place * laps)) {
    std::mt19937 rng(7);
    views_.resize(static_cast<size_t>(places));
    for (std::vector<uint8_t>& view : views_) {
      view.resize(static_cast<size_t>(kWidth * kHeight));
      for (uint8_t& v : view) v = static_cast<uint8_t>(rng() % 256);
    }
    if (revisit_noise > 0) {
      std::uniform_int_distribution<int> noise(-revisit_noise, revisit_noise);
      for (int lap = 1; lap < laps; ++lap) {
        for (const std::vector<uint8_t>& view : views_) {
          std::vector<uint8_t>& noisy = noisy_views_.emplace_back(view);
          for (uint8_t& v : noisy) v = static_cast<uint8_t>(std::clamp(v + noise(rng), 0, 255));
        }
      }
    }
    // One lap around the circle at 1 m/s.
    turn_rate_ = kTwoPi / (places * frames_per_place * kSecondsPerFrame);
  }

  size_t size() const { return frames_; }
  size_t lap_frames() const { return views_.size() * static_cast<size_t>(frames_per_place_); }

  Frame Get(size_t i) const {
    const size_t place = i / static_cast<size_t>(frames_per_place_);
    const size_t lap = place / views_.size();
    const std::vector<uint8_t>& view =
        lap > 0 && !noisy_views_.empty() ? noisy_views_[place - views_.size()] : views_[place % views_.size()];
    Frame f;
    f.timestamp = kSecondsPerFrame * static_cast<double>(i);
    f.image = ImageView{view.data(), kWidth, kHeight, kWidth, PixelFormat::kGray8};
    f.odometry = Odometry{1.0, turn_rate_};
    return f;
  }

  static RatSlamOptions Options() {
    RatSlamOptions o;
    o.mutable_local_view()->set_template_x_size(32);
    o.mutable_local_view()->set_template_y_size(12);
    o.mutable_local_view()->set_vt_shift_match(2);
    return o;
  }

  // Two thresholds far apart: a revisit's noisy views fall in the gap, where no landmark
  // recognises them and only the place index's sequences can.
  static RatSlamOptions GapOptions() {
    RatSlamOptions o = Options();
    o.mutable_local_view()->set_vt_threshold_mode(LocalViewOptions::VT_THRESHOLDS_FIXED);
    o.mutable_local_view()->set_vt_create_threshold(0.1);
    o.mutable_local_view()->set_vt_recognize_threshold(0.02);
    return o;
  }

 private:
  int frames_per_place_;
  size_t frames_;
  double turn_rate_;
  std::vector<std::vector<uint8_t>> views_;
  std::vector<std::vector<uint8_t>> noisy_views_;  // laps 1, 2, ... one after the other
};

void ExpectSameFrames(const std::vector<FrameResult>& a, const std::vector<FrameResult>& b, size_t first) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].landmark.kind, b[i].landmark.kind) << first + i;
    EXPECT_EQ(a[i].landmark.id, b[i].landmark.id) << first + i;
    EXPECT_EQ(a[i].action, b[i].action) << first + i;
    EXPECT_EQ(a[i].experience_id, b[i].experience_id) << first + i;
    EXPECT_EQ(a[i].pose.x, b[i].pose.x) << first + i;  // bit-identical, not merely close
    EXPECT_EQ(a[i].pose.y, b[i].pose.y) << first + i;
    EXPECT_EQ(a[i].pose.theta, b[i].pose.theta) << first + i;
  }
}

// Each place's view makes one template on the first lap and is recognised on every lap
// after it; the same frames give the same map, bit for bit.
TEST(EngineSyntheticLoopTest, LaterLapsRecogniseTheFirstLapsViewsAndRunsRepeat) {
  const SyntheticLoop loop(/*places=*/20, /*frames_per_place=*/5, /*laps=*/3);
  EngineRun a = StartEngineRun(SyntheticLoop::Options()), b = StartEngineRun(SyntheticLoop::Options());
  StepFrames(a, loop, 0, loop.size());
  StepFrames(b, loop, 0, loop.size());
  EXPECT_EQ(a.map->templates().size(), 20u);
  size_t matched = 0, closures = 0;
  for (size_t i = loop.lap_frames(); i < loop.size(); ++i) {
    EXPECT_NE(a.results[i].landmark.kind, LandmarkKind::kCreated) << i;
    matched += a.results[i].landmark.kind == LandmarkKind::kMatched;
    closures += a.results[i].loop_closure;
  }
  EXPECT_EQ(matched, loop.size() - loop.lap_frames());
  EXPECT_GT(closures, 0u);
  ExpectSameFrames(a.results, b.results, 0);
  EXPECT_EQ(a.map->ToSnapshot().SerializeAsString(), b.map->ToSnapshot().SerializeAsString());
}

// A run exported mid-way, through bytes, and restored continues as if never stopped.
TEST(EngineSyntheticLoopTest, ARestoredRunContinuesIdentically) {
  const SyntheticLoop loop(20, 5, 3);
  EngineRun whole = StartEngineRun(SyntheticLoop::Options());
  StepFrames(whole, loop, 0, loop.size());
  const size_t cut = loop.lap_frames() + 37;
  EngineRun first = StartEngineRun(SyntheticLoop::Options());
  StepFrames(first, loop, 0, cut);
  EngineRun resumed = RestoredThroughBytes(first);
  StepFrames(resumed, loop, cut, loop.size());
  const std::vector<FrameResult> after_cut(whole.results.begin() + static_cast<std::ptrdiff_t>(cut),
                                           whole.results.end());
  ExpectSameFrames(after_cut, resumed.results, cut);
  EXPECT_EQ(whole.map->ToSnapshot().SerializeAsString(), resumed.map->ToSnapshot().SerializeAsString());
  EXPECT_EQ(AgentToState(whole.agent).SerializeAsString(), AgentToState(resumed.agent).SerializeAsString());
}

TEST(EngineCreateTest, InvalidOptionsAreRefusedWithTheKey) {
  RatSlamOptions o;
  o.mutable_pose_cells()->set_pc_dim_xy(-1);
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(o);
  ASSERT_FALSE(engine.ok());
  EXPECT_THAT(engine.status().message(), HasSubstr("pose_cells.pc_dim_xy"));
}

// A template's experiences are kept inline while it has one, and as a list once it has
// more: every template reads back its own in creation order, before and after a snapshot.
TEST(MapTest, EachTemplateListsItsExperiencesInCreationOrder) {
  RatSlamOptions options;
  options.mutable_local_view()->set_template_x_size(4);
  options.mutable_local_view()->set_template_y_size(1);
  options.mutable_local_view()->set_vt_shift_match(0);
  Map map(options);
  const std::vector<uint8_t> cells = {1, 2, 3, 4};
  for (int i = 0; i < 4; ++i) map.AddTemplate(cells, i, 0, 0);
  // Template 0 gets none, 1 one, 2 three, 3 two, interleaved.
  const std::vector<std::vector<uint32_t>> expected = {{}, {1}, {0, 3, 5}, {2, 4}};
  for (uint32_t template_id : {2u, 1u, 3u, 2u, 3u, 2u}) {
    Experience e;
    e.template_id = template_id;
    map.AttachExperience(template_id, map.mutable_graph().AddExperience(e));
  }
  auto lists = [](const Map& m) {
    std::vector<std::vector<uint32_t>> out;
    for (uint32_t id = 0; id < m.templates().size(); ++id) {
      const std::span<const uint32_t> list = m.template_experiences(id);
      out.emplace_back(list.begin(), list.end());
    }
    return out;
  };
  EXPECT_EQ(lists(map), expected);
  absl::StatusOr<std::unique_ptr<Map>> restored = Map::FromSnapshot(map.ToSnapshot());
  ASSERT_THAT(restored, IsOk());
  EXPECT_EQ(lists(**restored), expected);
}

TEST(MapSnapshotTest, InconsistentSnapshotsAreRejected) {
  RatSlamOptions options;
  options.mutable_local_view()->set_template_x_size(4);
  options.mutable_local_view()->set_template_y_size(1);
  options.mutable_local_view()->set_vt_shift_match(0);
  v1::MapSnapshot good;
  *good.mutable_options() = options;
  auto* t = good.add_templates();
  t->set_id(0);
  t->set_cells(std::string(4, '\x10'));
  for (uint32_t id : {0u, 1u}) {
    auto* e = good.add_experiences();
    e->set_id(id);
    e->set_template_id(0);
  }
  auto* l = good.add_links();
  l->set_from(0);
  l->set_to(1);
  ASSERT_TRUE(Map::FromSnapshot(good).ok());

  auto expect_bad = [](const v1::MapSnapshot& s, const char* what) {
    absl::StatusOr<std::unique_ptr<Map>> map = Map::FromSnapshot(s);
    ASSERT_FALSE(map.ok()) << what;
    EXPECT_THAT(map, StatusIs(absl::StatusCode::kInvalidArgument));
    EXPECT_THAT(map.status().message(), HasSubstr(what));
  };
  v1::MapSnapshot s = good;
  s.mutable_templates(0)->set_cells("abc");
  expect_bad(s, "has 3 cells");
  s = good;
  s.mutable_experiences(1)->set_template_id(9);
  expect_bad(s, "refers to template 9");
  s = good;
  s.mutable_links(0)->set_to(5);
  expect_bad(s, "link 0 joins experiences 0 and 5");
  s = good;
  s.mutable_experiences(1)->set_id(7);
  expect_bad(s, "ids must be dense");
  s = good;
  *s.add_links() = s.links(0);
  expect_bad(s, "duplicates");
  s = good;
  s.mutable_experiences(0)->set_x(NAN);
  expect_bad(s, "non-finite");
  s = good;
  *s.mutable_adaptive_thresholds() = AdaptiveThresholds([] {
                                       LocalViewOptions lv;
                                       lv.set_vt_threshold_mode(LocalViewOptions::VT_THRESHOLDS_ADAPTIVE);
                                       return lv;
                                     }())
                                         .ToProto();
  expect_bad(s, "its options fix the thresholds");
  s.mutable_options()->mutable_local_view()->set_vt_threshold_mode(LocalViewOptions::VT_THRESHOLDS_ADAPTIVE);
  ASSERT_TRUE(Map::FromSnapshot(s).ok());
  s = good;
  s.mutable_experiences(1)->set_solved_x(1);
  s.mutable_experiences(1)->set_solved_y(1);
  s.mutable_experiences(1)->set_solved_th(0);
  expect_bad(s, "has a solved pose where an earlier experience has none");
  s.mutable_experiences(0)->set_solved_x(0);
  expect_bad(s, "or only part of one");
  s.mutable_experiences(0)->set_solved_y(0);
  s.mutable_experiences(0)->set_solved_th(NAN);
  expect_bad(s, "non-finite solved pose");
  s.mutable_experiences(0)->set_solved_th(0);
  ASSERT_TRUE(Map::FromSnapshot(s).ok());
  s = good;
  *s.mutable_adaptive_thresholds() = AdaptiveThresholds([] {
                                       LocalViewOptions lv;
                                       lv.set_vt_threshold_mode(LocalViewOptions::VT_THRESHOLDS_ADAPTIVE);
                                       return lv;
                                     }())
                                         .ToProto();
  s.mutable_options()->mutable_local_view()->set_vt_threshold_mode(LocalViewOptions::VT_THRESHOLDS_ADAPTIVE);
  s.mutable_adaptive_thresholds()->set_first_bin(5000);
  s.mutable_adaptive_thresholds()->add_histogram(1);
  expect_bad(s, "histogram bins");
  s = good;
  s.mutable_options()->mutable_local_view()->set_template_x_size(0);
  expect_bad(s, "local_view.template_x_size");
}

TEST(AgentStateTest, StatesThatDoNotFitTheMapAreRejected) {
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(RatSlamOptions());
  ASSERT_TRUE(engine.ok());
  Agent agent = (*engine)->NewAgent();
  agent.cursor.current = 3;
  v1::AgentState state = AgentToState(agent);
  EXPECT_TRUE(AgentFromState(state, (*engine)->options(), 0, 4).ok());
  EXPECT_THAT(AgentFromState(state, (*engine)->options(), 0, 3).status().message(), HasSubstr("current experience"));
  RatSlamOptions other;
  other.mutable_pose_cells()->set_pc_dim_xy(30);
  EXPECT_THAT(AgentFromState(state, other, 0, 4).status().message(), HasSubstr("pose cells are 21x21x36"));
  v1::AgentState bad = state;
  bad.add_pc_active_index(0);  // indices must ascend; the centre cell is already listed
  bad.add_pc_active_value(0.5);
  EXPECT_FALSE(AgentFromState(bad, (*engine)->options(), 0, 4).ok());
  v1::AgentState nan_profile = state;
  nan_profile.add_vo_vrot_profile(NAN);
  EXPECT_THAT(AgentFromState(nan_profile, (*engine)->options(), 0, 4).status().message(), HasSubstr("profiles"));
  v1::AgentState decays = state;
  decays.add_decays()->set_template_id(2);  // the map has no templates
  EXPECT_THAT(AgentFromState(decays, (*engine)->options(), 0, 4).status().message(), HasSubstr("decays"));
  v1::AgentState runs = state;
  runs.set_place_run(5);
  runs.add_earlier_place_runs(1);
  runs.add_earlier_place_runs(3);
  EXPECT_TRUE(AgentFromState(runs, (*engine)->options(), 0, 4).ok());
  for (const uint32_t wrong : {3u, 2u, 5u, 9u}) {  // repeated, descending, the current run, beyond it
    v1::AgentState bad_runs = runs;
    bad_runs.add_earlier_place_runs(wrong);
    EXPECT_THAT(AgentFromState(bad_runs, (*engine)->options(), 0, 4).status().message(),
                HasSubstr("earlier place runs"))
        << wrong;
  }
  runs.clear_place_run();
  EXPECT_FALSE(AgentFromState(runs, (*engine)->options(), 0, 4).ok()) << "earlier runs without a current one";
}

}  // namespace
}  // namespace ratslam

namespace ratslam {
namespace {

// Every mapping frame with a view that moved lays a place, whatever the landmark rule
// did with it; a robot standing still lays none.
TEST(EnginePlacesTest, MappingLaysAPlaceForEveryFrameThatMovedAndNoneStandingStill) {
  const SyntheticLoop loop(20, 5, 1);
  EngineRun run = StartEngineRun(SyntheticLoop::Options());
  StepFrames(run, loop, 0, loop.size());
  EXPECT_EQ(run.map->places().size(), loop.size());
  EXPECT_EQ(run.map->places().run_count(), 1u);
  for (uint32_t id = 0; id < run.map->places().size(); ++id) {
    EXPECT_EQ(run.map->places().place(id).experience, *run.results[id].experience_id) << id;
    EXPECT_NEAR(run.map->places().place(id).distance, 0.2 * id, 1e-9) << id;  // 1 m/s, 0.2 s a frame
  }
  Frame still = loop.Get(loop.size() - 1);
  still.odometry = Odometry{0, 0};
  for (int k = 1; k <= 3; ++k) {
    still.timestamp += 0.2;
    FrameResult r;
    ASSERT_THAT(run.engine->Step(*run.map, run.agent, still, &r), IsOk());
    EXPECT_FALSE(r.new_place);
  }
  EXPECT_EQ(run.map->places().size(), loop.size());

  RatSlamOptions spaced = SyntheticLoop::Options();
  spaced.mutable_place_recognition()->set_place_spacing_m(1.0);
  EngineRun sparse = StartEngineRun(spaced);
  StepFrames(sparse, loop, 0, loop.size());
  EXPECT_EQ(sparse.map->places().size(), loop.size() / 5);

  RatSlamOptions off = SyntheticLoop::Options();
  off.mutable_place_recognition()->set_enabled(false);
  EngineRun none = StartEngineRun(off);
  StepFrames(none, loop, 0, loop.size());
  EXPECT_EQ(none.map->places().size(), 0u);
}

// A second drive localised against the first lap: once its sequence is long enough it is
// localised at the right place and its cursor is moved there; the map is not touched.
TEST(EnginePlacesTest, ALocalisationSessionFindsItsPlaceAndIsMovedThere) {
  const SyntheticLoop loop(/*places=*/40, /*frames_per_place=*/2, /*laps=*/2);
  EngineRun run = StartEngineRun(SyntheticLoop::Options());
  StepFrames(run, loop, 0, loop.lap_frames());
  const std::string before = run.map->ToSnapshot().SerializeAsString();
  Agent agent = run.engine->NewAgent();
  const size_t start = loop.lap_frames() + 21;  // the second lap, a quarter of the way round
  const int length = run.engine->options().place_recognition().sequence_length();
  FrameResult r;
  for (size_t i = start; i < start + static_cast<size_t>(length) + 5; ++i) {
    ASSERT_THAT(run.engine->Localize(*run.map, agent, loop.Get(i), &r), IsOk()) << i;
    ASSERT_TRUE(r.place) << i;
  }
  // Staying localised does not keep moving it back to its experience: it is moved at most
  // once (here the landmarks take it there first), then dead-reckons on.
  {
    Agent again = run.engine->NewAgent();
    int moves = 0;
    FrameResult q;
    for (size_t i = start; i < start + 3 * static_cast<size_t>(length); ++i) {
      ASSERT_THAT(run.engine->Localize(*run.map, again, loop.Get(i), &q), IsOk()) << i;
      moves += q.relocalised;
    }
    EXPECT_LE(moves, 1);
  }
  EXPECT_EQ(r.place->status, PlaceStatus::kLocalised) << r.place->confidence;
  const uint32_t expected = static_cast<uint32_t>((start + length + 4) % loop.lap_frames());
  // The frames of one place show the same view: either of them is right.
  EXPECT_LE(std::abs(static_cast<int>(r.place->place) - static_cast<int>(expected)), 1) << r.place->place;
  EXPECT_EQ(r.experience_id, run.map->places().place(r.place->place).experience);
  EXPECT_EQ(run.map->ToSnapshot().SerializeAsString(), before);
}

// Two thresholds far apart leave every view of the second lap in the gap: no landmark
// recognises the revisit, and without sequences no loop closes. The place index's
// sequences close it, at the experience the first lap made there; a long drive that never
// comes back closes none.
TEST(EnginePlacesTest, ASequenceClosesALoopTheLandmarksLeaveInTheGap) {
  RatSlamOptions options = SyntheticLoop::GapOptions();
  // 200 views 0.2 m apart: a 40 m lap, longer than loop_min_travel_m.
  const SyntheticLoop loop(/*places=*/200, /*frames_per_place=*/1, /*laps=*/2, /*revisit_noise=*/60);
  const size_t lap = loop.lap_frames();

  RatSlamOptions without = options;
  without.mutable_place_recognition()->set_close_loops(false);
  EngineRun landmarks_only = StartEngineRun(without);
  StepFrames(landmarks_only, loop, 0, loop.size());
  for (size_t i = lap; i < loop.size(); ++i) {
    ASSERT_EQ(landmarks_only.results[i].landmark.kind, LandmarkKind::kNone) << i << ": not in the gap";
    EXPECT_FALSE(landmarks_only.results[i].loop_closure) << i;
    EXPECT_FALSE(landmarks_only.results[i].revisit) << i;
  }

  EngineRun run = StartEngineRun(options);
  StepFrames(run, loop, 0, loop.size());
  size_t closures = 0, first = loop.size();
  for (size_t i = 0; i < loop.size(); ++i) {
    const FrameResult& r = run.results[i];
    if (!r.place_closure) continue;
    ++closures;
    first = std::min(first, i);
    ASSERT_GE(i, lap) << "the first lap closed a loop";
    EXPECT_TRUE(r.loop_closure) << i;
    EXPECT_EQ(r.action, ExperienceAction::kLinked) << i;
    // Closed at the experience the first lap made where this frame is.
    const uint32_t place = r.revisit->place;
    EXPECT_LE(std::abs(static_cast<int>(place) - static_cast<int>(i - lap)), 1) << i;
    EXPECT_EQ(r.experience_id, run.map->places().place(place).experience) << i;
    const Link& link = run.map->graph().links()[*r.new_link];
    EXPECT_EQ(link.to, *r.experience_id);
  }
  EXPECT_GE(closures, 1u);
  // Once history and streak are long enough: sequence_length frames, then
  // loop_closure_frames more.
  const PlaceRecognitionOptions& o = run.engine->options().place_recognition();
  EXPECT_LE(first, lap + static_cast<size_t>(o.sequence_length() + o.loop_closure_frames() + 5));

  const SyntheticLoop long_drive(/*places=*/400, 1, /*laps=*/1);
  EngineRun no_revisit = StartEngineRun(options);
  StepFrames(no_revisit, long_drive, 0, long_drive.size());
  for (size_t i = 0; i < long_drive.size(); ++i) EXPECT_FALSE(no_revisit.results[i].place_closure) << i;
}

// With places_where_recognised off, a route driven again lays places only until its
// sequence recognises the earlier drive, so the index grows with new ground and not with
// the distance driven; the run pauses there and the next place begins a new one, whose
// session still does not recognise its own recent places. On (the default), every frame
// lays one.
TEST(EnginePlacesTest, ARouteDrivenAgainLaysNoPlacesWhereTheSequenceRecognisesIt) {
  RatSlamOptions options = SyntheticLoop::GapOptions();
  // A 40 m lap, longer than loop_min_travel_m, four times.
  const SyntheticLoop loop(/*places=*/200, /*frames_per_place=*/1, /*laps=*/4, /*revisit_noise=*/60);
  const size_t lap = loop.lap_frames();
  const PlaceRecognitionOptions& o = options.place_recognition();

  ASSERT_TRUE(options.place_recognition().places_where_recognised());
  EngineRun all = StartEngineRun(options);
  StepFrames(all, loop, 0, loop.size());
  EXPECT_EQ(all.map->places().size(), loop.size());
  EXPECT_EQ(all.map->places().run_count(), 1u);

  RatSlamOptions new_ground = options;
  new_ground.mutable_place_recognition()->set_places_where_recognised(false);
  EngineRun run = StartEngineRun(new_ground);
  StepFrames(run, loop, 0, loop.size());
  const PlaceIndex& places = run.map->places();
  size_t closures = 0, laid_late = 0;
  for (size_t i = 0; i < loop.size(); ++i) {
    const FrameResult& r = run.results[i];
    closures += r.place_closure;
    if (i < lap) {
      EXPECT_TRUE(r.new_place) << i << ": the first lap is new ground";
    } else if (i >= lap + static_cast<size_t>(o.sequence_length() + o.loop_closure_frames()) && r.new_place) {
      ++laid_late;
    }
    // A session never recognises a place it laid within loop_min_travel_m, in any run.
    if (r.revisit && std::isfinite(r.revisit->score) && r.revisit->place < places.size()) {
      const Place& p = places.place(r.revisit->place);
      EXPECT_GT(0.2 * static_cast<double>(i) - p.distance, o.loop_min_travel_m()) << i;
    }
  }
  EXPECT_GE(closures, 1u) << "the sequence closes the loop the landmarks leave in the gap";
  EXPECT_GT(places.run_count(), 1u) << "a run that paused goes on as a new one";
  // Three laps that could have laid 600 places lay a few at the seams, where a sequence
  // spans the end of one run and the start of the next.
  EXPECT_LT(laid_late, lap / 4);
  EXPECT_LT(places.size(), lap + lap / 2);
  std::printf("places: %u of %zu frames, %u runs; %zu laid after the revisits were recognised\n", places.size(),
              loop.size(), places.run_count(), laid_late);
  // The maps themselves agree: the places left out are ones no closure needed.
  EXPECT_EQ(run.map->graph().size(), all.map->graph().size());

  // A closure onto any of the session's runs must pass the drift guard. With the gyro 3%
  // off, the map is about 3 m from where a lap began when the sequence recognises it:
  // within the default's 30% of the 40 m driven since, not within 1%, in the run the
  // session lays or in those it laid before.
  struct Drifting {
    const SyntheticLoop& loop;
    size_t size() const { return loop.size(); }
    Frame Get(size_t i) const {
      Frame f = loop.Get(i);
      f.odometry->v_rot *= 1.03;
      return f;
    }
  };
  auto drive_drifting = [&](double max_drift) {
    RatSlamOptions guarded = new_ground;
    guarded.mutable_place_recognition()->set_loop_closure_max_drift(max_drift);
    EngineRun drifting = StartEngineRun(guarded);
    StepFrames(drifting, Drifting{loop}, 0, loop.size());
    size_t closed = 0;
    for (const FrameResult& r : drifting.results) closed += r.place_closure;
    return std::pair<size_t, uint32_t>(closed, drifting.map->places().size());
  };
  EXPECT_GE(drive_drifting(o.loop_closure_max_drift()).first, 2u);
  const auto [refused_closures, refused_places] = drive_drifting(0.01);
  EXPECT_EQ(refused_closures, 0u);
  // And a recognition the map disagrees with pauses nothing: without the closures, later
  // laps are new ground to the map and lay their places, but where the landmarks put the
  // session on the first lap's experiences (measured: 773 of 800 laid, against 231 when
  // the pause asked nothing of the map).
  EXPECT_GT(refused_places, loop.size() * 9 / 10);

  // Every run the session laid is its own (the drift guard and the exclusion of its recent
  // places cover them all), and part of what it saves.
  ASSERT_TRUE(run.agent.place_run);
  EXPECT_EQ(run.agent.earlier_place_runs.size() + 1, places.run_count());
  const v1::AgentState state = AgentToState(run.agent);
  absl::StatusOr<Agent> back =
      AgentFromState(state, run.engine->options(), run.map->templates().size(), run.map->graph().size());
  ASSERT_THAT(back, IsOk());
  EXPECT_EQ(back->earlier_place_runs, run.agent.earlier_place_runs);
  EXPECT_EQ(back->place_run, run.agent.place_run);
}

// A robot standing still in front of a view it has seen before sees it again and again:
// that is one piece of evidence, not forty, and closes no loop. Once it drives on, the
// sequence closes the loop as before.
TEST(EnginePlacesTest, StandingStillBeforeARevisitedViewClosesNoLoop) {
  RatSlamOptions options = SyntheticLoop::GapOptions();
  const SyntheticLoop loop(/*places=*/200, /*frames_per_place=*/1, /*laps=*/2, /*revisit_noise=*/60);
  const size_t lap = loop.lap_frames();
  EngineRun run = StartEngineRun(options);
  StepFrames(run, loop, 0, lap + 6);
  constexpr int kStill = 40;
  Frame still = loop.Get(lap + 5);
  still.odometry = Odometry{0, 0};
  FrameResult r;
  for (int k = 1; k <= kStill; ++k) {
    still.timestamp += SyntheticLoop::kSecondsPerFrame;
    ASSERT_THAT(run.engine->Step(*run.map, run.agent, still, &r), IsOk());
    EXPECT_FALSE(r.place_closure) << "standing still, frame " << k;
  }
  size_t closures = 0;
  for (size_t i = lap + 6; i < loop.size(); ++i) {
    Frame f = loop.Get(i);
    f.timestamp += kStill * SyntheticLoop::kSecondsPerFrame;
    ASSERT_THAT(run.engine->Step(*run.map, run.agent, f, &r), IsOk()) << i;
    closures += r.place_closure;
  }
  EXPECT_GE(closures, 1u);
}

TEST(EnginePlacesTest, PlacesSurviveASnapshotAndBadOnesAreRejected) {
  const SyntheticLoop loop(10, 2, 1);
  EngineRun run = StartEngineRun(SyntheticLoop::Options());
  StepFrames(run, loop, 0, loop.size());
  const v1::MapSnapshot good = run.map->ToSnapshot();
  ASSERT_EQ(good.places_size(), static_cast<int>(loop.size()));
  absl::StatusOr<std::unique_ptr<Map>> copy = Map::FromSnapshot(good);
  ASSERT_THAT(copy, IsOk());
  EXPECT_EQ((*copy)->ToSnapshot().SerializeAsString(), good.SerializeAsString());

  auto expect_bad = [](const v1::MapSnapshot& s, const char* what) {
    absl::StatusOr<std::unique_ptr<Map>> map = Map::FromSnapshot(s);
    EXPECT_THAT(map, StatusIs(absl::StatusCode::kInvalidArgument)) << what;
    if (!map.ok()) {
      EXPECT_THAT(map.status().message(), HasSubstr(what));
    }
  };
  v1::MapSnapshot s = good;
  s.mutable_places(3)->set_cells("ab");
  expect_bad(s, "place 3 has a descriptor of 2 cells");
  s = good;
  s.mutable_places(3)->set_experience(999);
  expect_bad(s, "place 3 refers to experience 999");
  s = good;
  s.mutable_places(3)->set_run(5);
  expect_bad(s, "place 3 is in run 5");
  s = good;
  s.mutable_places(3)->set_distance(NAN);
  expect_bad(s, "place 3 is at distance nan");
  s = good;
  s.mutable_places(3)->set_distance(0.1);
  expect_bad(s, "not after the run's previous place");
  s.mutable_places(3)->set_distance(s.places(2).distance());
  expect_bad(s, "not after the run's previous place");
}

// A map mapped before places existed gets one place per experience, described from its
// landmark, along the runs its graph's links make; a second drive localises on them.
TEST(EnginePlacesTest, AMapMappedBeforePlacesLocalisesOnTheOnesItsGraphRebuilds) {
  const SyntheticLoop loop(/*places=*/40, /*frames_per_place=*/2, /*laps=*/2);
  EngineRun run = StartEngineRun(SyntheticLoop::Options());
  StepFrames(run, loop, 0, loop.lap_frames());
  v1::MapSnapshot old = run.map->ToSnapshot();
  old.clear_places();
  absl::StatusOr<std::unique_ptr<Map>> loaded = Map::FromSnapshot(old);
  ASSERT_THAT(loaded, IsOk());
  Map& map = **loaded;
  ASSERT_TRUE(map.places().empty());
  const uint32_t experiences = map.graph().size();
  ASSERT_GE(experiences, 30u);  // about one per place of the loop

  absl::StatusOr<uint32_t> rebuilt = map.RebuildPlaces();
  ASSERT_THAT(rebuilt, IsOk());
  EXPECT_EQ(*rebuilt, experiences);
  EXPECT_EQ(map.places().run_count(), 1u);  // one drive, each experience made from the last
  const PlaceDescriber describer(map.options().local_view().template_x_size(),
                                 map.options().local_view().template_y_size(),
                                 map.options().place_recognition().patch_size());
  std::vector<uint8_t> expected(describer.size());
  for (uint32_t id = 0; id < map.places().size(); ++id) {
    const Place& p = map.places().place(id);
    EXPECT_EQ(p.experience, id);
    describer.Describe(map.templates().cells(map.graph().experience(id).template_id), expected);
    const auto descriptor = map.places().descriptor(id);
    EXPECT_TRUE(std::equal(descriptor.begin(), descriptor.end(), expected.begin())) << id;
    if (id > 0) {
      EXPECT_GT(p.distance, map.places().place(id - 1).distance) << id;
    }
  }
  // 1 m/s along a loop of 16 m: the last experience lies about a lap from the first.
  EXPECT_NEAR(map.places().place(map.places().size() - 1).distance, 0.2 * (loop.lap_frames() - 2), 1.0);
  EXPECT_THAT(map.RebuildPlaces(), StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("place index already")));

  Agent agent = run.engine->NewAgent();
  const size_t start = loop.lap_frames() + 21;
  const int length = run.engine->options().place_recognition().sequence_length();
  FrameResult r;
  for (size_t i = start; i < start + static_cast<size_t>(length) + 5; ++i) {
    ASSERT_THAT(run.engine->Localize(map, agent, loop.Get(i), &r), IsOk()) << i;
    ASSERT_TRUE(r.place) << i;
  }
  EXPECT_EQ(r.place->status, PlaceStatus::kLocalised) << r.place->confidence;
  const size_t truth = (start + length + 4) % loop.lap_frames();
  const uint32_t right = *run.results[truth].experience_id;
  EXPECT_LE(std::abs(static_cast<int>(map.places().place(r.place->place).experience) - static_cast<int>(right)), 1)
      << "placed at experience " << map.places().place(r.place->place).experience << ", the drive was at " << right;

  RatSlamOptions off = SyntheticLoop::Options();
  off.mutable_place_recognition()->set_enabled(false);
  *old.mutable_options() = off;
  absl::StatusOr<std::unique_ptr<Map>> without = Map::FromSnapshot(old);
  ASSERT_THAT(without, IsOk());
  // Places were turned off on purpose.
  EXPECT_THAT((*without)->RebuildPlaces(), StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("enabled false")));

  // Two thresholds: the frames in their gap made no experience, too few to rebuild from.
  RatSlamOptions gap = SyntheticLoop::Options();
  gap.mutable_local_view()->set_vt_recognize_threshold(0.03);
  gap.mutable_local_view()->set_vt_create_threshold(0.06);
  *old.mutable_options() = gap;
  absl::StatusOr<std::unique_ptr<Map>> sparse = Map::FromSnapshot(old);
  ASSERT_THAT(sparse, IsOk());
  EXPECT_THAT((*sparse)->RebuildPlaces(), StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("leave a gap")));
  EXPECT_TRUE((*sparse)->places().empty());

  EXPECT_THAT(Map(SyntheticLoop::Options()).RebuildPlaces(),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("no experiences")));
}

// The runs a graph's links make: an odometry link from the experience before goes on with
// the run (by its length), anything else starts a new one, and an experience at no
// distance from the last place gets none. What it lays survives a snapshot.
TEST(EnginePlacesTest, RebuiltRunsFollowTheOdometryLinksFromTheExperienceBefore) {
  Map map(SyntheticLoop::Options());
  const std::vector<uint8_t> cells(map.templates().cell_count(), 90);
  for (uint32_t i = 0; i < 5; ++i) {
    const uint32_t t = map.AddTemplate(cells, 0, 0, 0);
    Experience e;
    e.template_id = t;
    map.AttachExperience(t, map.mutable_graph().AddExperience(e));
  }
  auto link = [&](uint32_t from, uint32_t to, double d, LinkKind kind) {
    ASSERT_TRUE(map.mutable_graph().AddLink(Link{.from = from, .to = to, .d = d, .kind = kind}));
  };
  link(0, 1, 1.0, LinkKind::kOdometry);
  link(1, 2, 0.0, LinkKind::kOdometry);     // no distance: 2 gets no place
  link(2, 3, 2.0, LinkKind::kOdometry);     // the run goes on through 2
  link(0, 4, 1.0, LinkKind::kOdometry);     // 4 was made from 0: a new run...
  link(3, 4, 1.0, LinkKind::kLoopClosure);  // ...whatever closed a loop to it later
  absl::StatusOr<uint32_t> rebuilt = map.RebuildPlaces();
  ASSERT_THAT(rebuilt, IsOk());
  ASSERT_EQ(*rebuilt, 4u);
  const PlaceIndex& places = map.places();
  const std::vector<std::tuple<uint32_t, uint32_t, double>> expected = {
      {0, 0, 0.0}, {1, 0, 1.0}, {3, 0, 3.0}, {4, 1, 0.0}};
  for (uint32_t id = 0; id < places.size(); ++id) {
    EXPECT_EQ(places.place(id).experience, std::get<0>(expected[id])) << id;
    EXPECT_EQ(places.place(id).run, std::get<1>(expected[id])) << id;
    EXPECT_EQ(places.place(id).distance, std::get<2>(expected[id])) << id;
  }
  absl::StatusOr<std::unique_ptr<Map>> copy = Map::FromSnapshot(map.ToSnapshot());
  ASSERT_THAT(copy, IsOk());
  EXPECT_EQ((*copy)->places().size(), 4u);
}

TEST(EnginePlacesTest, RecognizePlaceRefusesWhatItCannotUse) {
  const SyntheticLoop loop(10, 2, 1);
  EngineRun run = StartEngineRun(SyntheticLoop::Options());
  const size_t cells = run.map->templates().cell_count();
  std::vector<uint8_t> view(cells, 100);
  std::vector<std::span<const uint8_t>> views = {view};
  std::vector<double> moved = {0};
  PlaceMatch match;
  EXPECT_THAT(run.engine->RecognizePlace(*run.map, views, moved, &match),
              StatusIs(absl::StatusCode::kFailedPrecondition));  // no places yet
  StepFrames(run, loop, 0, loop.size());
  EXPECT_THAT(run.engine->RecognizePlace(*run.map, views, moved, &match), IsOk());
  EXPECT_THAT(run.engine->RecognizePlace(*run.map, {}, {}, &match), StatusIs(absl::StatusCode::kInvalidArgument));
  std::vector<uint8_t> small(cells - 1);
  std::vector<std::span<const uint8_t>> bad = {view, small};
  std::vector<double> two = {0, 1};
  EXPECT_THAT(run.engine->RecognizePlace(*run.map, bad, two, &match), StatusIs(absl::StatusCode::kInvalidArgument));
  views = {view, view};
  two[1] = NAN;
  absl::Status s = run.engine->RecognizePlace(*run.map, views, two, &match);
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("the distance before view 1"));
  EXPECT_THAT(run.engine->RecognizePlace(*run.map, views, moved, &match),
              StatusIs(absl::StatusCode::kInvalidArgument));  // one distance for two views
}

}  // namespace
}  // namespace ratslam
