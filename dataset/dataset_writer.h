// Writing a dataset to disk, in the image-folder layout that OpenDataset (dataset/dataset.h)
// reads back: how ratslam-sim saves what it renders, and how any dataset can be kept.
#ifndef RATSLAM_DATASET_DATASET_WRITER_H_
#define RATSLAM_DATASET_DATASET_WRITER_H_

#include <cstddef>
#include <functional>
#include <string>

#include "absl/status/status.h"
#include "dataset/dataset.h"

namespace ratslam::dataset {

// Writes `dataset` as an image folder: 000000.png ..., odometry.csv (t, v_trans, v_rot; when
// the dataset has odometry) and groundtruth.txt (TUM format, heading about z; when it has
// ground truth), readable by OpenDataset. Frames (NNNNNN.png) and side files already in
// `dir` are removed first, so a dataset written over another is read whole and alone.
// Calls `progress(done, total)` as it goes.
absl::Status WriteDatasetFolder(Dataset& dataset, const std::string& dir,
                                const std::function<void(size_t, size_t)>& progress = {});

}  // namespace ratslam::dataset

#endif  // RATSLAM_DATASET_DATASET_WRITER_H_
