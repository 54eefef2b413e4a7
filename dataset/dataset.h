// Datasets behind one interface: timestamped frames with optional odometry and ground
// truth, from the layouts researchers have on disk.
//
//   KITTI odometry   sequences/NN/{image_0|image_2}/*.png, times.txt, calib.txt; poses in
//                    ../../poses/NN.txt (ground truth, when present)
//   TUM RGB-D        rgb.txt (+ rgb/*.png), groundtruth.txt (associated by timestamp)
//   image folder     *.png|*.jpg sorted by name; optional odometry.csv (t, v_trans, v_rot,
//                    one row per image) and groundtruth.txt (TUM format)
//   video            any file OpenCV can decode; odometry.csv and groundtruth.txt beside it
//   Nordland         images-NNNNN.png; ground truth = position along the line (frame index)
//   ROS 1 bag        X.bag: sensor_msgs/Image or CompressedImage, nav_msgs/Odometry, under
//                    OpenRatSLAM's topic names (dataset/rosbag_dataset.h); groundtruth.txt beside it
//
// Ground truth is kept as a planar pose on the ground plane (x forward and y left of the
// first frame for KITTI; x, y of the world for TUM and folders) with the heading of the
// camera's optical axis (TUM, KITTI) or the body's x axis (folders, as ratslam-sim writes).
#ifndef RATSLAM_DATASET_DATASET_H_
#define RATSLAM_DATASET_DATASET_H_

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/types.h"
#include "dataset/odometry.h"
#include "opencv2/core.hpp"

namespace ratslam::dataset {

enum class DatasetFormat { kAuto, kKitti, kTum, kFolder, kVideo, kNordland, kRosbag, kSimulated };
enum class OdometrySource {
  kAuto,         // the dataset's own odometry if it has any, else visual odometry
  kDataset,      // odometry.csv, or a bag's odometry topic (an error if there is none)
  kGroundTruth,  // the ground truth differenced, with the noise options
  kVisual,       // none: the engine's visual odometry
};

absl::StatusOr<DatasetFormat> ParseDatasetFormat(const std::string& name);  // "kitti", ...
absl::StatusOr<OdometrySource> ParseOdometrySource(const std::string& name);
const char* DatasetFormatName(DatasetFormat format);

struct DatasetOptions {
  DatasetFormat format = DatasetFormat::kAuto;
  std::string kitti_camera = "image_0";  // or image_2 (colour)
  OdometrySource odometry = OdometrySource::kAuto;
  OdometryNoise noise;  // for kGroundTruth
  // Frame rate for folders without odometry.csv and for Nordland (0: 10 Hz for folders,
  // 2.5 Hz for Nordland, whose frames are every 10th of a 25 Hz video).
  double rate_hz = 0;
  double max_dt = 0.02;  // pairing TUM images with ground truth, seconds
  // Frames first, first + step, ... (at most `count` of them; 0: all).
  size_t first = 0;
  size_t step = 1;
  size_t count = 0;
  // ROS bags: the topics, by default OpenRatSLAM's <topic_root>/camera/image[/compressed]
  // and <topic_root>/odom (its configs' [general] topic_root).
  std::string image_topic;
  std::string odom_topic;
  std::string topic_root;
};

struct DatasetFrame {
  size_t index = 0;  // position in the dataset (after first/step)
  double timestamp = 0;
  cv::Mat image;  // CV_8UC1 (grey) or CV_8UC3 (BGR)
  std::optional<Odometry> odometry;
  std::optional<Pose2D> truth;
  std::string name;  // the image's file name, or "frame N" of a video

  ImageView view() const {
    return ImageView{image.data, image.cols, image.rows, static_cast<int>(image.step[0]),
                     image.channels() == 1 ? PixelFormat::kGray8 : PixelFormat::kBgr8};
  }
};

// Thread safety: not thread-safe (a video decoder has a position); one reader per thread.
class Dataset {
 public:
  virtual ~Dataset() = default;

  DatasetFormat format() const { return format_; }
  const std::string& description() const { return description_; }
  size_t size() const { return stamps_.size(); }
  const std::vector<double>& timestamps() const { return stamps_; }
  // Planar ground truth of each frame that has one (TUM: only frames paired within max_dt).
  const std::vector<std::optional<Pose2D>>& truth() const { return truth_; }
  bool has_ground_truth() const;
  // Whether the truth is a position in metres (a trajectory's error means something), not
  // a place's index along a line (Nordland: what recognition is scored against).
  bool truth_is_position() const { return format_ != DatasetFormat::kNordland; }
  // The odometry each frame will carry (empty: visual odometry).
  const std::vector<Odometry>& odometry() const { return odometry_; }
  // Horizontal field of view from the calibration, when the dataset has one (KITTI).
  std::optional<double> camera_fov_deg() const { return camera_fov_deg_; }

  // Decodes frame i. Images that cannot be read, or that are not 8-bit, fail with the file.
  absl::Status Read(size_t i, DatasetFrame* frame);

 protected:
  virtual absl::StatusOr<cv::Mat> LoadImage(size_t i, std::string* name) = 0;

  // For datasets made in memory (the simulator): every vector one entry per frame,
  // `odometry` possibly empty.
  void Init(DatasetFormat format, std::string description, std::vector<double> stamps,
            std::vector<std::optional<Pose2D>> truth, std::vector<Odometry> odometry);

  DatasetFormat format_ = DatasetFormat::kAuto;
  std::string description_;
  std::vector<double> stamps_;
  std::vector<std::optional<Pose2D>> truth_;
  std::vector<Odometry> odometry_;
  std::optional<double> camera_fov_deg_;

  friend absl::StatusOr<std::unique_ptr<Dataset>> OpenDataset(const std::string& path, const DatasetOptions& options);
  friend class SubsetDataset;
};

// Opens the dataset at `path` (a folder, a video file or a bag). NotFound or InvalidArgument,
// naming the file (and line), when something is missing or malformed.
absl::StatusOr<std::unique_ptr<Dataset>> OpenDataset(const std::string& path, const DatasetOptions& options);

// Frames first, first + step, ... of `dataset` (at most `count` of them; 0: all), as
// DatasetOptions selects them for datasets on disk: for datasets made in memory (the
// simulator). Each frame keeps its own timestamp, ground truth and odometry.
// InvalidArgument when `first` is beyond the last frame or `step` is 0.
absl::StatusOr<std::unique_ptr<Dataset>> Subset(std::unique_ptr<Dataset> dataset, size_t first, size_t step,
                                                size_t count);

}  // namespace ratslam::dataset

#endif  // RATSLAM_DATASET_DATASET_H_
