// Reading a ROS 1 bag: how many 640x480 JPEG frames per second `ratslam-eval` and
// `ratslam-client stream` get from one, so that reading is never what a run waits for.
//
//   build/bench/ratslam-bench --benchmark_filter=Rosbag
//
// The bag: 200 colour frames at 10 Hz (about 80 KB each as JPEG, a textured scene as a
// camera sees one) with odometry at 40 Hz, in the chunk compression of the argument
// (0 none, 1 bz2, 2 lz4) or as a ROS 2 bag (3: rosbag2, SQLite and CDR), written once
// into a temp folder. BM_RosbagOpen opens and indexes
// it (topics, stamps, odometry paired with images); BM_RosbagReadFrames also decodes every
// frame to the 8-bit image the engine takes, which is what a run does; BM_FolderReadFrames
// reads the same frames from JPEG files, for comparison.
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "benchmark/benchmark.h"
#include "dataset/bag_reader.h"
#include "dataset/dataset.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace ratslam::eval {
namespace {

constexpr int kFrames = 200;
const char* const kCompression[] = {"none", "bz2", "lz4", "rosbag2"};  // the last: a ROS 2 bag

cv::Mat Scene(int i) {
  cv::Mat image(480, 640, CV_8UC3);
  for (int y = 0; y < image.rows; ++y) {
    for (int x = 0; x < image.cols; ++x) {
      image.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>((x + 3 * i) / 3), static_cast<uint8_t>(y / 2),
                                            static_cast<uint8_t>(((x / 20) * 37 + (y / 24) * 91 + i) % 256));
    }
  }
  cv::RNG rng(static_cast<uint64_t>(i) + 1);
  for (int k = 0; k < 40; ++k) {
    const cv::Point a(rng.uniform(0, 640), rng.uniform(0, 480));
    cv::rectangle(image, a, a + cv::Point(rng.uniform(5, 80), rng.uniform(5, 80)),
                  cv::Scalar(rng.uniform(0, 256), rng.uniform(0, 256), rng.uniform(0, 256)), -1);
  }
  cv::Mat noise(image.size(), CV_8UC3);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 12);
  return image + noise;
}

// The bag for `compression`, written on first use; empty with `error` set if it cannot be.
std::string Bag(int compression, std::string* error) {
  const std::string path = (std::filesystem::temp_directory_path() /
                            absl::StrCat("ratslam_bench_", kCompression[compression], compression == 3 ? "" : ".bag"))
                               .string();
  if (std::filesystem::exists(path)) return path;
  absl::StatusOr<std::unique_ptr<dataset::bag::BagWriter>> writer =
      compression == 3 ? dataset::bag::CreateRos2Bag(path)
                       : dataset::bag::CreateRos1Bag(path, kCompression[compression]);
  if (!writer.ok()) {
    *error = std::string(writer.status().message());
    return "";
  }
  std::vector<uint8_t> jpeg;
  for (int i = 0; i < kFrames; ++i) {
    const double t = 1000 + 0.1 * i;
    for (int k = 1; k <= 4; ++k)
      (*writer)->WriteOdometry("/camera_robot/odom", t - 0.1 + 0.025 * k, 1.5, 0.05).IgnoreError();
    cv::imencode(".jpg", Scene(i), jpeg);
    (*writer)->WriteCompressedImage("/camera_robot/camera/image/compressed", t, "jpeg", jpeg).IgnoreError();
  }
  if (absl::Status s = (*writer)->Close(); !s.ok()) {
    *error = std::string(s.message());
    return "";
  }
  return path;
}

// Opens `path` and reads every frame into the image the engine takes, once per iteration:
// what a run does before the engine steps.
void ReadEveryFrame(benchmark::State& state, const std::string& path, const dataset::DatasetOptions& options) {
  dataset::DatasetFrame frame;
  for (auto _ : state) {
    absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = dataset::OpenDataset(path, options);
    if (!d.ok()) {
      state.SkipWithError(std::string(d.status().message()).c_str());
      break;
    }
    for (size_t i = 0; i < (*d)->size(); ++i) {
      if (absl::Status s = (*d)->Read(i, &frame); !s.ok()) state.SkipWithError(std::string(s.message()).c_str());
    }
    benchmark::DoNotOptimize(frame.image.data);
  }
  state.SetItemsProcessed(state.iterations() * kFrames);  // frames per second
}

void BM_RosbagOpen(benchmark::State& state) {
  std::string error;
  const std::string bag = Bag(static_cast<int>(state.range(0)), &error);
  if (bag.empty()) {
    state.SkipWithError(error.c_str());
    return;
  }
  dataset::DatasetOptions options;
  options.topic_root = "camera_robot";
  for (auto _ : state) {
    absl::StatusOr<std::unique_ptr<dataset::Dataset>> d = dataset::OpenDataset(bag, options);
    if (!d.ok()) state.SkipWithError(std::string(d.status().message()).c_str());
    benchmark::DoNotOptimize(d);
  }
  state.SetItemsProcessed(state.iterations() * kFrames);
  if (std::filesystem::is_regular_file(bag)) {
    state.counters["MB"] = static_cast<double>(std::filesystem::file_size(bag)) / 1e6;
  }
}
BENCHMARK(BM_RosbagOpen)->Arg(0)->Arg(1)->Arg(2)->Arg(3)->Unit(benchmark::kMillisecond);

void BM_RosbagReadFrames(benchmark::State& state) {
  std::string error;
  const std::string bag = Bag(static_cast<int>(state.range(0)), &error);
  if (bag.empty()) {
    state.SkipWithError(error.c_str());
    return;
  }
  dataset::DatasetOptions options;
  options.topic_root = "camera_robot";
  ReadEveryFrame(state, bag, options);
}
BENCHMARK(BM_RosbagReadFrames)->Arg(0)->Arg(1)->Arg(2)->Arg(3)->Unit(benchmark::kMillisecond);

// The same frames as a folder of JPEG files: what the bag's own cost is measured against.
void BM_FolderReadFrames(benchmark::State& state) {
  const std::filesystem::path folder = std::filesystem::temp_directory_path() / "ratslam_bench_jpeg_folder";
  if (!std::filesystem::exists(folder / "complete")) {  // written last: the folder is whole
    std::filesystem::create_directories(folder);
    for (int i = 0; i < kFrames; ++i) cv::imwrite((folder / absl::StrFormat("%03d.jpg", i)).string(), Scene(i));
    std::ofstream(folder / "complete") << kFrames << "\n";
  }
  dataset::DatasetOptions options;
  options.count = kFrames;
  ReadEveryFrame(state, folder.string(), options);
}
BENCHMARK(BM_FolderReadFrames)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace ratslam::eval
