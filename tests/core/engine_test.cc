// The engine's checks that need no frames: options, snapshots and agent states that do not
// fit are refused. The engine on frames is tests/eval/engine_sim_test.cc (the simulated
// loop, in eval_tests) and tests/core/real_images_test.cc (a KITTI clip, in
// core_image_tests).
#include "core/engine.h"

#include <cmath>
#include <memory>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

TEST(EngineCreateTest, InvalidOptionsAreRefusedWithTheKey) {
  RatSlamOptions o;
  o.mutable_pose_cells()->set_pc_dim_xy(-1);
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(o);
  ASSERT_FALSE(engine.ok());
  EXPECT_THAT(engine.status().message(), HasSubstr("pose_cells.pc_dim_xy"));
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
  }()).ToProto();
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
  }()).ToProto();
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
  EXPECT_THAT(AgentFromState(state, (*engine)->options(), 0, 3).status().message(),
              HasSubstr("current experience"));
  RatSlamOptions other;
  other.mutable_pose_cells()->set_pc_dim_xy(30);
  EXPECT_THAT(AgentFromState(state, other, 0, 4).status().message(), HasSubstr("pose cells are 21x21x36"));
  v1::AgentState bad = state;
  bad.add_pc_active_index(0);  // indices must ascend; the centre cell is already listed
  bad.add_pc_active_value(0.5);
  EXPECT_FALSE(AgentFromState(bad, (*engine)->options(), 0, 4).ok());
  v1::AgentState nan_profile = state;
  nan_profile.add_vo_vrot_profile(NAN);
  EXPECT_THAT(AgentFromState(nan_profile, (*engine)->options(), 0, 4).status().message(),
              HasSubstr("profiles"));
  v1::AgentState decays = state;
  decays.add_decays()->set_template_id(2);  // the map has no templates
  EXPECT_THAT(AgentFromState(decays, (*engine)->options(), 0, 4).status().message(), HasSubstr("decays"));
}

}  // namespace
}  // namespace ratslam
