#include "eval/ate.h"

#include <cmath>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam::eval {
namespace {

using ::ratslam::testing::IsOk;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::Pair;

dataset::Trajectory Helix(size_t n) {
  dataset::Trajectory t;
  for (size_t i = 0; i < n; ++i) {
    const double a = 0.3 * static_cast<double>(i);
    t.stamps.push_back(0.1 * static_cast<double>(i));
    t.positions.emplace_back(5 * std::cos(a), 3 * std::sin(a), 0.2 * a);
    t.orientations.push_back(Eigen::Quaterniond::Identity());
  }
  return t;
}

dataset::Trajectory Transformed(const dataset::Trajectory& t, double scale, const Eigen::Matrix3d& r,
                                const Eigen::Vector3d& shift) {
  dataset::Trajectory out = t;
  for (Eigen::Vector3d& p : out.positions) p = scale * r * p + shift;
  return out;
}

const Eigen::Matrix3d kRotation =
    (Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(-0.3, Eigen::Vector3d::UnitX()))
        .toRotationMatrix();

TEST(AteTest, RigidMotionIsAlignedAway) {
  const dataset::Trajectory gt = Helix(40);
  const dataset::Trajectory est = Transformed(gt, 1.0, kRotation, {3, -2, 1});
  absl::StatusOr<AteResult> se3 = ComputeAte(gt, est, {Alignment::kSe3});
  ASSERT_THAT(se3, IsOk());
  EXPECT_EQ(se3->n, 40u);
  EXPECT_LT(se3->max, 1e-9);
  absl::StatusOr<AteResult> none = ComputeAte(gt, est, {Alignment::kNone});
  EXPECT_GT(none->mean, 1.0);
}

TEST(AteTest, Sim3RemovesScaleAndReportsIt) {
  const dataset::Trajectory gt = Helix(40);
  const dataset::Trajectory est = Transformed(gt, 2.5, kRotation, {3, -2, 1});  // a monocular estimate
  absl::StatusOr<AteResult> sim3 = ComputeAte(gt, est, {Alignment::kSim3});
  ASSERT_TRUE(sim3.ok());
  EXPECT_LT(sim3->max, 1e-9);
  EXPECT_NEAR(sim3->scale, 1 / 2.5, 1e-12);
  EXPECT_GT(ComputeAte(gt, est, {Alignment::kSe3})->mean, 1.0);
}

TEST(AteTest, StatisticsOfAConstantOffset) {
  const dataset::Trajectory gt = Helix(11);
  const dataset::Trajectory est = Transformed(gt, 1.0, Eigen::Matrix3d::Identity(), {1, 2, 2});
  absl::StatusOr<AteResult> e = ComputeAte(gt, est, {Alignment::kNone});
  ASSERT_TRUE(e.ok());
  EXPECT_NEAR(e->rmse, 3, 1e-12);
  EXPECT_NEAR(e->mean, 3, 1e-12);
  EXPECT_NEAR(e->median, 3, 1e-12);
  EXPECT_NEAR(e->std, 0, 1e-12);
  EXPECT_NEAR(e->min, 3, 1e-12);
  EXPECT_NEAR(e->sse, 99, 1e-9);
}

TEST(AteTest, StatisticsOfUnequalErrors) {
  // Errors 0, 1, 2, 3 along x with no alignment: mean 1.5, median 1.5, rmse sqrt(3.5),
  // population std sqrt(1.25).
  dataset::Trajectory gt, est;
  for (int i = 0; i < 4; ++i) {
    gt.positions.emplace_back(0, 0, 0);
    est.positions.emplace_back(i, 0, 0);
    gt.orientations.push_back(Eigen::Quaterniond::Identity());
    est.orientations.push_back(Eigen::Quaterniond::Identity());
  }
  absl::StatusOr<AteResult> e = ComputeAte(gt, est, {Alignment::kNone});
  ASSERT_TRUE(e.ok());
  EXPECT_DOUBLE_EQ(e->mean, 1.5);
  EXPECT_DOUBLE_EQ(e->median, 1.5);
  EXPECT_DOUBLE_EQ(e->rmse, std::sqrt(3.5));
  EXPECT_DOUBLE_EQ(e->std, std::sqrt(1.25));
  EXPECT_EQ(e->min, 0);
  EXPECT_EQ(e->max, 3);
}

TEST(AteTest, PlanarPosesAreComparedInThePlane) {
  std::vector<Pose2D> truth, moved, stretched;
  for (int i = 0; i < 50; ++i) {
    const Pose2D p{std::cos(i * 0.2) * 10, std::sin(i * 0.3) * 5, 0};
    truth.push_back(p);
    const double a = 1.1, c = std::cos(a), s = std::sin(a);
    moved.push_back({c * p.x - s * p.y + 7, s * p.x + c * p.y - 3, 0});
    stretched.push_back({1.2 * p.x, p.y, 0});
  }
  EXPECT_LT(ComputePlanarAte(truth, moved).value().max, 1e-9);
  EXPECT_GT(ComputePlanarAte(truth, stretched).value().mean, 0.1);
  // Alignment cannot remove a wrong spacing: errors 1, 1, 2 after centring.
  absl::StatusOr<AteResult> three =
      ComputePlanarAte({{0, 0, 0}, {1, 0, 0}, {2, 0, 0}}, {{0, 0, 0}, {1, 0, 0}, {5, 0, 0}});
  ASSERT_THAT(three, IsOk());
  EXPECT_NEAR(three->median, 1.0, 1e-9);
  EXPECT_NEAR(three->max, 2.0, 1e-9);
}

// core's tests measure maps by testing::AlignedMeanError, so as not to link eval: it is
// the planar ATE's mean.
TEST(AteTest, TheCoreTestsAlignedMeanErrorIsThePlanarAtesMean) {
  std::vector<Pose2D> truth, moved, stretched, noisy;
  for (int i = 0; i < 50; ++i) {
    const Pose2D p{std::cos(i * 0.2) * 10, std::sin(i * 0.3) * 5, 0};
    truth.push_back(p);
    const double a = 1.1, c = std::cos(a), s = std::sin(a);
    moved.push_back({c * p.x - s * p.y + 7, s * p.x + c * p.y - 3, 0});
    stretched.push_back({1.2 * p.x, p.y, 0});
    noisy.push_back({c * p.x - s * p.y + 0.3 * std::sin(i * 7.0), s * p.x + c * p.y + 0.2 * std::cos(i * 5.0), 0});
  }
  for (const std::vector<Pose2D>* estimate : {&truth, &moved, &stretched, &noisy}) {
    EXPECT_DOUBLE_EQ(::ratslam::testing::AlignedMeanError(truth, *estimate),
                     ComputePlanarAte(truth, *estimate).value().mean);
  }
  EXPECT_GT(::ratslam::testing::AlignedMeanError(truth, noisy), 0.1);
}

TEST(AteTest, TimeAssociationIsGreedyByDifferenceAndUnique) {
  // Candidates below 0.02 s, smallest difference first: (g1, e1) 0.001, (g0, e0) 0.004,
  // (g2, e2) 0.0075; every other candidate reuses a stamp. g3 is left without a partner
  // and e3 (0.05) is exactly 0.02 away from g3, which is not less than max_dt.
  const std::vector<double> gt = {0.00, 0.01, 0.02, 0.03};
  const std::vector<double> est = {0.004, 0.011, 0.0125, 0.05};
  EXPECT_THAT(dataset::AssociateByTime(gt, est, 0.02), ElementsAre(Pair(0, 0), Pair(1, 1), Pair(2, 2)));
  // An offset shifts the estimate's clock.
  EXPECT_THAT(dataset::AssociateByTime(gt, {1.0, 1.01}, 0.005, -1.0), ElementsAre(Pair(0, 0), Pair(1, 1)));
  // Unsorted estimates are fine.
  EXPECT_THAT(dataset::AssociateByTime(gt, {0.031, 0.001}, 0.005), ElementsAre(Pair(0, 1), Pair(3, 0)));
}

TEST(AteTest, ImpossibleComparisonsFailClearly) {
  const dataset::Trajectory gt = Helix(10);
  dataset::Trajectory shorter = Helix(9);
  shorter.stamps.clear();
  dataset::Trajectory untimed = gt;
  untimed.stamps.clear();
  EXPECT_THAT(ComputeAte(untimed, shorter, {}).status().message(), HasSubstr("10 and 9 poses"));
  dataset::Trajectory later = gt;
  for (double& t : later.stamps) t += 100;
  EXPECT_THAT(ComputeAte(gt, later, {}).status().message(), HasSubstr("--max-dt"));
  dataset::Trajectory still = gt;
  for (Eigen::Vector3d& p : still.positions) p.setZero();
  EXPECT_THAT(ComputeAte(gt, still, {Alignment::kSim3}).status().message(), HasSubstr("degenerate"));
}

// The trajectories of ../shared/data/trajectories against the established tools. The
// reference figures were computed with evo (MichaelGrupp/evo at 26d0953, core modules:
// APE translation part after `align(correct_scale=...)`, association max_diff 0.01) and,
// for max_dt 0.02, with TUM's evaluate_ate.py procedure (associate.py's greedy matching,
// Horn alignment). Agreement is required to at least 5 significant digits; we check 1e-7.
struct Reference {
  const char* gt;
  const char* est;
  Alignment alignment;
  double max_dt;
  size_t n;
  double rmse, mean, median, std, min, max;
};

const Reference kReferences[] = {
    {"KITTI_00_gt.txt", "KITTI_00_ORB.txt", Alignment::kNone, 0, 4541, 7.79028888, 7.0117504, 6.80163167, 3.39469545,
     4.00000006e-09, 13.4585088},
    {"KITTI_00_gt.txt", "KITTI_00_ORB.txt", Alignment::kSe3, 0, 4541, 1.30344971, 1.15699713, 1.06562477, 0.600282269,
     0.0693132202, 3.58794912},
    {"KITTI_00_gt.txt", "KITTI_00_ORB.txt", Alignment::kSim3, 0, 4541, 0.937709074, 0.872692632, 0.844691013,
     0.343082901, 0.179514667, 2.69349986},
    {"KITTI_00_gt.txt", "KITTI_00_SPTAM.txt", Alignment::kSe3, 0, 4541, 3.73848791, 3.49097663, 3.64258464, 1.33767484,
     0.694787347, 7.76897741},
    {"KITTI_00_gt.txt", "KITTI_00_SPTAM.txt", Alignment::kSim3, 0, 4541, 3.63529356, 3.35730578, 3.47986376, 1.3942228,
     0.226992814, 7.29183103},
    {"fr2_desk_groundtruth.txt", "fr2_desk_ORB.txt", Alignment::kNone, 0.01, 2174, 3.17399354, 2.94969389, 2.59464246,
     1.17198164, 1.46034428, 5.06673506},
    {"fr2_desk_groundtruth.txt", "fr2_desk_ORB.txt", Alignment::kSe3, 0.01, 2174, 0.00811897756, 0.00749177687,
     0.00741462983, 0.00312906951, 0.000349636198, 0.0242995937},
    {"fr2_desk_groundtruth.txt", "fr2_desk_ORB.txt", Alignment::kSim3, 0.01, 2174, 0.00612316303, 0.00558619732,
     0.00530522508, 0.00250749377, 0.00018979581, 0.0214767856},
    {"fr2_desk_groundtruth.txt", "fr2_desk_ORB.txt", Alignment::kSe3, 0.02, 2223, 0.00814396717, 0.00751445923,
     0.00743156511, 0.00313960247, 0.00033218388, 0.0243289894},
    {"freiburg1_xyz-groundtruth.txt", "freiburg1_xyz-rgbdslam.txt", Alignment::kSe3, 0.01, 785, 0.0134700888,
     0.0120244987, 0.0111831868, 0.00607080921, 0.000955046181, 0.0347595459},
    {"freiburg1_xyz-groundtruth.txt", "freiburg1_xyz-rgbdslam.txt", Alignment::kSim3, 0.01, 785, 0.0133893849,
     0.0119868896, 0.0111338991, 0.00596574432, 0.000732706705, 0.0348461449},
    {"freiburg1_xyz-groundtruth.txt", "freiburg1_xyz-rgbdslam.txt", Alignment::kSe3, 0.02, 786, 0.0134734678,
     0.0120294764, 0.0111757511, 0.00606844556, 0.000938702721, 0.0347272017},
};

TEST(AteRealDataTest, AgreesWithEvoAndTumsEvaluateAte) {
  if (!ratslam::testing::RequireSharedData("trajectories")) GTEST_SKIP();
  const std::string dir = ratslam::testing::SharedDataPath("trajectories/");
  for (const Reference& r : kReferences) {
    const bool kitti = r.max_dt == 0;
    absl::StatusOr<dataset::Trajectory> gt =
        kitti ? dataset::ReadKittiTrajectory(dir + r.gt) : dataset::ReadTumTrajectory(dir + r.gt);
    absl::StatusOr<dataset::Trajectory> est =
        kitti ? dataset::ReadKittiTrajectory(dir + r.est) : dataset::ReadTumTrajectory(dir + r.est);
    ASSERT_TRUE(gt.ok() && est.ok());
    AteOptions options;
    options.alignment = r.alignment;
    options.max_dt = r.max_dt;
    absl::StatusOr<AteResult> e = ComputeAte(*gt, *est, options);
    ASSERT_THAT(e, IsOk());
    const std::string what = std::string(r.est) + " align " + std::to_string(static_cast<int>(r.alignment));
    EXPECT_EQ(e->n, r.n) << what;
    auto close = [&](double got, double want, const char* name) {
      EXPECT_NEAR(got, want, std::max(1e-7 * std::fabs(want), 1e-15)) << what << " " << name;
    };
    close(e->rmse, r.rmse, "rmse");
    close(e->mean, r.mean, "mean");
    close(e->median, r.median, "median");
    close(e->std, r.std, "std");
    close(e->max, r.max, "max");
    if (r.min > 1e-6) close(e->min, r.min, "min");  // the near-zero first pose is rounding
  }
}

}  // namespace
}  // namespace ratslam::eval
