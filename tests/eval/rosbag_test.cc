// ROS 1 bags as datasets: bags written by Debian's python3-rosbag (tests/eval/write_bag.py)
// from real frames, read back through librosbag_storage.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <future>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "cli/dataset_args.h"
#include "core/engine.h"
#include "core/options.h"
#include "dataset/dataset.h"
#include "dataset/rosbag_dataset.h"
#include "eval/offline_run.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "sqlite3.h"
#include "tests/test_util.h"

namespace ratslam::eval {
namespace {

namespace fs = std::filesystem;
using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;

// --- What needs no bag: topic names and OpenRatSLAM's pairing. ---

TEST(RosbagTopicsTest, NamesResolveUnderTheRootAsRosResolvesThem) {
  EXPECT_EQ(dataset::TopicUnderRoot("irat_red", "camera/image"), "/irat_red/camera/image");
  EXPECT_EQ(dataset::TopicUnderRoot("/newcollege/", "odom"), "/newcollege/odom");
  EXPECT_EQ(dataset::TopicUnderRoot("//a//b/", "/odom"), "/a/b/odom");
  EXPECT_EQ(dataset::TopicUnderRoot("", "camera/image"), "/camera/image");
}

TEST(RosbagPairingTest, OdometryIsIntegratedBetweenImagesAsOpenRatSlamDoes) {
  // Odometry at 4 Hz, images at 1 Hz; each message counts over the time since the one
  // before it. The first message only starts the clock; motion after the last image is lost.
  const std::vector<dataset::bag::TwistSample> odometry = {{0.0, 0, 9, 9},    {0.25, 0, 1, 0.1}, {0.5, 0, 1, 0.1},
                                                           {0.75, 0, 2, 0.2}, {1.0, 0, 2, 0.2},  {1.5, 0, 4, -0.4},
                                                           {2.0, 0, 4, 0.0},  {2.5, 0, 8, 8}};
  const std::vector<double> images = {0.1, 1.1, 2.1};
  const std::vector<size_t> before = {1, 5, 7};  // messages that arrived before each image
  absl::StatusOr<std::vector<Odometry>> paired = dataset::PairOdometryWithImages(images, before, odometry, "/odom");
  ASSERT_THAT(paired, IsOk());
  ASSERT_EQ(paired->size(), 3u);
  EXPECT_EQ((*paired)[0].v_trans, 0);  // the first frame's motion is never used
  // Frame 1: 0.25 * (1 + 1 + 2 + 2) = 1.5 m and 0.15 rad over the 1 s since frame 0.
  EXPECT_NEAR((*paired)[1].v_trans, 1.5, 1e-12);
  EXPECT_NEAR((*paired)[1].v_rot, 0.15, 1e-12);
  // Frame 2: 0.5 * (4 + 4) = 4 m, 0.5 * -0.4 = -0.2 rad.
  EXPECT_NEAR((*paired)[2].v_trans, 4.0, 1e-12);
  EXPECT_NEAR((*paired)[2].v_rot, -0.2, 1e-12);

  std::vector<dataset::bag::TwistSample> backwards = odometry;
  backwards[3].stamp = 0.3;
  EXPECT_THAT(
      dataset::PairOdometryWithImages(images, before, backwards, "/odom"),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("message 3 on /odom is stamped 0.3, before message 2")));
}

TEST(RosbagPairingTest, AStepKeepsTheWholePath) {
  const std::vector<double> stamps = {0, 1, 2, 4, 5};
  const std::vector<Odometry> odometry = {{0, 0}, {1, 0.1}, {2, 0.2}, {3, 0}, {0.5, 0.5}};
  const std::vector<Odometry> kept = dataset::KeepOdometry(stamps, odometry, {0, 2, 4});
  ASSERT_EQ(kept.size(), 3u);
  EXPECT_NEAR(kept[1].v_trans, (1 + 2) / 2.0, 1e-12);
  EXPECT_NEAR(kept[1].v_rot, (0.1 + 0.2) / 2.0, 1e-12);
  EXPECT_NEAR(kept[2].v_trans, (3 * 2 + 0.5) / 3.0, 1e-12);
  // Consecutive frames keep their odometry bit for bit.
  EXPECT_EQ(dataset::KeepOdometry(stamps, odometry, {1, 2})[1].v_rot, 0.2);
}

#if defined(RATSLAM_HAVE_ROS1) || defined(RATSLAM_HAVE_ROS2_BAG)
// What the ROS 1 and ROS 2 bag tests share: a temp folder of their own, and pictures.
class BagTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const ::testing::TestInfo* test = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::path(::testing::TempDir()) / absl::StrCat(test->test_suite_name(), "_", test->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  static std::vector<uint8_t> Png(const cv::Mat& image) {
    std::vector<uint8_t> bytes;
    EXPECT_TRUE(cv::imencode(".png", image, bytes));
    return bytes;
  }
  // A 32x24 picture with something in it, different for each `seed`.
  static cv::Mat Picture(int seed, int channels = 1) {
    cv::Mat image(24, 32, channels == 1 ? CV_8UC1 : CV_8UC3);
    cv::RNG rng(static_cast<uint64_t>(seed) + 1);
    rng.fill(image, cv::RNG::UNIFORM, 0, 256);
    cv::circle(image, {seed % 32, 12}, 5, cv::Scalar::all(seed % 256), -1);
    return image;
  }

  fs::path dir_;
};

// The same frames through a bag and through a folder: the same map, bit for bit.
struct Mapped {
  std::vector<FrameRecord> frames;
  size_t landmarks = 0, experiences = 0;
};

Mapped MapDataset(dataset::Dataset& dataset, const std::string& config) {
  absl::StatusOr<RatSlamOptions> options = LoadOptionsFile(ratslam::testing::SourcePath(config));
  EXPECT_THAT(options, IsOk());
  auto engine = std::move(*Engine::Create(*options));
  auto map = engine->NewMap();
  Agent agent = engine->NewAgent();
  RunOptions run_options;
  run_options.progress = false;
  absl::StatusOr<RunResult> run = RunDataset(*engine, *map, agent, dataset, run_options);
  EXPECT_THAT(run, IsOk());
  const RunSummary summary = Summarise(*map, *run, Alignment::kSe3);
  return {run.ok() ? run->frames : std::vector<FrameRecord>{}, summary.landmarks, summary.experiences};
}

// Writes `dataset`'s frames as a folder (PNG, odometry.csv with every digit).
void WriteFolder(dataset::Dataset& dataset, const fs::path& folder) {
  fs::create_directories(folder);
  std::ofstream csv(folder / "odometry.csv");
  csv << "t,v_trans,v_rot\n";
  for (size_t i = 0; i < dataset.size(); ++i) {
    dataset::DatasetFrame frame;
    ASSERT_THAT(dataset.Read(i, &frame), IsOk());
    ASSERT_TRUE(cv::imwrite((folder / absl::StrFormat("%05d.png", i)).string(), frame.image));
    csv << absl::StrFormat("%.17g,%.17g,%.17g\n", frame.timestamp, frame.odometry->v_trans, frame.odometry->v_rot);
  }
}

void ExpectSameMap(const Mapped& bag, const Mapped& folder) {
  EXPECT_EQ(bag.landmarks, folder.landmarks);
  EXPECT_EQ(bag.experiences, folder.experiences);
  ASSERT_EQ(bag.frames.size(), folder.frames.size());
  for (size_t i = 0; i < bag.frames.size(); ++i) {
    const FrameResult& a = bag.frames[i].result;
    const FrameResult& b = folder.frames[i].result;
    ASSERT_EQ(a.landmark.kind, b.landmark.kind) << "frame " << i;
    ASSERT_EQ(a.landmark.id, b.landmark.id) << "frame " << i;
    ASSERT_EQ(a.experience_id, b.experience_id) << "frame " << i;
    ASSERT_EQ(a.pose.x, b.pose.x) << "frame " << i;
    ASSERT_EQ(a.pose.y, b.pose.y) << "frame " << i;
    ASSERT_EQ(a.pose.theta, b.pose.theta) << "frame " << i;
  }
}
#endif  // RATSLAM_HAVE_ROS1 || RATSLAM_HAVE_ROS2_BAG

// --- ROS 1 bags. ---

#ifndef RATSLAM_HAVE_ROS1
TEST(RosbagTest, BuiltWithoutRosTheToolsSayWhatToInstall) {
  if (const char* ci = std::getenv("CI"); ci != nullptr && std::string(ci) == "true") {
    ADD_FAILURE() << "CI installs scripts/debian-packages-ros.txt: this build should read ROS 1 bags";
  }
  EXPECT_THAT(dataset::OpenDataset("/nonexistent/x.bag", {}).status(), StatusIs(absl::StatusCode::kNotFound));
  const fs::path bag = fs::path(::testing::TempDir()) / "empty.bag";
  std::ofstream(bag) << "#ROSBAG V2.0\n";
  EXPECT_THAT(dataset::OpenDataset(bag.string(), {}),
              StatusIs(absl::StatusCode::kUnimplemented, HasSubstr("scripts/debian-packages-ros.txt")));
}
#else

// A bag made by tests/eval/write_bag.py: one spec line per message, in record order.
class BagWriter {
 public:
  explicit BagWriter(fs::path dir) : dir_(std::move(dir)) { fs::create_directories(dir_); }

  static std::string Time(double seconds) {
    const double whole = std::floor(seconds);
    return absl::StrCat(static_cast<int64_t>(whole), ":", static_cast<int64_t>(std::llround((seconds - whole) * 1e9)));
  }
  // `record` < 0: recorded at its stamp.
  void Compressed(const std::string& topic, double stamp, const std::string& format, const std::vector<uchar>& bytes,
                  double record = -1) {
    const fs::path file = dir_ / absl::StrCat("m", lines_.size(), ".bin");
    std::ofstream(file, std::ios::binary)
        .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    Add(absl::StrCat("compressed ", topic, " ", Time(record < 0 ? stamp : record), " ", Time(stamp), " ", file.string(),
                     " ", format));
  }
  void Raw(const std::string& topic, double stamp, const std::string& encoding, const cv::Mat& image) {
    const fs::path file = dir_ / absl::StrCat("m", lines_.size(), ".bin");
    std::ofstream out(file, std::ios::binary);
    for (int y = 0; y < image.rows; ++y) {
      out.write(reinterpret_cast<const char*>(image.ptr(y)),
                static_cast<std::streamsize>(image.cols * image.channels()));
    }
    Add(absl::StrCat("image ", topic, " ", Time(stamp), " ", Time(stamp), " ", encoding, " ", image.cols, " ",
                     image.rows, " ", file.string()));
  }
  void Odom(const std::string& topic, double stamp, double v, double w, const std::string& kind = "odom",
            double record = -1) {
    Add(absl::StrFormat("%s %s %s %s %.17g %.17g", kind, topic, Time(record < 0 ? stamp : record), Time(stamp), v, w));
  }
  void Add(const std::string& line) { lines_.push_back(line); }

  // Writes the bag; extra arguments go to write_bag.py. False (with a failure) if it failed.
  bool Write(const fs::path& bag, const std::string& compression, const std::string& extra = "") {
    const fs::path spec = dir_ / (bag.filename().string() + ".spec");
    std::ofstream out(spec);
    for (const std::string& line : lines_) out << line << "\n";
    out.close();
    const std::string command = absl::StrCat(RATSLAM_ROS_PYTHON, " ", RATSLAM_SOURCE_DIR, "/tests/eval/write_bag.py ",
                                             spec.string(), " ", bag.string(), " ", compression, " ", extra);
    const int status = std::system(command.c_str());
    EXPECT_EQ(status, 0) << command;
    return status == 0;
  }

 private:
  fs::path dir_;
  std::vector<std::string> lines_;
};

class RosbagTest : public BagTest {
 protected:
  // A small bag under OpenRatSLAM's names: 5 PNG images at 10 Hz, odometry at 40 Hz.
  BagWriter SmallBag(const std::string& root) {
    BagWriter w(dir_ / "spec");
    for (int i = 0; i < 5; ++i) {
      const double t = 100 + 0.1 * i;
      for (int k = 0; k < 4; ++k)
        w.Odom(dataset::TopicUnderRoot(root, "odom"), t - 0.1 + 0.025 * (k + 1) - 0.001, 1.0, 0.1);
      w.Compressed(dataset::TopicUnderRoot(root, "camera/image/compressed"), t, "png", Png(Picture(7 * i)));
    }
    return w;
  }
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> Open(const fs::path& bag, dataset::DatasetOptions options = {}) {
    return dataset::OpenDataset(bag.string(), options);
  }
};

TEST_F(RosbagTest, ReadsOpenRatSlamsLayoutInEveryChunkCompression) {
  BagWriter w = SmallBag("irat_red");
  std::vector<std::vector<Odometry>> odometry;
  for (const char* compression : {"none", "bz2", "lz4"}) {
    const fs::path bag = dir_ / absl::StrCat(compression, ".bag");
    ASSERT_TRUE(w.Write(bag, compression));
    dataset::DatasetOptions options;
    options.topic_root = "irat_red";
    absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = Open(bag, options);  // the format from ".bag"
    ASSERT_THAT(d, IsOk()) << compression;
    EXPECT_EQ((*d)->format(), dataset::DatasetFormat::kRosbag);
    ASSERT_EQ((*d)->size(), 5u);
    EXPECT_NEAR((*d)->timestamps()[2], 100.2, 1e-9);
    EXPECT_THAT((*d)->description(), HasSubstr("images from /irat_red/camera/image/compressed, its own odometry "
                                               "from /irat_red/odom"));
    ASSERT_EQ((*d)->odometry().size(), 5u);
    // Four messages of 1 m/s and 0.1 rad/s, 25 ms apart, between images 100 ms apart.
    EXPECT_NEAR((*d)->odometry()[3].v_trans, 1.0, 1e-6);
    EXPECT_NEAR((*d)->odometry()[3].v_rot, 0.1, 1e-7);
    dataset::DatasetFrame frame;
    ASSERT_THAT((*d)->Read(3, &frame), IsOk());
    EXPECT_EQ(cv::countNonZero(frame.image != Picture(21)), 0) << compression;
    EXPECT_EQ(frame.name, "/irat_red/camera/image/compressed #3");
    odometry.push_back((*d)->odometry());
  }
  for (size_t i = 0; i < 5; ++i) EXPECT_EQ(odometry[0][i].v_trans, odometry[2][i].v_trans);
}

TEST_F(RosbagTest, RawImagesInMonoBgrAndRgbAndJpeg) {
  const cv::Mat bgr = Picture(3, 3);
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  cv::Mat mono;
  cv::cvtColor(bgr, mono, cv::COLOR_BGR2GRAY);
  std::vector<uchar> jpeg;
  ASSERT_TRUE(cv::imencode(".jpg", bgr, jpeg));
  BagWriter w(dir_ / "spec");
  w.Raw("/mono", 1, "mono8", mono);
  w.Raw("/bgr", 1, "bgr8", bgr);
  w.Raw("/rgb", 1, "rgb8", rgb);
  w.Compressed("/jpeg", 1, "bgr8; jpeg compressed bgr8", jpeg);  // image_transport's format
  for (int i = 2; i < 4; ++i) {
    w.Raw("/mono", i, "mono8", mono);
    w.Raw("/bgr", i, "bgr8", bgr);
    w.Raw("/rgb", i, "rgb8", rgb);
    w.Compressed("/jpeg", i, "jpeg", jpeg);
  }
  const fs::path bag = dir_ / "images.bag";
  ASSERT_TRUE(w.Write(bag, "lz4"));
  std::map<std::string, cv::Mat> read;
  for (const char* topic : {"/mono", "bgr", "/rgb", "/jpeg"}) {
    dataset::DatasetOptions options;
    options.image_topic = topic;
    absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = Open(bag, options);
    ASSERT_THAT(d, IsOk()) << topic;
    EXPECT_TRUE((*d)->odometry().empty());  // no odometry topic: visual odometry
    EXPECT_THAT((*d)->description(), HasSubstr("visual odometry"));
    dataset::DatasetFrame frame;
    ASSERT_THAT((*d)->Read(1, &frame), IsOk()) << topic;
    read[topic] = frame.image;
  }
  EXPECT_EQ(cv::countNonZero(read["/mono"] != mono), 0);
  EXPECT_EQ(cv::norm(read["bgr"], bgr, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(read["/rgb"], bgr, cv::NORM_INF), 0);  // turned into BGR
  EXPECT_EQ(read["/jpeg"].channels(), 3);
  EXPECT_EQ(cv::norm(read["/jpeg"], cv::imdecode(jpeg, cv::IMREAD_COLOR), cv::NORM_INF), 0);
}

TEST_F(RosbagTest, TopicRootComesFromTheOptionOrTheOpenRatSlamIni) {
  BagWriter w = SmallBag("stlucia");
  w.Compressed("/other/camera/image/compressed", 100.05, "png", Png(Picture(1)));  // a second image topic
  const fs::path bag = dir_ / "stlucia.bag";
  ASSERT_TRUE(w.Write(bag, "none"));
  // Two image topics and none at the root: the error lists them and says what to do.
  EXPECT_THAT(Open(bag), StatusIs(absl::StatusCode::kNotFound,
                                  AllOf(HasSubstr("stlucia.bag has no /camera/image/compressed or /camera/image"),
                                        HasSubstr("/stlucia/camera/image/compressed (sensor_msgs/CompressedImage)"),
                                        HasSubstr("--image-topic"))));
  // OpenRatSLAM's St Lucia INI names the root, as ratslam-eval --config passes it on.
  cli::DatasetArgs args;
  args.path = bag.string();
  args.config_path = ratslam::testing::SourcePath("config/openratslam/stlucia.ini");
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = cli::OpenDatasetFromArgs(args);
  ASSERT_THAT(d, IsOk());
  EXPECT_EQ((*d)->size(), 5u);
  EXPECT_EQ((*d)->odometry().size(), 5u);
  // --topic-root wins over the INI.
  args.topic_root = "other";
  args.given = [](const char* flag) { return std::string(flag) == "--topic-root"; };
  d = cli::OpenDatasetFromArgs(args);
  ASSERT_THAT(d, IsOk());
  EXPECT_EQ((*d)->size(), 1u);
  EXPECT_THAT((*d)->description(), HasSubstr("/stlucia/odom is the bag's only odometry topic"));
}

TEST_F(RosbagTest, FirstStepAndCountKeepTheMotionOfTheFramesLeftOut) {
  const fs::path bag = dir_ / "small.bag";
  ASSERT_TRUE(SmallBag("").Write(bag, "lz4"));
  dataset::DatasetOptions options;
  options.first = 1;
  options.step = 2;
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = Open(bag, options);
  ASSERT_THAT(d, IsOk());
  ASSERT_EQ((*d)->size(), 2u);  // frames 1 and 3
  EXPECT_NEAR((*d)->timestamps()[1] - (*d)->timestamps()[0], 0.2, 1e-9);
  EXPECT_NEAR((*d)->odometry()[1].v_trans, 1.0, 1e-6);  // 0.2 m over 0.2 s, not 0.1 m
  dataset::DatasetFrame frame;
  ASSERT_THAT((*d)->Read(1, &frame), IsOk());
  EXPECT_EQ(cv::countNonZero(frame.image != Picture(21)), 0);
}

TEST_F(RosbagTest, UnstampedMessagesUseTheRecordTime) {
  BagWriter w(dir_ / "spec");
  for (int i = 0; i < 3; ++i) {
    w.Odom("/odom", 0, 2.0, 0, "odom", 10 + 0.5 * i - 0.25);
    w.Odom("/odom", 0, 2.0, 0, "odom", 10 + 0.5 * i);
    w.Compressed("/camera/image/compressed", 0, "png", Png(Picture(i)), 10 + 0.5 * i);
  }
  const fs::path bag = dir_ / "unstamped.bag";
  ASSERT_TRUE(w.Write(bag, "none"));
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = Open(bag);
  ASSERT_THAT(d, IsOk());
  EXPECT_NEAR((*d)->timestamps()[2], 11.0, 1e-9);
  EXPECT_NEAR((*d)->odometry()[2].v_trans, 2.0, 1e-9);
  EXPECT_THAT((*d)->description(), AllOf(HasSubstr("image stamps are the bag's record times"),
                                         HasSubstr("odometry stamps are the bag's record times")));
}

TEST_F(RosbagTest, BadBagsAreRefusedWithWhatIsWrong) {
  BagWriter w = SmallBag("");
  w.Odom("/twist", 100, 1, 0, "twist");
  const fs::path good = dir_ / "good.bag", unindexed = dir_ / "unindexed.bag";
  ASSERT_TRUE(w.Write(good, "lz4", "--unindexed " + unindexed.string()));

  // Truncated anywhere: its index is at the end.
  std::string bytes;
  {
    std::ifstream in(good, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  for (size_t keep : {size_t{20}, bytes.size() / 2, bytes.size() - 10}) {
    const fs::path cut = dir_ / "cut.bag";
    std::ofstream(cut, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(keep));
    EXPECT_THAT(Open(cut), StatusIs(absl::StatusCode::kDataLoss, HasSubstr("cut.bag: not a readable ROS 1 bag")))
        << keep;
  }
  const fs::path junk = dir_ / "junk.bag";
  std::ofstream(junk) << "not a bag at all\n";
  EXPECT_THAT(Open(junk), StatusIs(absl::StatusCode::kDataLoss, HasSubstr("junk.bag: not a readable ROS 1 bag")));
  EXPECT_THAT(Open(unindexed), StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("rosbag reindex")));

  // Chunk compression the reader does not know: the chunk header names it.
  std::string xz = bytes;
  for (size_t at = xz.find("compression=lz4"); at != std::string::npos; at = xz.find("compression=lz4", at)) {
    xz.replace(at, 15, "compression=xz9");
  }
  ASSERT_NE(xz, bytes);
  const fs::path xz_bag = dir_ / "xz.bag";
  std::ofstream(xz_bag, std::ios::binary) << xz;
  EXPECT_THAT(Open(xz_bag),
              StatusIs(absl::StatusCode::kUnimplemented, HasSubstr("chunk compression \"xz9\" is not supported")));

  // Wrong types and missing topics name the topic and what was expected.
  dataset::DatasetOptions options;
  options.odom_topic = "/twist";
  EXPECT_THAT(Open(good, options), StatusIs(absl::StatusCode::kInvalidArgument,
                                            HasSubstr("/twist is geometry_msgs/Twist, expected nav_msgs/Odometry")));
  options.odom_topic = "/camera/image/compressed";
  EXPECT_THAT(Open(good, options),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("expected nav_msgs/Odometry")));
  options = {};
  options.image_topic = "/odom";
  EXPECT_THAT(
      Open(good, options),
      StatusIs(absl::StatusCode::kInvalidArgument,
               HasSubstr("/odom is nav_msgs/Odometry, expected sensor_msgs/Image or sensor_msgs/CompressedImage")));
  options.image_topic = "/front/image";
  EXPECT_THAT(Open(good, options), StatusIs(absl::StatusCode::kNotFound,
                                            AllOf(HasSubstr("good.bag has no topic /front/image (--image-topic)"),
                                                  HasSubstr("/twist (geometry_msgs/Twist)"))));
  options = {};
  options.odom_topic = "/wheels";
  EXPECT_THAT(Open(good, options), StatusIs(absl::StatusCode::kNotFound, HasSubstr("no odometry topic /wheels")));
  options = {};
  options.odometry = dataset::OdometrySource::kVisual;  // the bag's odometry is not read
  EXPECT_THAT(Open(good, options), IsOk());

  // An image whose uint8[] claims 4 GiB: refused before anything is allocated for it
  // (roscpp itself would size the vector first). The PNG's bytes follow their length.
  {
    const fs::path plain = dir_ / "plain.bag", lying = dir_ / "lying.bag";
    ASSERT_TRUE(w.Write(plain, "none"));
    std::ifstream in(plain, std::ios::binary);
    std::string raw((std::istreambuf_iterator<char>(in)), {});
    const size_t png = raw.find("\x89PNG");
    ASSERT_NE(png, std::string::npos);
    raw.replace(png - 4, 4, "\xf0\xff\xff\xff");
    std::ofstream(lying, std::ios::binary) << raw;
    EXPECT_THAT(Open(lying), StatusIs(absl::StatusCode::kDataLoss, HasSubstr("/camera/image/compressed #0 (")));
    EXPECT_THAT(Open(lying), StatusIs(absl::StatusCode::kDataLoss, HasSubstr("declares more data than it holds")));
  }

  // Odometry that never falls between two images would be a robot standing still.
  BagWriter late(dir_ / "spec_late");
  for (int i = 0; i < 3; ++i) late.Compressed("/camera/image/compressed", 10 + i, "png", Png(Picture(i)));
  for (int i = 0; i < 3; ++i) late.Odom("/odom", 20 + i, 1, 0);
  const fs::path late_bag = dir_ / "late.bag";
  ASSERT_TRUE(late.Write(late_bag, "none"));
  EXPECT_THAT(Open(late_bag),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("none of the 3 messages on /odom moves the robot between two images")));

  // Another version of a message (another md5sum) is refused, not misread.
  const fs::path old = dir_ / "old.bag";
  ASSERT_TRUE(w.Write(old, "none", "--wrong-md5 /odom"));
  EXPECT_THAT(Open(old), StatusIs(absl::StatusCode::kInvalidArgument,
                                  HasSubstr("/odom is nav_msgs/Odometry with md5sum 0123456789abcdef")));

  // An encoding the reader does not convert, and bytes that are no picture.
  BagWriter images(dir_ / "spec2");
  cv::Mat depth(4, 4, CV_8UC3, cv::Scalar::all(0));
  images.Raw("/camera/image", 1, "16UC1", depth);
  const fs::path encoding = dir_ / "encoding.bag";
  ASSERT_TRUE(images.Write(encoding, "none"));
  EXPECT_THAT(Open(encoding), StatusIs(absl::StatusCode::kInvalidArgument,
                                       HasSubstr("has encoding \"16UC1\"; mono8, bgr8 and rgb8 are supported")));
  BagWriter broken(dir_ / "spec3");
  broken.Compressed("/camera/image/compressed", 1, "png", {1, 2, 3, 4});
  const fs::path undecodable = dir_ / "broken.bag";
  ASSERT_TRUE(broken.Write(undecodable, "none"));
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = Open(undecodable);
  ASSERT_THAT(d, IsOk());
  dataset::DatasetFrame frame;
  EXPECT_THAT((*d)->Read(0, &frame),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("#0 (png, 4 bytes) does not decode")));
}

// librosbag acts on what a bag says: a chunk's size is allocated as it is, index offsets
// and record lengths are read without bounds, counts looped over as given. A crafted bag
// is refused by the layout check before librosbag reads it.
TEST_F(RosbagTest, CraftedBagsAreRefusedBeforeLibrosbagActsOnThem) {
  BagWriter w = SmallBag("");
  const fs::path good = dir_ / "good.bag";
  ASSERT_TRUE(w.Write(good, "none"));
  ASSERT_THAT(Open(good), IsOk());
  std::string bytes;
  {
    std::ifstream in(good, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  // The 4-byte value of the header field `name` (the first at or after `from`), replaced.
  const auto crafted = [&](const std::string& file, const std::string& name, uint32_t value, size_t from = 0) {
    std::string out = bytes;
    const size_t at = out.find(name + "=", from);
    EXPECT_NE(at, std::string::npos) << name;
    if (at == std::string::npos) return dir_ / file;
    for (int i = 0; i < 4; ++i)
      out[at + name.size() + 1 + static_cast<size_t>(i)] = static_cast<char>(value >> (8 * i));
    std::ofstream(dir_ / file, std::ios::binary).write(out.data(), static_cast<std::streamsize>(out.size()));
    return dir_ / file;
  };
  const auto refused = [&](const fs::path& bag, const std::string& why) {
    EXPECT_THAT(Open(bag),
                StatusIs(absl::StatusCode::kDataLoss,
                         AllOf(HasSubstr(bag.filename().string() + ": not a readable ROS 1 bag"), HasSubstr(why))));
  };
  refused(crafted("huge_chunk.bag", "size", 0xffffffffu), "a chunk of 4294967295 bytes uncompressed");
  refused(crafted("short_chunk.bag", "size", 16), "an uncompressed chunk of");
  refused(crafted("many_connections.bag", "conn_count", 0x7fffffffu), "counts 2147483647 connections");
  refused(crafted("many_chunks.bag", "chunk_count", 0x7fffffffu), "and 2147483647 chunks");
  refused(crafted("index_count.bag", "count", 0x10000000u, bytes.find("ver=")), "do not fill its record");
  // The old format, which librosbag reads with no bound on anything.
  {
    std::string old_format = bytes;
    old_format.replace(0, 13, "#ROSBAG V1.2\n");
    std::ofstream(dir_ / "old.bag", std::ios::binary)
        .write(old_format.data(), static_cast<std::streamsize>(old_format.size()));
    EXPECT_THAT(Open(dir_ / "old.bag"), StatusIs(absl::StatusCode::kUnimplemented,
                                                 AllOf(HasSubstr("old format 1.2"), HasSubstr("rosbag filter"))));
  }
  // Cut in half: the index it names lies past the end.
  {
    const std::string cut = bytes.substr(0, bytes.size() / 2);
    std::ofstream(dir_ / "cut.bag", std::ios::binary).write(cut.data(), static_cast<std::streamsize>(cut.size()));
    refused(dir_ / "cut.bag", "past the end");
  }
}

TEST_F(RosbagTest, NordlandFramesMapTheSameFromABagAsFromAFolder) {
  if (!ratslam::testing::RequireSharedData("nordland/summer")) GTEST_SKIP();
  // 200 summer frames as recorded, PNG bytes untouched, with odometry at 4x the frame rate
  // along the line (Nordland has none; a gentle made-up curve).
  BagWriter w(dir_ / "spec");
  for (int i = 0; i < 200; ++i) {
    const double t = 50 + 0.4 * i;
    for (int k = 1; k <= 4; ++k) {
      const double s = t - 0.4 + 0.1 * k;
      w.Odom("/nordland/odom", s, 10 + std::sin(0.05 * s), 0.02 * std::cos(0.1 * s));
    }
    std::ifstream png(ratslam::testing::NordlandFrame("summer", 10 * (i + 1)), std::ios::binary);
    const std::vector<uchar> bytes((std::istreambuf_iterator<char>(png)), {});
    ASSERT_FALSE(bytes.empty());
    w.Compressed("/nordland/camera/image/compressed", t, "png", bytes, t + 0.01);  // recorded a little later
  }
  const fs::path bag = dir_ / "nordland.bag";
  ASSERT_TRUE(w.Write(bag, "bz2"));
  dataset::DatasetOptions options;
  options.topic_root = "/nordland/";
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> from_bag = Open(bag, options);
  ASSERT_THAT(from_bag, IsOk());
  ASSERT_EQ((*from_bag)->size(), 200u);
  WriteFolder(**from_bag, dir_ / "folder");
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> from_folder = dataset::OpenDataset((dir_ / "folder").string(), {});
  ASSERT_THAT(from_folder, IsOk());
  const Mapped a = MapDataset(**from_bag, "config/nordland_two_threshold.pbtxt");
  const Mapped b = MapDataset(**from_folder, "config/nordland_two_threshold.pbtxt");
  EXPECT_GT(a.landmarks, 10u);
  ExpectSameMap(a, b);
}

TEST_F(RosbagTest, KittiClipMapsTheSameFromABagAsFromItsFolder) {
  if (!ratslam::testing::RequireSharedData("kitti_clips/sequences/06")) GTEST_SKIP();
  // The clip's grey frames as raw mono8 images, and its poses turned into odometry, one
  // message at each frame's stamp (as a car's odometry at the camera's rate would be).
  dataset::DatasetOptions kitti_options;
  kitti_options.odometry = dataset::OdometrySource::kGroundTruth;
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> kitti =
      dataset::OpenDataset(ratslam::testing::SharedDataPath("kitti_clips/sequences/06"), kitti_options);
  ASSERT_THAT(kitti, IsOk());
  BagWriter w(dir_ / "spec");
  for (size_t i = 0; i < (*kitti)->size(); ++i) {
    dataset::DatasetFrame frame;
    ASSERT_THAT((*kitti)->Read(i, &frame), IsOk());
    const double t = 1000 + frame.timestamp;
    w.Odom("/kitti/odom", t - 0.001, frame.odometry->v_trans, frame.odometry->v_rot);
    w.Raw("/kitti/camera/image", t, "mono8", frame.image);
  }
  const fs::path bag = dir_ / "kitti06.bag";
  ASSERT_TRUE(w.Write(bag, "lz4"));
  dataset::DatasetOptions options;
  options.topic_root = "kitti";
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> from_bag = Open(bag, options);
  ASSERT_THAT(from_bag, IsOk());
  ASSERT_EQ((*from_bag)->size(), (*kitti)->size());
  // Frame i carries message i, which counts over the time since message i-1: frame i's.
  for (size_t i = 1; i < (*kitti)->size(); ++i) {
    EXPECT_NEAR((*from_bag)->odometry()[i].v_trans, (*kitti)->odometry()[i].v_trans, 1e-6) << i;
    EXPECT_NEAR((*from_bag)->odometry()[i].v_rot, (*kitti)->odometry()[i].v_rot, 1e-6) << i;
  }
  WriteFolder(**from_bag, dir_ / "folder");
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> from_folder = dataset::OpenDataset((dir_ / "folder").string(), {});
  ASSERT_THAT(from_folder, IsOk());
  const Mapped a = MapDataset(**from_bag, "config/kitti_sim_two_threshold.pbtxt");
  const Mapped b = MapDataset(**from_folder, "config/kitti_sim_two_threshold.pbtxt");
  EXPECT_GT(a.landmarks, 3u);
  ExpectSameMap(a, b);
}

#endif  // RATSLAM_HAVE_ROS1

// --- ROS 2 bags: rosbag2 folders written here with SQLite and libfastcdr. ---

#ifndef RATSLAM_HAVE_ROS2_BAG
TEST(Ros2BagTest, BuiltWithoutFastCdrTheToolsSayWhatToInstall) {
  if (const char* ci = std::getenv("CI"); ci != nullptr && std::string(ci) == "true") {
    ADD_FAILURE() << "CI installs scripts/debian-packages-ros.txt: this build should read ROS 2 bags";
  }
  const fs::path folder = fs::path(::testing::TempDir()) / "ros2_missing";
  fs::create_directories(folder);
  std::ofstream(folder / "metadata.yaml") << "rosbag2_bagfile_information: {}\n";
  EXPECT_THAT(dataset::OpenDataset(folder.string(), {}),
              StatusIs(absl::StatusCode::kUnimplemented, HasSubstr("scripts/debian-packages-ros.txt")));
}
#else

class Ros2BagTest : public BagTest {
 protected:
  // `frames` PNG images at 2.5 Hz under `root`, odometry at 4x their rate before each.
  void WriteBag(const fs::path& folder, const std::string& root, int frames,
                const std::function<std::vector<uint8_t>(int)>& png) {
    absl::StatusOr<std::unique_ptr<dataset::bag::BagWriter>> w = dataset::bag::CreateRos2Bag(folder.string());
    ASSERT_THAT(w, IsOk());
    for (int i = 0; i < frames; ++i) {
      const double t = 1700000000 + 0.4 * i;
      for (int k = 1; k <= 4; ++k) {
        const double s = t - 0.4 + 0.1 * k - 0.001;
        ASSERT_THAT((*w)->WriteOdometry(dataset::TopicUnderRoot(root, "odom"), s, 10 + std::sin(0.05 * i),
                                        0.02 * std::cos(0.1 * i)),
                    IsOk());
      }
      ASSERT_THAT(
          (*w)->WriteCompressedImage(dataset::TopicUnderRoot(root, "camera/image/compressed"), t, "png", png(i)),
          IsOk());
    }
    ASSERT_THAT((*w)->Close(), IsOk());
  }
  static std::vector<uint8_t> PictureAsPng(int i) { return Png(Picture(i)); }
  void Sql(const fs::path& db, const std::string& sql) {
    sqlite3* handle = nullptr;
    ASSERT_EQ(sqlite3_open(db.string().c_str(), &handle), SQLITE_OK);
    EXPECT_EQ(sqlite3_exec(handle, sql.c_str(), nullptr, nullptr, nullptr), SQLITE_OK) << sqlite3_errmsg(handle);
    sqlite3_close(handle);
  }
};

TEST_F(Ros2BagTest, NordlandFramesMapTheSameFromARosbag2FolderAsFromAFolder) {
  if (!ratslam::testing::RequireSharedData("nordland/summer")) GTEST_SKIP();
  const fs::path bag = dir_ / "nordland";
  WriteBag(bag, "irat_red", 200, [](int i) {
    std::ifstream png(ratslam::testing::NordlandFrame("summer", 10 * (i + 1)), std::ios::binary);
    return std::vector<uint8_t>((std::istreambuf_iterator<char>(png)), {});
  });
  ASSERT_TRUE(fs::exists(bag / "metadata.yaml"));
  cli::DatasetArgs args;  // the topic root from OpenRatSLAM's iRat INI, as for a ROS 1 bag
  args.path = bag.string();
  args.config_path = ratslam::testing::SourcePath("config/openratslam/irat.ini");
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> from_bag = cli::OpenDatasetFromArgs(args);
  ASSERT_THAT(from_bag, IsOk());
  EXPECT_EQ((*from_bag)->format(), dataset::DatasetFormat::kRosbag);
  ASSERT_EQ((*from_bag)->size(), 200u);
  EXPECT_THAT((*from_bag)->description(),
              HasSubstr("images from /irat_red/camera/image/compressed, its own odometry from /irat_red/odom"));
  EXPECT_NEAR((*from_bag)->odometry()[5].v_trans, 10 + std::sin(0.05 * 5), 1e-6);
  WriteFolder(**from_bag, dir_ / "folder");
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> from_folder = dataset::OpenDataset((dir_ / "folder").string(), {});
  ASSERT_THAT(from_folder, IsOk());
  const Mapped a = MapDataset(**from_bag, "config/nordland_two_threshold.pbtxt");
  const Mapped b = MapDataset(**from_folder, "config/nordland_two_threshold.pbtxt");
  EXPECT_GT(a.landmarks, 10u);
  ExpectSameMap(a, b);

  // One .db3 of the folder reads the same on its own.
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> db3 = dataset::OpenDataset((bag / "nordland_0.db3").string(), {});
  ASSERT_THAT(db3, IsOk());
  EXPECT_EQ((*db3)->size(), 200u);
}

TEST_F(Ros2BagTest, BadBagsAreRefusedWithWhatIsWrong) {
  const fs::path bag = dir_ / "good";
  WriteBag(bag, "", 5, &Ros2BagTest::PictureAsPng);
  ASSERT_THAT(dataset::OpenDataset(bag.string(), {}), IsOk());
  std::string metadata;
  {
    std::ifstream in(bag / "metadata.yaml");
    metadata.assign(std::istreambuf_iterator<char>(in), {});
  }
  const auto with_metadata = [&](const std::string& name, const std::string& from, const std::string& to) {
    const fs::path other = dir_ / name;
    fs::create_directories(other);
    fs::copy_file(bag / "good_0.db3", other / "good_0.db3", fs::copy_options::overwrite_existing);
    std::string text = metadata;
    text.replace(text.find(from), from.size(), to);
    std::ofstream(other / "metadata.yaml") << text;
    return other.string();
  };
  EXPECT_THAT(
      dataset::OpenDataset(with_metadata("mcap", "storage_identifier: sqlite3", "storage_identifier: mcap"), {}),
      StatusIs(absl::StatusCode::kUnimplemented,
               AllOf(HasSubstr("its storage is \"mcap\""), HasSubstr("ros2 bag convert"))));
  EXPECT_THAT(dataset::OpenDataset(with_metadata("zstd", "compression_format: \"\"", "compression_format: zstd"), {}),
              StatusIs(absl::StatusCode::kUnimplemented, HasSubstr("compressed (zstd)")));
  EXPECT_THAT(dataset::OpenDataset(with_metadata("lost", "- good_0.db3", "- lost_0.db3"), {}),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("lost_0.db3 is missing")));
  EXPECT_THAT(
      dataset::OpenDataset(with_metadata("yaml", "rosbag2_bagfile_information:", "rosbag2_bagfile_information: ["), {}),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("metadata.yaml")));

  // A .db3 that is no database, and one cut short.
  const fs::path junk = dir_ / "junk.db3";
  std::ofstream(junk) << "not a database, though long enough to look like one at first glance..........\n";
  EXPECT_THAT(dataset::OpenDataset(junk.string(), {}),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("junk.db3: not a readable rosbag2 SQLite file")));
  const fs::path cut = dir_ / "cut.db3";
  fs::copy_file(bag / "good_0.db3", cut);
  fs::resize_file(cut, fs::file_size(cut) / 2);
  EXPECT_THAT(dataset::OpenDataset(cut.string(), {}),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("cut.db3: not a readable rosbag2 SQLite file")));

  // A message whose image claims more bytes than it has: refused, nothing allocated for it.
  const fs::path lying = dir_ / "lying.db3";
  fs::copy_file(bag / "good_0.db3", lying);
  Sql(lying,
      "UPDATE messages SET data = substr(data, 1, 40) || x'ffffff7f' WHERE topic_id = (SELECT id FROM topics "
      "WHERE name = '/camera/image/compressed') AND id = (SELECT MIN(id) FROM messages WHERE topic_id = (SELECT id "
      "FROM topics WHERE name = '/camera/image/compressed'))");
  EXPECT_THAT(
      dataset::OpenDataset(lying.string(), {}),
      StatusIs(
          absl::StatusCode::kDataLoss,
          HasSubstr("#0 does not decode as sensor_msgs/msg/CompressedImage (a sequence longer than its message)")));

  // Pictures that are no picture: no bytes, and a PNG header claiming 40000x40000.
  {
    const fs::path empty = dir_ / "empty_png";
    absl::StatusOr<std::unique_ptr<dataset::bag::BagWriter>> w2 = dataset::bag::CreateRos2Bag(empty.string());
    ASSERT_THAT(w2, IsOk());
    std::vector<uint8_t> huge = PictureAsPng(1);
    for (int at : {16, 20}) {  // IHDR width and height, big endian
      huge[static_cast<size_t>(at)] = 0;
      huge[static_cast<size_t>(at) + 1] = 0;
      huge[static_cast<size_t>(at) + 2] = 0x9c;
      huge[static_cast<size_t>(at) + 3] = 0x40;
    }
    ASSERT_THAT((*w2)->WriteCompressedImage("/camera/image/compressed", 1, "png", {}), IsOk());
    ASSERT_THAT((*w2)->WriteCompressedImage("/camera/image/compressed", 2, "png", huge), IsOk());
    ASSERT_THAT((*w2)->Close(), IsOk());
    absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = dataset::OpenDataset(empty.string(), {});
    ASSERT_THAT(d, IsOk());
    dataset::DatasetFrame frame;
    EXPECT_THAT((*d)->Read(0, &frame),
                StatusIs(absl::StatusCode::kDataLoss, HasSubstr("#0 (png, 0 bytes) has no picture")));
    EXPECT_THAT((*d)->Read(1, &frame), StatusIs(absl::StatusCode::kDataLoss, HasSubstr("#1 (png, ")));
  }

  // One name recorded with two types.
  const fs::path two = dir_ / "two.db3";
  fs::copy_file(bag / "good_0.db3", two);
  Sql(two, "INSERT INTO topics VALUES (99, '/camera/image/compressed', 'sensor_msgs/msg/Image', 'cdr', '')");
  EXPECT_THAT(dataset::OpenDataset(two.string(), {}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("was recorded with two types")));

  // A topic of another type, and a serialization other than CDR.
  const fs::path typed = dir_ / "typed.db3";
  fs::copy_file(bag / "good_0.db3", typed);
  Sql(typed, "UPDATE topics SET type = 'geometry_msgs/msg/Twist' WHERE name = '/odom'");
  dataset::DatasetOptions options;
  options.odom_topic = "/odom";
  EXPECT_THAT(dataset::OpenDataset(typed.string(), options),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("/odom is geometry_msgs/msg/Twist, expected nav_msgs/Odometry")));
  Sql(typed, "UPDATE topics SET serialization_format = 'json' WHERE name = '/camera/image/compressed'");
  EXPECT_THAT(dataset::OpenDataset(typed.string(), {}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("is not serialised as CDR")));
}

// A .db3 is a file from anywhere: `topics` or `messages` as a view over an endless
// recursive query hung the reader until it was killed. Each is refused at once, and the
// reader's queries cost a pass over the file whatever indexes it lacks.
TEST_F(Ros2BagTest, CraftedFilesCannotHangTheReader) {
  const fs::path bag = dir_ / "good";
  WriteBag(bag, "", 5, &Ros2BagTest::PictureAsPng);
  constexpr char kEndless[] =
      "WITH RECURSIVE r(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM r) SELECT x AS id, 1 AS topic_id, x AS "
      "timestamp, x'00' AS data, 'n' AS name, 't' AS type, 'cdr' AS serialization_format FROM r";
  const std::vector<std::pair<std::string, std::string>> crafted = {
      {"endless_messages", absl::StrCat("ALTER TABLE messages RENAME TO kept; CREATE VIEW messages AS ", kEndless)},
      {"endless_topics", absl::StrCat("ALTER TABLE topics RENAME TO kept; CREATE VIEW topics AS ", kEndless)},
      // A messages table whose topics the reader would join without an index.
      {"endless_join",
       absl::StrCat("ALTER TABLE topics RENAME TO kept; CREATE VIEW topics AS SELECT * FROM kept UNION ALL SELECT id, "
                    "name, type, serialization_format, '' FROM (",
                    kEndless, ")")},
      {"virtual_messages", "ALTER TABLE messages RENAME TO kept; CREATE VIRTUAL TABLE messages USING fts4(data)"},
  };
  for (const auto& [name, sql] : crafted) {
    SCOPED_TRACE(name);
    const fs::path file = dir_ / (name + ".db3");
    fs::copy_file(bag / "good_0.db3", file);
    Sql(file, sql);
    auto opened = std::async(std::launch::async, [&] { return dataset::OpenDataset(file.string(), {}).status(); });
    if (opened.wait_for(std::chrono::seconds(20)) != std::future_status::ready) {
      ADD_FAILURE() << name << " hangs the reader";
      std::_Exit(1);  // the reader's thread cannot be stopped
    }
    EXPECT_THAT(opened.get(), StatusIs(absl::StatusCode::kDataLoss, HasSubstr("not a rosbag2 SQLite file")));
  }

  // A metadata.yaml that names a file outside the bag's folder.
  const fs::path outside = dir_ / "outside";
  fs::create_directories(outside);
  std::ofstream(outside / "metadata.yaml") << "rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n  "
                                              "relative_file_paths:\n    - ../good/good_0.db3\n";
  EXPECT_THAT(dataset::OpenDataset(outside.string(), {}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("outside the bag's folder")));
}

#endif  // RATSLAM_HAVE_ROS2_BAG

}  // namespace
}  // namespace ratslam::eval
