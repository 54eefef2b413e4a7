#include "dataset/dataset.h"

#include <cmath>
#include <filesystem>
#include <fstream>

#include "cli/dataset_args.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/videoio.hpp"
#include "tests/test_util.h"

namespace ratslam::eval {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;

namespace fs = std::filesystem;
using ::testing::HasSubstr;

class DatasetTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / ::testing::UnitTest::GetInstance()->current_test_info()->name();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void WriteFile(const fs::path& name, const std::string& text) { std::ofstream(dir_ / name) << text; }
  void WriteImage(const fs::path& name, int value, int channels = 1) {
    fs::create_directories((dir_ / name).parent_path());
    cv::Mat image(24, 32, channels == 1 ? CV_8UC1 : CV_8UC3, cv::Scalar::all(value));
    ASSERT_TRUE(cv::imwrite((dir_ / name).string(), image));
  }
  fs::path dir_;
};

TEST_F(DatasetTest, FolderWithOdometryAndGroundTruth) {
  for (int i = 0; i < 5; ++i) WriteImage("frame_" + std::to_string(i) + ".png", 40 * i);
  WriteFile("odometry.csv", "t,v_trans,v_rot\n0.0,0,0\n0.5,2,0.1\n1.0,2,0.1\n1.5,2,0\n2.0,2,0\n");
  // Ground truth for every frame but the third, slightly off the frame clock.
  WriteFile("groundtruth.txt",
            "# t x y z qx qy qz qw\n0.001 0 0 0 0 0 0 1\n0.501 1 0 0 0 0 0 1\n"
            "1.501 3 1 0 0 0 0.7071068 0.7071068\n2.001 4 2 0 0 0 0.7071068 0.7071068\n");
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = dataset::OpenDataset(dir_.string(), {});
  ASSERT_THAT(d, IsOk());
  EXPECT_EQ((*d)->format(), dataset::DatasetFormat::kFolder);
  ASSERT_EQ((*d)->size(), 5u);
  EXPECT_EQ((*d)->timestamps()[3], 1.5);
  ASSERT_EQ((*d)->odometry().size(), 5u);
  EXPECT_EQ((*d)->odometry()[1].v_trans, 2);
  EXPECT_FALSE((*d)->truth()[2].has_value());
  ASSERT_TRUE((*d)->truth()[3].has_value());
  EXPECT_NEAR((*d)->truth()[3]->theta, M_PI / 2, 1e-6);  // the body's x axis turned left
  dataset::DatasetFrame frame;
  ASSERT_TRUE((*d)->Read(4, &frame).ok());
  EXPECT_EQ(frame.name, "frame_4.png");
  EXPECT_EQ(frame.image.at<uint8_t>(0, 0), 160);
  EXPECT_EQ(frame.view().format, PixelFormat::kGray8);
  EXPECT_EQ(frame.odometry->v_trans, 2);
  EXPECT_THAT((*d)->description(), HasSubstr("5 frames, its own odometry, with ground truth"));
}

TEST_F(DatasetTest, FolderWithoutSideFilesUsesARateAndVisualOdometry) {
  for (int i = 0; i < 4; ++i) WriteImage("a" + std::to_string(i) + ".jpg", 10, 3);
  dataset::DatasetOptions options;
  options.rate_hz = 4;
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = dataset::OpenDataset(dir_.string(), options);
  ASSERT_THAT(d, IsOk());
  EXPECT_EQ((*d)->timestamps()[2], 0.5);
  EXPECT_TRUE((*d)->odometry().empty());
  EXPECT_FALSE((*d)->has_ground_truth());
  dataset::DatasetFrame frame;
  ASSERT_TRUE((*d)->Read(0, &frame).ok());
  EXPECT_EQ(frame.view().format, PixelFormat::kBgr8);
}

TEST_F(DatasetTest, BadSideFilesNameTheFileAndLine) {
  for (int i = 0; i < 3; ++i) WriteImage(std::to_string(i) + ".png", 0);
  WriteFile("odometry.csv", "0 0 0\n1 0 0\n");
  EXPECT_THAT(dataset::OpenDataset(dir_.string(), {}).status().message(),
              HasSubstr("odometry.csv has 2 rows for 3 frames"));
  WriteFile("odometry.csv", "0 0 0\n1 zero 0\n2 0 0\n");
  EXPECT_THAT(dataset::OpenDataset(dir_.string(), {}).status().message(),
              HasSubstr("odometry.csv:2: \"zero\" is not a finite"));
  WriteFile("odometry.csv", "0 0 0\n1 0 0\n1 0 0\n");
  EXPECT_THAT(dataset::OpenDataset(dir_.string(), {}).status().message(),
              HasSubstr("odometry.csv:3: timestamps must increase"));
  WriteFile("odometry.csv", "0 0 0\n1 0 0\n2 0 0\n");
  WriteFile("groundtruth.txt", "0 0 0 0 0 0 1\n");
  EXPECT_THAT(dataset::OpenDataset(dir_.string(), {}).status().message(),
              HasSubstr("groundtruth.txt:1: expected 8 values"));
  fs::remove(dir_ / "groundtruth.txt");
  dataset::DatasetOptions gt_odometry;
  gt_odometry.odometry = dataset::OdometrySource::kGroundTruth;
  EXPECT_THAT(dataset::OpenDataset(dir_.string(), gt_odometry).status().message(), HasSubstr("has no ground truth"));
  EXPECT_THAT(dataset::OpenDataset((dir_ / "missing").string(), {}), StatusIs(absl::StatusCode::kNotFound));
  WriteFile("broken.png", "not a png");
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = dataset::OpenDataset(dir_.string(), {});
  ASSERT_FALSE(d.ok());  // 4 images now, 3 odometry rows
  fs::remove(dir_ / "odometry.csv");
  d = dataset::OpenDataset(dir_.string(), {});
  ASSERT_THAT(d, IsOk());
  dataset::DatasetFrame frame;
  EXPECT_THAT((*d)->Read(3, &frame).message(), HasSubstr("cannot decode"));
}

TEST_F(DatasetTest, TumLayoutPairsImagesWithGroundTruthByTime) {
  WriteImage("rgb/1.00.png", 1, 3);
  WriteImage("rgb/1.03.png", 2, 3);
  WriteImage("rgb/5.00.png", 3, 3);
  WriteFile("rgb.txt", "# color images\n1.00 rgb/1.00.png\n1.03 rgb/1.03.png\n5.00 rgb/5.00.png\n");
  // The camera looks along world +y at the second frame (optical axis z mapped to y).
  WriteFile("groundtruth.txt", "1.005 0 0 1 0 0 0 1\n1.031 2 3 1 -0.7071068 0 0 0.7071068\n");
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = dataset::OpenDataset(dir_.string(), {});
  ASSERT_THAT(d, IsOk());
  EXPECT_EQ((*d)->format(), dataset::DatasetFormat::kTum);
  ASSERT_EQ((*d)->size(), 3u);
  ASSERT_TRUE((*d)->truth()[1].has_value());
  EXPECT_EQ((*d)->truth()[1]->x, 2);
  EXPECT_EQ((*d)->truth()[1]->y, 3);
  EXPECT_NEAR((*d)->truth()[1]->theta, M_PI / 2, 1e-6);
  EXPECT_FALSE((*d)->truth()[2].has_value());  // nothing within 0.02 s
  WriteFile("rgb.txt", "1.00 rgb/1.00.png extra\n");
  EXPECT_THAT(dataset::OpenDataset(dir_.string(), {}).status().message(), HasSubstr("rgb.txt:1"));
}

TEST_F(DatasetTest, VideoFilesWithSideFiles) {
  const std::string video = (dir_ / "clip.avi").string();
  {
    cv::VideoWriter writer(video, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10, cv::Size(64, 48));
    ASSERT_TRUE(writer.isOpened());
    for (int i = 0; i < 12; ++i) writer.write(cv::Mat(48, 64, CV_8UC3, cv::Scalar::all(20 * i)));
  }
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = dataset::OpenDataset(video, {});
  ASSERT_THAT(d, IsOk());
  EXPECT_EQ((*d)->format(), dataset::DatasetFormat::kVideo);
  ASSERT_EQ((*d)->size(), 12u);
  EXPECT_NEAR((*d)->timestamps()[10] - (*d)->timestamps()[0], 1.0, 1e-6);
  dataset::DatasetFrame frame;
  ASSERT_TRUE((*d)->Read(7, &frame).ok());
  EXPECT_NEAR(frame.image.at<cv::Vec3b>(10, 10)[0], 140, 6);  // JPEG is lossy
  ASSERT_TRUE((*d)->Read(2, &frame).ok());                    // seeking back works too
  EXPECT_NEAR(frame.image.at<cv::Vec3b>(10, 10)[0], 40, 6);
  std::string rows;
  for (int i = 0; i < 12; ++i) rows += std::to_string(0.2 * i) + " 1.5 0\n";
  WriteFile("odometry.csv", rows);
  d = dataset::OpenDataset(video, {});
  ASSERT_THAT(d, IsOk());
  EXPECT_NEAR((*d)->timestamps()[5], 1.0, 1e-9);  // the odometry's clock
  EXPECT_EQ((*d)->odometry()[3].v_trans, 1.5);
}

// --first, --step and --count were ignored for the built-in loop: --count 200 streamed all
// of its frames.
TEST(DatasetArgsTest, TheBuiltInLoopTakesFirstStepAndCount) {
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> full = cli::OpenDatasetFromArgs(cli::DatasetArgs());
  ASSERT_THAT(full, IsOk());
  cli::DatasetArgs some;
  some.first = 10;
  some.step = 3;
  some.count = 200;
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> subset = cli::OpenDatasetFromArgs(some);
  ASSERT_THAT(subset, IsOk());
  ASSERT_EQ((*subset)->size(), 200u);
  EXPECT_THAT((*subset)->description(), HasSubstr("200 of its frames, from 10 every 3"));
  for (size_t k : {size_t{0}, size_t{1}, size_t{199}}) {
    const size_t i = 10 + 3 * k;
    EXPECT_EQ((*subset)->timestamps()[k], (*full)->timestamps()[i]) << k;
    EXPECT_EQ((*subset)->odometry()[k].v_trans, (*full)->odometry()[i].v_trans) << k;
    EXPECT_EQ((*subset)->truth()[k]->x, (*full)->truth()[i]->x) << k;
    dataset::DatasetFrame a, b;
    ASSERT_THAT((*subset)->Read(k, &a), IsOk());
    ASSERT_THAT((*full)->Read(i, &b), IsOk());
    EXPECT_EQ(cv::countNonZero(a.image != b.image), 0) << "frame " << k << " is not the loop's frame " << i;
  }
  cli::DatasetArgs beyond;
  beyond.first = 100000;
  EXPECT_THAT(cli::OpenDatasetFromArgs(beyond), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("beyond")));
}

TEST(DatasetArgsTest, SeedsWithNoNoiseToDrawAreSaidToBeTheSame) {
  cli::DatasetArgs args;
  args.path = "frames/";
  args.odometry = "groundtruth";
  args.seeds = "1-5";
  ASSERT_TRUE(cli::SeedsWithoutNoise(args).has_value());
  EXPECT_THAT(*cli::SeedsWithoutNoise(args), HasSubstr("--trans-sigma"));
  args.noise.rot_bias = 0.002;  // the same bias for every seed
  EXPECT_TRUE(cli::SeedsWithoutNoise(args).has_value());
  args.noise.trans_sigma = 0.2;
  EXPECT_FALSE(cli::SeedsWithoutNoise(args).has_value());
  cli::DatasetArgs loop;  // the built-in loop draws noise of its own
  loop.seeds = "1-5";
  EXPECT_FALSE(cli::SeedsWithoutNoise(loop).has_value());
  cli::DatasetArgs once = args;
  once.noise = {};
  once.seeds.clear();
  EXPECT_FALSE(cli::SeedsWithoutNoise(once).has_value());
}

TEST(DatasetRealDataTest, KittiClipWithPosesAndCalibration) {
  if (!ratslam::testing::RequireSharedData("kitti_clips/sequences/06")) GTEST_SKIP();
  dataset::DatasetOptions options;
  options.odometry = dataset::OdometrySource::kGroundTruth;
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d =
      dataset::OpenDataset(ratslam::testing::SharedDataPath("kitti_clips/sequences/06"), options);
  ASSERT_THAT(d, IsOk());
  EXPECT_EQ((*d)->format(), dataset::DatasetFormat::kKitti);
  ASSERT_EQ((*d)->size(), 51u);
  EXPECT_NEAR((*d)->timestamps()[1], 0.1044989, 1e-9);
  ASSERT_TRUE((*d)->camera_fov_deg().has_value());
  EXPECT_NEAR(*(*d)->camera_fov_deg(), 81.8, 1.0);
  // The car drives forward: along +x of the planar frame, at a car's speed.
  ASSERT_TRUE((*d)->truth()[50].has_value());
  EXPECT_GT((*d)->truth()[50]->x, 20);
  EXPECT_LT(std::fabs((*d)->truth()[50]->y), 0.2 * (*d)->truth()[50]->x);
  double speed = 0;
  for (const Odometry& o : (*d)->odometry()) speed += o.v_trans;
  speed /= 50;
  EXPECT_GT(speed, 5);
  EXPECT_LT(speed, 25);
  dataset::DatasetFrame frame;
  ASSERT_TRUE((*d)->Read(10, &frame).ok());
  EXPECT_EQ(frame.image.cols, 1226);
  EXPECT_EQ(frame.view().format, PixelFormat::kGray8);
  dataset::DatasetOptions colour;
  colour.kitti_camera = "image_2";
  EXPECT_THAT(
      dataset::OpenDataset(ratslam::testing::SharedDataPath("kitti_clips/sequences/06"), colour).status().message(),
      HasSubstr("image_2"));
}

TEST(DatasetRealDataTest, NordlandWithSubsets) {
  if (!ratslam::testing::RequireSharedData("nordland/summer")) GTEST_SKIP();
  dataset::DatasetOptions options;
  options.first = 100;
  options.step = 10;
  options.count = 20;
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d =
      dataset::OpenDataset(ratslam::testing::SharedDataPath("nordland/summer"), options);
  ASSERT_THAT(d, IsOk());
  EXPECT_EQ((*d)->format(), dataset::DatasetFormat::kNordland);
  ASSERT_EQ((*d)->size(), 20u);
  EXPECT_EQ((*d)->truth()[1]->x, 110);  // ground truth: the frame's place along the line
  EXPECT_FALSE((*d)->truth_is_position()) << "a trajectory error against place indices means nothing";
  EXPECT_NEAR((*d)->timestamps()[1] - (*d)->timestamps()[0], 10 / 2.5, 1e-9);
  dataset::DatasetFrame frame;
  ASSERT_TRUE((*d)->Read(0, &frame).ok());
  EXPECT_EQ(frame.name, "images-01010.png");
  EXPECT_EQ(frame.image.cols, 64);
}

}  // namespace
}  // namespace ratslam::eval
