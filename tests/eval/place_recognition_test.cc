// Place recognition from sequences on real frames: a summer map of Nordland localises the
// winter drive over the same places (the tuning range, frames 0-1787: docs/localisation.md
// reports the held-out range). Floors well under what the defaults measure, so that a
// regression fails and noise does not.
#include "eval/place_recognition.h"

#include <memory>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/options.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam::eval {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

TEST(PlaceCurveTest, RecallAtPrecisionComesFromTheConfidenceOrder) {
  // Sorted by confidence: right, right, wrong, right, wrong; ten queries in all.
  PlaceCurve curve;
  SummariseCurve({{0.9, true}, {0.8, true}, {0.7, false}, {0.6, true}, {0.1, false}}, 10, &curve);
  EXPECT_EQ(curve.right, 3u);
  EXPECT_DOUBLE_EQ(curve.recall_at_1, 0.3);
  EXPECT_DOUBLE_EQ(curve.recall_at_100, 0.2);  // the first two
  EXPECT_DOUBLE_EQ(curve.recall_at_99, 0.2);
  EXPECT_DOUBLE_EQ(curve.average_precision, (1.0 + 1.0 + 0.75) / 10);
  // A tie between a right and a wrong answer is one threshold: both or neither.
  SummariseCurve({{0.9, true}, {0.9, false}}, 2, &curve);
  EXPECT_DOUBLE_EQ(curve.recall_at_100, 0);
}

std::unique_ptr<dataset::Dataset> Nordland(const char* season, size_t first, size_t count) {
  dataset::DatasetOptions options;
  options.odometry = dataset::OdometrySource::kGroundTruth;
  options.first = first;
  options.step = 2;
  options.count = count;
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d =
      dataset::OpenDataset(ratslam::testing::SharedDataPath(absl::StrCat("nordland/", season)), options);
  EXPECT_THAT(d, IsOk());
  return d.ok() ? std::move(*d) : nullptr;
}

RatSlamOptions Config(const char* name) {
  absl::StatusOr<RatSlamOptions> options = LoadOptionsFile(ratslam::testing::SourcePath(absl::StrCat("config/", name)));
  EXPECT_THAT(options, IsOk());
  return options.ok() ? *options : RatSlamOptions();
}

TEST(PlaceRecognitionRealDataTest, ASummerMapPlacesTheWinterDriveFromTenFrames) {
  if (!ratslam::testing::RequireSharedData("nordland/summer")) GTEST_SKIP();
  const RatSlamOptions options = Config("nordland_two_threshold.pbtxt");
  std::unique_ptr<dataset::Dataset> summer = Nordland("summer", 0, 400), winter = Nordland("winter", 0, 400);
  ASSERT_TRUE(summer && winter);
  absl::StatusOr<PlaceRecognitionReport> report =
      MeasurePlaceRecognition(options, *summer, *winter, {.lengths = {1, 10}, .tolerance = 3});
  ASSERT_THAT(report, IsOk());
  EXPECT_EQ(report->places, 400u);  // one per frame, whatever the landmarks did
  EXPECT_LT(report->landmarks, 100u);
  ASSERT_EQ(report->curves.size(), 2u);
  const PlaceCurve& one = report->curves[0];
  const PlaceCurve& ten = report->curves[1];
  EXPECT_EQ(one.localised, 0u) << "one image is never enough to be sure of";
  EXPECT_GT(ten.recall_at_1, 0.8);
  EXPECT_GT(ten.recall_at_99, 0.6);
  EXPECT_GT(ten.localised, ten.queries / 2);
  EXPECT_GE(ten.localised_right, ten.localised * 99 / 100);
}

// --rebuilt-places: the map localised on what Map::RebuildPlaces lays, one place per
// experience; refused for a map whose thresholds leave a gap.
TEST(PlaceRecognitionRealDataTest, RebuiltPlacesAreOnePerExperienceAndRefusedWithAGap) {
  if (!ratslam::testing::RequireSharedData("nordland/summer")) GTEST_SKIP();
  std::unique_ptr<dataset::Dataset> summer = Nordland("summer", 0, 200), winter = Nordland("winter", 0, 200);
  ASSERT_TRUE(summer && winter);
  absl::StatusOr<PlaceRecognitionReport> report =
      MeasurePlaceRecognition(Config("nordland_one_threshold.pbtxt"), *summer, *winter,
                              {.lengths = {10}, .tolerance = 3, .rebuilt_places = true});
  ASSERT_THAT(report, IsOk());
  EXPECT_EQ(report->places, report->experiences);
  EXPECT_LT(report->places, 200u);
  ASSERT_EQ(report->curves.size(), 1u);
  // Less sure than a map's own places, but mostly right when it says it is localised.
  EXPECT_GT(report->curves[0].localised, 0u);
  EXPECT_GE(report->curves[0].localised_right * 10, report->curves[0].localised * 9);

  summer = Nordland("summer", 0, 200);
  winter = Nordland("winter", 0, 200);
  report = MeasurePlaceRecognition(Config("nordland_two_threshold.pbtxt"), *summer, *winter,
                                   {.lengths = {10}, .tolerance = 3, .rebuilt_places = true});
  EXPECT_THAT(report, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(report.status().message(), HasSubstr("leave a gap"));
}

TEST(PlaceRecognitionRealDataTest, NeedsGroundTruthAndPlaces) {
  if (!ratslam::testing::RequireSharedData("nordland/summer")) GTEST_SKIP();
  RatSlamOptions options;
  options.mutable_local_view()->set_template_x_size(32);
  options.mutable_local_view()->set_template_y_size(16);
  options.mutable_place_recognition()->set_enabled(false);
  std::unique_ptr<dataset::Dataset> summer = Nordland("summer", 0, 20), winter = Nordland("winter", 0, 20);
  ASSERT_TRUE(summer && winter);
  absl::StatusOr<PlaceRecognitionReport> report =
      MeasurePlaceRecognition(options, *summer, *winter, {.lengths = {10}, .tolerance = 3});
  EXPECT_THAT(report, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(report.status().message(), HasSubstr("place_recognition.enabled"));
}

}  // namespace
}  // namespace ratslam::eval
