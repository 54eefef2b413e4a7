#include "core/options.h"

#include "core/local_view.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;
using ::testing::Not;

TEST(OptionsTest, DefaultsAreOpenRatSlamsAndValid) {
  RatSlamOptions options;
  EXPECT_TRUE(ValidateOptions(options).ok());
  EXPECT_EQ(options.pose_cells().pc_dim_xy(), 21);
  EXPECT_EQ(options.pose_cells().pc_dim_th(), 36);
  EXPECT_DOUBLE_EQ(options.pose_cells().pc_global_inhib(), 0.00002);
  EXPECT_DOUBLE_EQ(options.local_view().vt_match_threshold(), 0.03);
  EXPECT_EQ(options.experience_map().exp_loops(), 10);
  EXPECT_FALSE(UsesTwoThresholds(options.local_view()));
}

TEST(OptionsTest, TextFormatSetsFieldsAndKeepsOtherDefaults) {
  absl::StatusOr<RatSlamOptions> options = ParseOptionsText(R"pb(
    local_view { vt_create_threshold: 0.15 vt_recognize_threshold: 0.085 }
    pose_cells { pc_dim_xy: 30 }
  )pb");
  ASSERT_THAT(options, IsOk());
  EXPECT_TRUE(UsesTwoThresholds(options->local_view()));
  EXPECT_DOUBLE_EQ(options->local_view().vt_create_threshold(), 0.15);
  EXPECT_EQ(options->pose_cells().pc_dim_xy(), 30);
  EXPECT_EQ(options->pose_cells().pc_dim_th(), 36);
}

TEST(OptionsTest, UnknownKeyFailsWithItsNameAndLine) {
  absl::StatusOr<RatSlamOptions> options = ParseOptionsText("local_view {\n  vt_treshold: 0.1\n}\n", "my.pbtxt");
  ASSERT_FALSE(options.ok());
  EXPECT_THAT(options, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(options.status().message(), HasSubstr("vt_treshold"));
  EXPECT_THAT(options.status().message(), HasSubstr("my.pbtxt:2"));
  // The nearest known key, for a typo; none for a word nothing is near.
  EXPECT_THAT(ParseOptionsText("local_view { vt_match_treshold: 0.1 }").status().message(),
              HasSubstr("did you mean \"vt_match_threshold\"?"));
  EXPECT_THAT(ParseOptionsText("local_view { colour: 1 }").status().message(), Not(HasSubstr("did you mean")));
  EXPECT_THAT(ParseOpenRatSlamIni("[ratslam]\nvt_mach_threshold=0.1\n").status().message(),
              HasSubstr("did you mean \"vt_match_threshold\"?"));
}

TEST(OptionsTest, AnOutOfRangeValueNamesItsLine) {
  absl::StatusOr<RatSlamOptions> options = ParseOptionsText(
      "# thresholds\nlocal_view {\n  template_x_size: 60\n  vt_match_threshold: 1.5\n}\n", "my.pbtxt");
  EXPECT_THAT(options, StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("my.pbtxt:4: ")));
  EXPECT_THAT(options.status().message(), HasSubstr("vt_match_threshold"));
}

TEST(OptionsTest, KeyGivenTwiceFails) {
  absl::StatusOr<RatSlamOptions> options = ParseOptionsText("pose_cells { pc_dim_xy: 30 pc_dim_xy: 31 }");
  ASSERT_FALSE(options.ok());
  EXPECT_THAT(options.status().message(), HasSubstr("pc_dim_xy"));
}

TEST(OptionsTest, OutOfRangeValuesFailWithTheKeyName) {
  struct Case {
    const char* text;
    const char* key;
  };
  const Case cases[] = {
      {"local_view { template_x_size: 0 }", "local_view.template_x_size"},
      {"local_view { template_x_size: 10 vt_shift_match: 5 }", "local_view.vt_shift_match"},
      // Twice this overflowed an int (fuzz_config found it under UBSan).
      {"local_view { vt_shift_match: 2000000000 }", "local_view.vt_shift_match"},
      {"local_view { vt_step_match: 0 }", "local_view.vt_step_match"},
      {"local_view { vt_match_threshold: -0.1 }", "local_view.vt_match_threshold"},
      {"local_view { vt_match_threshold: nan }", "local_view.vt_match_threshold"},
      {"local_view { vt_create_threshold: 0.1 }", "local_view.vt_recognize_threshold"},
      {"local_view { vt_recognize_threshold: 0.1 }", "local_view.vt_create_threshold"},
      {"local_view { vt_create_threshold: 0.05 vt_recognize_threshold: 0.06 }", "local_view.vt_recognize_threshold"},
      {"local_view { image_crop_x_min: 10 image_crop_x_max: 5 }", "local_view.image_crop_x_max"},
      {"local_view { vt_patch_normalise: -1 }", "local_view.vt_patch_normalise"},
      {"local_view { vt_scan_threads: 0 }", "local_view.vt_scan_threads"},
      {"local_view { vt_scan_threads: 65 }", "local_view.vt_scan_threads"},
      {"pose_cells { pc_w_e_dim: 6 }", "pose_cells.pc_w_e_dim"},
      {"pose_cells { pc_dim_xy: 3 }", "pose_cells.pc_dim_xy"},
      {"pose_cells { pc_w_i_var: 0 }", "pose_cells.pc_w_i_var"},
      {"pose_cells { pc_cell_x_size: inf }", "pose_cells.pc_cell_x_size"},
      {"pose_cells { exp_delta_pc_threshold: 0 }", "pose_cells.exp_delta_pc_threshold"},
      {"experience_map { exp_loops: -1 }", "experience_map.exp_loops"},
      {"experience_map { exp_relax_experiences: -1 }", "experience_map.exp_relax_experiences"},
      {"experience_map { exp_correction: 2 }", "experience_map.exp_correction"},
      {"visual_odometry { camera_hz: 0 }", "visual_odometry.camera_hz"},
      {"visual_odometry { vrot_image_y_max: 0 }", "visual_odometry.vrot_image_y_max"},
      {"local_view { vt_threshold_mode: VT_THRESHOLDS_ADAPTIVE vt_create_threshold: 0.1 vt_recognize_threshold: 0.05 }",
       "local_view.vt_create_threshold is a fixed threshold"},
      {"local_view { vt_threshold_mode: VT_THRESHOLDS_ADAPTIVE vt_match_threshold: 0.05 }",
       "local_view.vt_match_threshold is a fixed threshold"},
      {"local_view { vt_adaptive { create_quantile: 0.1 } }", "local_view.vt_adaptive is set"},
      {"local_view { vt_threshold_mode: VT_THRESHOLDS_ADAPTIVE vt_adaptive { create_quantile: 0 } }",
       "local_view.vt_adaptive.create_quantile"},
      {"local_view { vt_threshold_mode: VT_THRESHOLDS_ADAPTIVE vt_adaptive { recognize_ratio: 1.5 } }",
       "local_view.vt_adaptive.recognize_ratio"},
      {"local_view { vt_threshold_mode: VT_THRESHOLDS_ADAPTIVE vt_adaptive { samples_per_frame: 0 } }",
       "local_view.vt_adaptive.samples_per_frame"},
      {"local_view { vt_threshold_mode: VT_THRESHOLDS_ADAPTIVE vt_adaptive { initial_recognize_threshold: 0.2 } }",
       "local_view.vt_adaptive.initial_recognize_threshold"},
      {"local_view { vt_threshold_mode: VT_THRESHOLDS_ADAPTIVE vt_adaptive { half_life_samples: 0.5 } }",
       "local_view.vt_adaptive.half_life_samples"},
      {"local_view { vt_threshold_mode: VT_THRESHOLDS_ADAPTIVE vt_adaptive { prior_samples: nan } }",
       "local_view.vt_adaptive.prior_samples"},
  };
  for (const Case& c : cases) {
    absl::StatusOr<RatSlamOptions> options = ParseOptionsText(c.text);
    ASSERT_FALSE(options.ok()) << c.text;
    EXPECT_THAT(options, StatusIs(absl::StatusCode::kInvalidArgument)) << c.text;
    EXPECT_THAT(options.status().message(), HasSubstr(c.key)) << c.text;
  }
}

TEST(OptionsTest, EqualThresholdsAreAllowed) {
  EXPECT_TRUE(ParseOptionsText("local_view { vt_create_threshold: 0.05 vt_recognize_threshold: 0.05 }").ok());
}

TEST(OptionsTest, AdaptiveThresholdsNeedNoValues) {
  absl::StatusOr<RatSlamOptions> o = ParseOptionsText("local_view { vt_threshold_mode: VT_THRESHOLDS_ADAPTIVE }");
  ASSERT_THAT(o, IsOk());
  EXPECT_TRUE(UsesAdaptiveThresholds(o->local_view()));
  EXPECT_TRUE(UsesTwoThresholds(o->local_view()));
}

// A server's default options with fixed thresholds must not block a map asking for
// adaptive ones, nor the other way round; everything else merges field by field.
TEST(OptionsTest, MergedOptionsTakeTheThresholdsAsAWhole) {
  const RatSlamOptions fixed =
      *ParseOptionsText("local_view { template_x_size: 30 vt_create_threshold: 0.15 vt_recognize_threshold: 0.085 }");
  const RatSlamOptions adaptive = *ParseOptionsText(
      "local_view { vt_threshold_mode: VT_THRESHOLDS_ADAPTIVE vt_adaptive { create_quantile: 0.1 } } "
      "pose_cells { pc_dim_xy: 25 }");
  RatSlamOptions merged = MergeOptions(fixed, adaptive);
  EXPECT_THAT(ValidateOptions(merged), IsOk());
  EXPECT_TRUE(UsesAdaptiveThresholds(merged.local_view()));
  EXPECT_FALSE(merged.local_view().has_vt_create_threshold());
  EXPECT_EQ(merged.local_view().template_x_size(), 30);
  EXPECT_EQ(merged.pose_cells().pc_dim_xy(), 25);

  merged = MergeOptions(adaptive, *ParseOptionsText("local_view { vt_match_threshold: 0.05 }"));
  EXPECT_THAT(ValidateOptions(merged), IsOk());
  EXPECT_FALSE(UsesAdaptiveThresholds(merged.local_view()));
  EXPECT_FALSE(merged.local_view().has_vt_adaptive());
  EXPECT_EQ(merged.local_view().vt_match_threshold(), 0.05);

  // One threshold asked over two: the two are dropped, not left to win.
  merged = MergeOptions(fixed, *ParseOptionsText("local_view { vt_match_threshold: 0.05 }"));
  EXPECT_FALSE(UsesTwoThresholds(merged.local_view()));
  EXPECT_EQ(ConfiguredThresholds(merged.local_view()).create, 0.05);

  // A request silent on thresholds keeps the defaults' own, and within one rule the
  // fields merge.
  merged = MergeOptions(fixed, *ParseOptionsText("pose_cells { pc_dim_xy: 25 }"));
  EXPECT_EQ(merged.local_view().vt_create_threshold(), 0.15);
  EXPECT_EQ(merged.pose_cells().pc_dim_xy(), 25);
  RatSlamOptions only_sc;
  only_sc.mutable_local_view()->set_vt_create_threshold(0.2);
  merged = MergeOptions(fixed, only_sc);
  EXPECT_EQ(merged.local_view().vt_create_threshold(), 0.2);
  EXPECT_EQ(merged.local_view().vt_recognize_threshold(), 0.085);
  RatSlamOptions only_ratio;
  only_ratio.mutable_local_view()->mutable_vt_adaptive()->set_recognize_ratio(0.4);
  merged = MergeOptions(adaptive, only_ratio);
  EXPECT_EQ(merged.local_view().vt_adaptive().create_quantile(), 0.1);
  EXPECT_EQ(merged.local_view().vt_adaptive().recognize_ratio(), 0.4);
}

TEST(OptionsTest, PanoramicMayShiftFurtherThanHalfTheTemplate) {
  EXPECT_TRUE(ParseOptionsText("local_view { template_x_size: 20 vt_shift_match: 25 vt_panoramic: true }").ok());
}

constexpr char kOpenRatSlamIni[] = R"ini(
[general]
topic_root=somewhere

[ratslam]
; a forward camera on a car
image_crop_y_min=10
template_x_size=40
template_y_size = 8
vt_shift_match = 4
vt_step_match = 1
vt_match_threshold = 0.07
vt_normalisation = 0.4
pc_dim_xy = 25
exp_loops=20
exp_initial_em_deg=140

[visual_odometry]
vtrans_image_x_min=5
camera_fov_deg=53
camera_hz = 15

[draw]
enable=1
media_path=@MEDIA_PATH@
)ini";

TEST(OptionsTest, ReadsOpenRatSlamIniFiles) {
  absl::StatusOr<RatSlamOptions> options = ParseOpenRatSlamIni(kOpenRatSlamIni, "car.txt");
  ASSERT_THAT(options, IsOk());
  const LocalViewOptions& lv = options->local_view();
  EXPECT_EQ(lv.image_crop_y_min(), 10);
  EXPECT_EQ(lv.template_x_size(), 40);
  EXPECT_EQ(lv.template_y_size(), 8);
  EXPECT_DOUBLE_EQ(lv.vt_match_threshold(), 0.07);
  EXPECT_DOUBLE_EQ(lv.vt_normalisation(), 0.4);
  EXPECT_EQ(options->pose_cells().pc_dim_xy(), 25);
  EXPECT_EQ(options->experience_map().exp_loops(), 20);
  EXPECT_DOUBLE_EQ(options->experience_map().exp_initial_em_deg(), 140);
  EXPECT_EQ(options->visual_odometry().vtrans_image_x_min(), 5);
  EXPECT_DOUBLE_EQ(options->visual_odometry().camera_hz(), 15);
  EXPECT_EQ(lv.vt_shift_match(), 4);
  EXPECT_EQ(lv.vt_step_match(), 1);
}

TEST(OptionsTest, IniKeysLeftOutTakeOpenRatSlamsCodeDefaults) {
  // A panoramic setup that, like OpenRatSLAM's Oxford New College file, relies on the
  // code defaults vt_shift_match = 25 and vt_step_match = 5.
  absl::StatusOr<RatSlamOptions> options =
      ParseOpenRatSlamIni("[ratslam]\ntemplate_x_size=60\ntemplate_y_size=10\nvt_panoramic=1\nvt_patch_normalise=2\n");
  ASSERT_THAT(options, IsOk());
  EXPECT_TRUE(options->local_view().vt_panoramic());
  EXPECT_EQ(options->local_view().vt_shift_match(), 25);
  EXPECT_EQ(options->local_view().vt_step_match(), 5);
  EXPECT_EQ(options->local_view().vt_patch_normalise(), 2);
}

TEST(OptionsTest, IniWhoseDefaultsDoNotFitFailsNamingTheKey) {
  // A 40-column forward view cannot be shifted by OpenRatSLAM's default 25 columns.
  absl::StatusOr<RatSlamOptions> options =
      ParseOpenRatSlamIni("[ratslam]\ntemplate_x_size=40\ntemplate_y_size=8\n", "car.txt");
  ASSERT_FALSE(options.ok());
  EXPECT_THAT(options.status().message(), HasSubstr("local_view.vt_shift_match"));
  EXPECT_THAT(options.status().message(), HasSubstr("car.txt"));
  // It says the file never set the key, and what an INI's omitted keys take.
  EXPECT_THAT(options.status().message(), HasSubstr("is not set in this file"));
  EXPECT_THAT(options.status().message(), HasSubstr("OpenRatSLAM's defaults"));
  // A key the file sets and gets wrong is named with its line.
  EXPECT_THAT(ParseOpenRatSlamIni("[ratslam]\ntemplate_x_size=60\nvt_match_threshold=1.5\n", "car.txt"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("car.txt:3: ")));
}

TEST(OptionsTest, IniErrorsNameTheKeyAndLine) {
  struct Case {
    const char* text;
    const char* expected;
  };
  const Case cases[] = {
      {"[ratslam]\nvt_mach_threshold=0.1\n", "car.txt:2: unknown key \"vt_mach_threshold\""},
      {"[ratslam]\npc_dim_xy=thirty\n", "car.txt:2: pc_dim_xy expects an integer"},
      {"[ratslam]\npc_dim_xy=30.5\n", "car.txt:2: pc_dim_xy expects an integer"},
      {"[ratslam]\nvt_match_threshold=0.1x\n", "car.txt:2: vt_match_threshold expects a number"},
      {"[ratslam]\nvt_panoramic=yes\n", "vt_panoramic expects 0 or 1"},
      {"[ratslam]\npc_dim_xy=30\n\npc_dim_xy=31\n", "car.txt:4: key \"pc_dim_xy\" is given twice"},
      {"pc_dim_xy=30\n", "outside any section"},
      {"[posecells]\npc_dim_xy=30\n", "unknown section [posecells]"},
      {"[ratslam]\njust some words\n", "expected key = value"},
      {"[ratslam]\ntemplate_x_size=60\nvt_shift_match=5\nexp_loops=-3\n", "experience_map.exp_loops"},
  };
  for (const Case& c : cases) {
    absl::StatusOr<RatSlamOptions> options = ParseOpenRatSlamIni(c.text, "car.txt");
    ASSERT_FALSE(options.ok()) << c.text;
    EXPECT_THAT(options, StatusIs(absl::StatusCode::kInvalidArgument));
    EXPECT_THAT(options.status().message(), HasSubstr(c.expected)) << c.text;
  }
}

TEST(OptionsTest, LoadOptionsFileReportsAMissingFile) {
  absl::StatusOr<RatSlamOptions> options = LoadOptionsFile("/nonexistent/ratslam.pbtxt");
  ASSERT_FALSE(options.ok());
  EXPECT_THAT(options, StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(options.status().message(), HasSubstr("/nonexistent/ratslam.pbtxt"));
}

}  // namespace
}  // namespace ratslam
