#include "core/visual_odometry.h"

#include <cmath>
#include <random>

#include "core/angles.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

using ::ratslam::testing::OwnedImage;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

// A 120x20 grey image whose column c shows texture[c + pan].
OwnedImage Panned(const std::vector<uint8_t>& texture, int pan) {
  OwnedImage image{120, 20, PixelFormat::kGray8, std::vector<uint8_t>(120 * 20)};
  for (int y = 0; y < 20; ++y) {
    for (int x = 0; x < 120; ++x) image.pixels[y * 120 + x] = texture[static_cast<size_t>(x + pan + 50)];
  }
  return image;
}

std::vector<uint8_t> Texture() {
  std::mt19937 rng(5);
  std::vector<uint8_t> t(220);
  for (auto& v : t) v = static_cast<uint8_t>(rng() % 256);
  return t;
}

TEST(VisualOdometryTest, FirstFrameGivesZero) {
  VisualOdometryOptions o;
  VisualOdometry vo(o);
  VisualOdometryState state;
  const Odometry first = vo.Process(Panned(Texture(), 0).view(), 0.1, state);
  EXPECT_EQ(first.v_trans, 0);
  EXPECT_EQ(first.v_rot, 0);
  EXPECT_TRUE(state.has_previous);
}

TEST(VisualOdometryTest, ImageShiftGivesRotationScaledByTheFrameInterval) {
  VisualOdometryOptions o;
  o.set_camera_fov_deg(60);
  VisualOdometry vo(o);
  const std::vector<uint8_t> texture = Texture();
  for (double dt : {0.1, 0.2}) {
    VisualOdometryState state;
    vo.Process(Panned(texture, 0).view(), 0, state);
    // The scene moves right in the image: the camera turned left (counter-clockwise).
    const Odometry odo = vo.Process(Panned(texture, -3).view(), dt, state);
    EXPECT_NEAR(odo.v_rot, 3 * (60.0 / 120) * kPi / 180 / dt, 1e-12) << dt;
    EXPECT_NEAR(odo.v_trans, 0, 1e-12);
    const Odometry back = vo.Process(Panned(texture, 0).view(), dt, state);
    EXPECT_NEAR(back.v_rot, -3 * (60.0 / 120) * kPi / 180 / dt, 1e-12);
  }
}

TEST(VisualOdometryTest, TranslationAtTheCalibratedRateIsOpenRatSlams) {
  VisualOdometryOptions o;
  o.set_vtrans_scaling(100);
  o.set_camera_hz(10);
  o.set_vtrans_max(20);
  VisualOdometry vo(o);
  OwnedImage a{120, 20, PixelFormat::kGray8, std::vector<uint8_t>(2400, 100)};
  OwnedImage b{120, 20, PixelFormat::kGray8, std::vector<uint8_t>(2400, 110)};
  VisualOdometryState state;
  vo.Process(a.view(), 0, state);
  // OpenRatSLAM: profile difference * vtrans_scaling, for frames 1 / camera_hz apart.
  EXPECT_NEAR(vo.Process(b.view(), 0.1, state).v_trans, 10 / 255.0 * 100, 1e-9);
  // Twice the interval for the same change: half the speed.
  EXPECT_NEAR(vo.Process(a.view(), 0.2, state).v_trans, 10 / 255.0 * 100 / 2, 1e-9);
  // Never above vtrans_max.
  OwnedImage c{120, 20, PixelFormat::kGray8, std::vector<uint8_t>(2400, 250)};
  EXPECT_EQ(vo.Process(c.view(), 0.1, state).v_trans, 20);
}

TEST(VisualOdometryTest, RegionsThatDoNotFitTheImageAreRejected) {
  VisualOdometryOptions o;
  o.set_vrot_image_x_max(200);
  EXPECT_THAT(VisualOdometry(o).CheckImage(Panned(Texture(), 0).view()).message(), HasSubstr("vrot"));
  VisualOdometryOptions narrow;
  narrow.set_vtrans_image_x_max(30);  // 30 pixels, vo_max_shift 39
  absl::Status s = VisualOdometry(narrow).CheckImage(Panned(Texture(), 0).view());
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("vo_max_shift"));
}

}  // namespace
}  // namespace ratslam
