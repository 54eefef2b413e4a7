#include "core/view_preprocessor.h"

#include <cmath>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::OwnedImage;
using ::ratslam::testing::StatusIs;
using ::testing::Each;
using ::testing::HasSubstr;

LocalViewOptions Template(int x, int y) {
  LocalViewOptions options;
  options.set_template_x_size(x);
  options.set_template_y_size(y);
  options.set_vt_shift_match(0);
  return options;
}

OwnedImage Gray(int width, int height, uint8_t value) {
  return OwnedImage{width, height, PixelFormat::kGray8,
                    std::vector<uint8_t>(static_cast<size_t>(width) * height, value)};
}

std::vector<uint8_t> Process(ViewPreprocessor& p, const OwnedImage& image) {
  std::vector<uint8_t> cells(static_cast<size_t>(p.cell_count()));
  absl::Status s = p.Process(image.view(), cells);
  EXPECT_THAT(s, IsOk());
  return cells;
}

TEST(ViewPreprocessorTest, BoxFilterAveragesBlocksAndDropsTheRemainder) {
  // 5x2 image into a 2x1 template: blocks of 2x2 pixels; column 4 is dropped.
  OwnedImage image{5,
                   2,
                   PixelFormat::kGray8,
                   {10, 30, 100, 200, 255,  //
                    50, 70, 0, 100, 255}};
  ViewPreprocessor p(Template(2, 1));
  EXPECT_THAT(Process(p, image), ::testing::ElementsAre(40, 100));
  EXPECT_DOUBLE_EQ(p.intensities()[0], 40.0 / 255);
  EXPECT_DOUBLE_EQ(p.intensities()[1], 100.0 / 255);
}

TEST(ViewPreprocessorTest, CropSelectsTheWindow) {
  OwnedImage image = Gray(8, 4, 0);
  image.pixels[1 * 8 + 6] = 255;  // only pixel inside the crop that is bright
  image.pixels[0] = 255;          // outside the crop
  LocalViewOptions options = Template(1, 1);
  options.set_image_crop_x_min(6);
  options.set_image_crop_x_max(8);
  options.set_image_crop_y_min(1);
  options.set_image_crop_y_max(3);
  ViewPreprocessor p(options);
  EXPECT_THAT(Process(p, image), ::testing::ElementsAre(64));  // 255 / 4 = 63.75
}

TEST(ViewPreprocessorTest, ColourIsTheChannelMeanWhateverTheChannelOrder) {
  OwnedImage bgr{2, 1, PixelFormat::kBgr8, {10, 20, 60, 255, 0, 0}};
  OwnedImage rgb{2, 1, PixelFormat::kRgb8, {60, 20, 10, 0, 0, 255}};
  OwnedImage gray{2, 1, PixelFormat::kGray8, {30, 85}};
  ViewPreprocessor p(Template(2, 1));
  const std::vector<uint8_t> from_bgr = Process(p, bgr);
  EXPECT_THAT(from_bgr, ::testing::ElementsAre(30, 85));
  EXPECT_EQ(Process(p, rgb), from_bgr);
  EXPECT_EQ(Process(p, gray), from_bgr);
}

TEST(ViewPreprocessorTest, RespectsTheStride) {
  // Two rows of 2 pixels stored 4 bytes apart; the padding must be ignored.
  const std::vector<uint8_t> bytes = {100, 100, 255, 255, 100, 100, 255, 255};
  ImageView view{bytes.data(), 2, 2, 4, PixelFormat::kGray8};
  ViewPreprocessor p(Template(1, 1));
  std::vector<uint8_t> cells(1);
  ASSERT_TRUE(p.Process(view, cells).ok());
  EXPECT_EQ(cells[0], 100);
}

TEST(ViewPreprocessorTest, GlobalNormalisationScalesToTheTargetMean) {
  OwnedImage image{2, 1, PixelFormat::kGray8, {51, 153}};  // 0.2 and 0.6: mean 0.4
  LocalViewOptions options = Template(2, 1);
  options.set_vt_normalisation(0.2);
  ViewPreprocessor p(options);
  Process(p, image);
  EXPECT_NEAR(p.intensities()[0], 0.1, 1e-12);
  EXPECT_NEAR(p.intensities()[1], 0.3, 1e-12);
  // A black view stays black instead of dividing by its zero mean.
  Process(p, Gray(2, 1, 0));
  EXPECT_THAT(p.intensities(), Each(0.0));
}

TEST(ViewPreprocessorTest, FlatPatchesGiveHalfNeverNaN) {
  LocalViewOptions options = Template(6, 4);
  options.set_vt_patch_normalise(1);
  options.set_vt_min_patch_normalisation_std(0);  // OpenRatSLAM divides by zero here
  ViewPreprocessor p(options);
  for (uint8_t level : {0, 37, 255}) {
    EXPECT_THAT(Process(p, Gray(6, 4, level)), Each(128)) << int{level};
    EXPECT_THAT(p.intensities(), Each(0.5));
  }
}

TEST(ViewPreprocessorTest, PatchNormalisationMapsContrastIntoUnitRange) {
  OwnedImage image = Gray(5, 1, 50);
  image.pixels[2] = 250;  // a bright spike
  LocalViewOptions options = Template(5, 1);
  options.set_vt_patch_normalise(1);
  ViewPreprocessor p(options);
  Process(p, image);
  // The spike's 3x3 window (edges replicated) holds 3 x 250 and 6 x 50.
  const double mean = (3 * 250.0 + 6 * 50.0) / 9 / 255;
  const double std = std::sqrt((3 * std::pow(250 / 255.0 - mean, 2) + 6 * std::pow(50 / 255.0 - mean, 2)) / 9);
  EXPECT_NEAR(p.intensities()[2], std::clamp(((250 / 255.0 - mean) / std + 3) / 6, 0.0, 1.0), 1e-12);
  for (double v : p.intensities()) {
    EXPECT_GE(v, 0.0);
    EXPECT_LE(v, 1.0);
  }
  // Below the minimum standard deviation everything is flat.
  options.set_vt_min_patch_normalisation_std(0.5);
  ViewPreprocessor strict(options);
  EXPECT_THAT(Process(strict, image), Each(128));
}

TEST(ViewPreprocessorTest, RejectsImagesThatDoNotFit) {
  LocalViewOptions options = Template(60, 10);
  options.set_image_crop_y_max(300);
  ViewPreprocessor p(options);
  std::vector<uint8_t> cells(600, 7);
  absl::Status small = p.Process(Gray(64, 32, 0).view(), cells);
  EXPECT_THAT(small, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(small.message(), HasSubstr("64x32"));
  EXPECT_THAT(small.message(), HasSubstr("image_crop"));
  absl::Status tiny = ViewPreprocessor(Template(60, 10)).CheckImage(Gray(40, 40, 0).view());
  EXPECT_THAT(tiny.message(), HasSubstr("smaller than the 60x10 template"));
  EXPECT_THAT(p.CheckImage(ImageView{}), StatusIs(absl::StatusCode::kInvalidArgument));
  const std::vector<uint8_t> row(10);
  EXPECT_THAT(p.CheckImage(ImageView{row.data(), 10, 1, 5, PixelFormat::kGray8}).message(), HasSubstr("stride"));
  EXPECT_THAT(cells, Each(7));  // untouched on failure
}

}  // namespace
}  // namespace ratslam
