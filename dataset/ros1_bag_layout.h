// The record layout of a ROS 1 bag (format 2.0), checked before librosbag reads the file.
// librosbag trusts what a bag says: a chunk's uncompressed size is allocated as it is
// (up to 4 GiB), record lengths and index offsets are read without bounds, and counts are
// looped over as given. A bag is a file from anywhere, so every length, count and offset
// librosbag will act on is checked here against the file first.
#ifndef RATSLAM_DATASET_ROS1_BAG_LAYOUT_H_
#define RATSLAM_DATASET_ROS1_BAG_LAYOUT_H_

#include <cstdint>
#include <string>

#include "absl/status/status.h"

namespace ratslam::dataset::bag {

// The largest chunk, uncompressed, a bag may have (rosbag records 768 KiB by default).
inline constexpr uint32_t kMaxRos1ChunkBytes = 256u << 20;

// OK when every record of the bag at `path` lies within the file and within its chunk,
// every chunk is at most kMaxRos1ChunkBytes uncompressed (and an uncompressed one exactly
// its stored size, its records tiling it), every index entry points into its chunk, and
// the bag header's index and counts name records that are there. DataLoss naming what is
// wrong otherwise, Unimplemented for the old format 1.2 (which librosbag would read with
// no bound on anything). A bag that is not indexed (index_pos 0) is left to librosbag,
// which refuses it, naming `rosbag reindex`.
absl::Status CheckRos1BagLayout(const std::string& path);

}  // namespace ratslam::dataset::bag

#endif  // RATSLAM_DATASET_ROS1_BAG_LAYOUT_H_
