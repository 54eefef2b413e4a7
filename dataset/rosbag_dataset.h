// ROS bags as a dataset (dataset/dataset.h's kRosbag: a ROS 1 .bag, a rosbag2 folder or its
// .db3): which topics, and how odometry messages become each frame's odometry, the way
// OpenRatSLAM's nodes pair them.
#ifndef RATSLAM_DATASET_ROSBAG_DATASET_H_
#define RATSLAM_DATASET_ROSBAG_DATASET_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/types.h"
#include "dataset/bag_reader.h"
#include "dataset/dataset.h"

namespace ratslam::dataset {

// A bag's frames, before --first/--step/--count.
struct BagFrames {
  std::unique_ptr<bag::BagReader> reader;  // scanned: DecodeImage(i) is frame i
  std::string image_topic;
  std::string odom_topic;          // empty: the bag's odometry is not read
  std::vector<double> stamps;      // of each image, seconds
  std::vector<Odometry> odometry;  // one per image when odom_topic is set, else empty
  std::string notes;               // what was chosen for the user ("; image stamps are record times")
};

// Opens `path` and reads its image and odometry topics as `options` name them (see
// DatasetOptions), with a clear error naming the bag, the topic and what is missing.
absl::StatusOr<BagFrames> ReadBagFrames(const std::string& path, const DatasetOptions& options);

// A ROS 2 bag: a rosbag2 folder, or one of its .db3 files; anything else is read as ROS 1.
bool IsRos2Bag(const std::string& path);

// "/<root>/<suffix>" as ROS resolves a relative name under a namespace: `root` may have
// leading, trailing or doubled slashes (OpenRatSLAM's configs say "irat_red" and
// "/newcollege/"); an empty root gives "/<suffix>".
std::string TopicUnderRoot(const std::string& root, const std::string& suffix);

// OpenRatSLAM's pairing. Its nodes integrate each odometry message k after the first as
// (v_k, w_k) over the time since message k-1, in arrival order, and an image closes the
// motion since the image before it. Frame i > 0 gets that motion divided by its own time
// since frame i-1 (the engine multiplies it back by the same dt); frame 0, and the motion
// before it and after the last image, get nothing. `odometry_before[i]` is how many
// odometry messages arrived before image i. InvalidArgument when odometry stamps go back.
absl::StatusOr<std::vector<Odometry>> PairOdometryWithImages(const std::vector<double>& image_stamps,
                                                             const std::vector<size_t>& odometry_before,
                                                             const std::vector<bag::TwistSample>& odometry,
                                                             const std::string& odom_topic);

// The odometry of frames `keep` (increasing) of a bag whose every frame has `odometry`:
// the motion of the frames left out goes into the next kept frame, so a --step keeps the
// whole path.
std::vector<Odometry> KeepOdometry(const std::vector<double>& stamps, const std::vector<Odometry>& odometry,
                                   const std::vector<size_t>& keep);

}  // namespace ratslam::dataset

#endif  // RATSLAM_DATASET_ROSBAG_DATASET_H_
