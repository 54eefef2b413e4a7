#include "dataset/dataset_writer.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "opencv2/imgcodecs.hpp"

namespace ratslam::dataset {

absl::Status WriteDatasetFolder(Dataset& dataset, const std::string& dir,
                                const std::function<void(size_t, size_t)>& progress) {
  namespace fs = std::filesystem;
  std::error_code error;
  fs::create_directories(dir, error);
  if (error) return absl::PermissionDeniedError(absl::StrCat("cannot create ", dir, ": ", error.message()));
  // What an earlier dataset wrote here would be read as part of this one: its frames, and
  // side files this one does not write (odometry.csv is read before times.txt).
  std::vector<fs::path> stale;
  for (const fs::directory_entry& entry : fs::directory_iterator(dir, error)) {
    const std::string name = entry.path().filename().string();
    if (name.size() == 10 && name.ends_with(".png") &&
        std::all_of(name.begin(), name.begin() + 6, [](char c) { return c >= '0' && c <= '9'; })) {
      stale.push_back(entry.path());
    }
  }
  if (error) return absl::PermissionDeniedError(absl::StrCat("cannot list ", dir, ": ", error.message()));
  for (const char* side : {"odometry.csv", "times.txt", "groundtruth.txt"}) {
    if (fs::exists(fs::path(dir) / side, error)) stale.push_back(fs::path(dir) / side);
  }
  for (const fs::path& path : stale) {
    if (!fs::remove(path, error) && error) {
      return absl::PermissionDeniedError(absl::StrCat("cannot remove ", path.string(), ": ", error.message()));
    }
  }
  std::ofstream odometry, truth, times;
  const bool has_odometry = !dataset.odometry().empty();
  if (has_odometry) {
    odometry.open(fs::path(dir) / "odometry.csv");
    odometry << "t,v_trans,v_rot\n";
  } else {
    times.open(fs::path(dir) / "times.txt");
  }
  if (dataset.has_ground_truth()) {
    truth.open(fs::path(dir) / "groundtruth.txt");
    truth << "# timestamp x y z qx qy qz qw (heading about z)\n";
  }
  DatasetFrame frame;
  for (size_t i = 0; i < dataset.size(); ++i) {
    if (absl::Status s = dataset.Read(i, &frame); !s.ok()) return s;
    char name[32];
    std::snprintf(name, sizeof(name), "%06zu.png", i);
    if (!cv::imwrite((fs::path(dir) / name).string(), frame.image)) {
      return absl::DataLossError(absl::StrCat("cannot write ", (fs::path(dir) / name).string()));
    }
    if (has_odometry) {
      odometry << absl::StrFormat("%.9f,%.9f,%.9f\n", frame.timestamp, frame.odometry->v_trans, frame.odometry->v_rot);
    } else {
      times << absl::StrFormat("%.9f\n", frame.timestamp);
    }
    if (frame.truth) {
      truth << absl::StrFormat("%.9f %.9f %.9f 0 0 0 %.12f %.12f\n", frame.timestamp, frame.truth->x, frame.truth->y,
                               std::sin(frame.truth->theta / 2), std::cos(frame.truth->theta / 2));
    }
    if (progress) progress(i + 1, dataset.size());
  }
  for (std::ofstream* f : {&odometry, &truth, &times}) {
    if (f->is_open() && !f->flush()) return absl::DataLossError(absl::StrCat("writing into ", dir, " failed"));
  }
  return absl::OkStatus();
}

}  // namespace ratslam::dataset
