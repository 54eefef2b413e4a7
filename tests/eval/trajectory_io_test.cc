#include "dataset/trajectory_io.h"

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam::eval {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

class TrajectoryIoTest : public ::testing::Test {
 protected:
  std::string Write(const std::string& name, const std::string& text) {
    const std::string path = (std::filesystem::path(::testing::TempDir()) / name).string();
    std::ofstream(path) << text;
    return path;
  }
};

TEST_F(TrajectoryIoTest, ReadsTumFilesAsTumsToolsDo) {
  const std::string path = Write("a.tum",
                                 "# timestamp tx ty tz qx qy qz qw\n"
                                 "\n"
                                 "1.0 1 2 3 0 0 0 1\n"
                                 "2.0,4,5,6,0,0,0.7071068,0.7071068\n"
                                 "3.0\t7 8 9 0 0 0 2\n");
  absl::StatusOr<dataset::Trajectory> t = dataset::ReadTumTrajectory(path);
  ASSERT_THAT(t, IsOk());
  ASSERT_EQ(t->size(), 3u);
  EXPECT_EQ(t->stamps[1], 2.0);
  EXPECT_EQ(t->positions[1], Eigen::Vector3d(4, 5, 6));
  EXPECT_NEAR(t->orientations[1].z(), std::sqrt(0.5), 1e-7);
  EXPECT_NEAR(t->orientations[2].norm(), 1.0, 1e-12);  // normalised
  EXPECT_EQ(dataset::DetectTrajectoryFormat(path).value(), dataset::TrajectoryFormat::kTum);
}

TEST_F(TrajectoryIoTest, RepeatedTimestampsKeepTheLaterLine) {
  absl::StatusOr<dataset::Trajectory> t = dataset::ReadTumTrajectory(
      Write("r.tum", "1 0 0 0 0 0 0 1\n2 1 1 1 0 0 0 1\n2 5 5 5 0 0 0 1\n3 0 0 0 0 0 0 1\n"));
  ASSERT_TRUE(t.ok());
  ASSERT_EQ(t->size(), 3u);
  EXPECT_EQ(t->positions[1], Eigen::Vector3d(5, 5, 5));
  EXPECT_EQ(t->repeated_stamps, 1u);
}

TEST_F(TrajectoryIoTest, BadLinesNameTheFileAndLine) {
  const std::string short_line = Write("s.tum", "1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n");
  EXPECT_THAT(dataset::ReadTumTrajectory(short_line).status().message(), HasSubstr("s.tum:2: expected 8 values"));
  const std::string word = Write("w.tum", "# header\n1 0 0 zero 0 0 0 1\n");
  EXPECT_THAT(dataset::ReadTumTrajectory(word).status().message(),
              HasSubstr("w.tum:2: \"zero\" is not a finite number"));
  const std::string nan = Write("n.tum", "1 0 0 nan 0 0 0 1\n");
  EXPECT_THAT(dataset::ReadTumTrajectory(nan).status().message(), HasSubstr("n.tum:1"));
  const std::string zero_q = Write("q.tum", "1 0 0 0 0 0 0 0\n");
  EXPECT_THAT(dataset::ReadTumTrajectory(zero_q).status().message(), HasSubstr("quaternion is zero"));
  EXPECT_THAT(dataset::ReadTumTrajectory(Write("e.tum", "# nothing\n")).status().message(), HasSubstr("no poses"));
  EXPECT_THAT(dataset::ReadTumTrajectory("/nonexistent.tum"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(dataset::ReadKittiTrajectory(Write("k.txt", "1 0 0 0 0 1 0 0 0 0 1\n")).status().message(),
              HasSubstr("k.txt:1: expected 12 values"));
  EXPECT_THAT(dataset::DetectTrajectoryFormat(Write("x.txt", "1 2 3\n")).status().message(),
              HasSubstr("neither TUM (8) nor KITTI (12)"));
}

TEST_F(TrajectoryIoTest, ReadsKittiPosesWithOptionalTimes) {
  const std::string poses = Write("p.txt",
                                  "1 0 0 1 0 1 0 2 0 0 1 3\n"
                                  "0 -1 0 4 1 0 0 5 0 0 1 6\n");
  absl::StatusOr<dataset::Trajectory> t = dataset::ReadKittiTrajectory(poses);
  ASSERT_THAT(t, IsOk());
  EXPECT_TRUE(t->stamps.empty());
  EXPECT_EQ(t->positions[1], Eigen::Vector3d(4, 5, 6));
  EXPECT_NEAR(t->orientations[1].toRotationMatrix()(1, 0), 1.0, 1e-12);
  EXPECT_EQ(dataset::DetectTrajectoryFormat(poses).value(), dataset::TrajectoryFormat::kKitti);
  absl::StatusOr<dataset::Trajectory> timed = dataset::ReadKittiTrajectory(poses, Write("t.txt", "0.0\n0.1\n"));
  ASSERT_TRUE(timed.ok());
  EXPECT_EQ(timed->stamps[1], 0.1);
  EXPECT_THAT(dataset::ReadKittiTrajectory(poses, Write("t1.txt", "0.0\n")).status().message(),
              HasSubstr("has 1 timestamps for the 2 poses"));
  EXPECT_THAT(dataset::ReadKittiTrajectory(poses, Write("t2.txt", "0.1\n0.1\n")).status().message(),
              HasSubstr("t2.txt:2: timestamps must increase"));
}

TEST(TrajectoryIoRealDataTest, ReadsTheSharedTrajectories) {
  if (!ratslam::testing::RequireSharedData("trajectories")) GTEST_SKIP();
  const std::string dir = ratslam::testing::SharedDataPath("trajectories/");
  absl::StatusOr<dataset::Trajectory> kitti =
      dataset::ReadKittiTrajectory(dir + "KITTI_00_gt.txt", dir + "KITTI_00_gt_times.txt");
  ASSERT_THAT(kitti, IsOk());
  EXPECT_EQ(kitti->size(), 4541u);
  EXPECT_EQ(kitti->stamps.size(), 4541u);
  absl::StatusOr<dataset::Trajectory> tum = dataset::ReadTumTrajectory(dir + "fr2_desk_groundtruth.txt");
  ASSERT_THAT(tum, IsOk());
  EXPECT_EQ(tum->size() + tum->repeated_stamps, 20957u);  // 20960 lines, 3 comments
  EXPECT_EQ(tum->repeated_stamps, 1u);
}

}  // namespace
}  // namespace ratslam::eval
