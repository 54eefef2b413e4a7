#include "eval/trajectory_io.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <unordered_map>

#include "absl/strings/str_cat.h"

namespace ratslam::eval {
namespace {

// Calls `line_fn(line_number, values)` for every data line of `path`.
template <typename LineFn>
absl::Status ForEachDataLine(const std::string& path, LineFn line_fn) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read ", path));
  std::string line;
  int number = 0;
  std::vector<double> values;
  while (std::getline(in, line)) {
    ++number;
    for (char& c : line) {
      if (c == ',' || c == '\t' || c == '\r') c = ' ';
    }
    const size_t first = line.find_first_not_of(' ');
    if (first == std::string::npos || line[first] == '#') continue;
    values.clear();
    const char* p = line.c_str();
    while (true) {
      while (*p == ' ') ++p;
      if (*p == '\0') break;
      char* end = nullptr;
      errno = 0;
      const double v = std::strtod(p, &end);
      if (end == p || (*end != ' ' && *end != '\0') || errno == ERANGE || !std::isfinite(v)) {
        const char* stop = p;
        while (*stop != ' ' && *stop != '\0') ++stop;
        return absl::InvalidArgumentError(
            absl::StrCat(path, ":", number, ": \"", std::string(p, stop), "\" is not a finite number"));
      }
      values.push_back(v);
      p = end;
    }
    if (absl::Status s = line_fn(number, values); !s.ok()) return s;
  }
  return absl::OkStatus();
}

absl::Status WrongCount(const std::string& path, int line, size_t got, int expected, const char* format) {
  return absl::InvalidArgumentError(absl::StrCat(path, ":", line, ": expected ", expected, " values (", format,
                                                 "), got ", got));
}

}  // namespace

absl::StatusOr<Trajectory> ReadTumTrajectory(const std::string& path) {
  Trajectory trajectory;
  std::unordered_map<double, size_t> index_of_stamp;
  absl::Status status = ForEachDataLine(path, [&](int line, const std::vector<double>& v) {
    if (v.size() != 8) return WrongCount(path, line, v.size(), 8, "t tx ty tz qx qy qz qw");
    const Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    if (q.norm() < 1e-6) {
      return absl::InvalidArgumentError(absl::StrCat(path, ":", line, ": the orientation quaternion is zero"));
    }
    const auto [it, inserted] = index_of_stamp.emplace(v[0], trajectory.size());
    if (!inserted) {
      // A repeated timestamp: the later line replaces the earlier one in place, as the
      // dictionary of TUM's tools does (real files have them: fr2/desk line 10863).
      trajectory.positions[it->second] = Eigen::Vector3d(v[1], v[2], v[3]);
      trajectory.orientations[it->second] = q.normalized();
      ++trajectory.repeated_stamps;
      return absl::OkStatus();
    }
    trajectory.stamps.push_back(v[0]);
    trajectory.positions.emplace_back(v[1], v[2], v[3]);
    trajectory.orientations.push_back(q.normalized());
    return absl::OkStatus();
  });
  if (!status.ok()) return status;
  if (trajectory.size() == 0) return absl::InvalidArgumentError(absl::StrCat(path, ": no poses"));
  return trajectory;
}

absl::StatusOr<Trajectory> ReadKittiTrajectory(const std::string& path, const std::string& times_path) {
  Trajectory trajectory;
  absl::Status status = ForEachDataLine(path, [&](int line, const std::vector<double>& v) {
    if (v.size() != 12) return WrongCount(path, line, v.size(), 12, "a 3x4 matrix, row-major");
    Eigen::Matrix3d r;
    r << v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10];
    trajectory.positions.emplace_back(v[3], v[7], v[11]);
    trajectory.orientations.emplace_back(r);
    trajectory.orientations.back().normalize();
    return absl::OkStatus();
  });
  if (!status.ok()) return status;
  if (trajectory.size() == 0) return absl::InvalidArgumentError(absl::StrCat(path, ": no poses"));
  if (!times_path.empty()) {
    double previous = -INFINITY;
    status = ForEachDataLine(times_path, [&](int line, const std::vector<double>& v) {
      if (v.size() != 1) return WrongCount(times_path, line, v.size(), 1, "a timestamp");
      if (!(v[0] > previous)) {
        return absl::InvalidArgumentError(absl::StrCat(times_path, ":", line, ": timestamps must increase"));
      }
      previous = v[0];
      trajectory.stamps.push_back(v[0]);
      return absl::OkStatus();
    });
    if (!status.ok()) return status;
    if (trajectory.stamps.size() != trajectory.size()) {
      return absl::InvalidArgumentError(absl::StrCat(times_path, " has ", trajectory.stamps.size(),
                                                     " timestamps for the ", trajectory.size(), " poses of ", path));
    }
  }
  return trajectory;
}

absl::StatusOr<TrajectoryFormat> DetectTrajectoryFormat(const std::string& path) {
  size_t columns = 0;
  int first_line = 0;
  absl::Status status = ForEachDataLine(path, [&](int line, const std::vector<double>& v) {
    columns = v.size();
    first_line = line;
    return absl::CancelledError();  // the first data line decides; stop reading
  });
  if (!status.ok() && !absl::IsCancelled(status)) return status;
  if (columns == 0) return absl::InvalidArgumentError(absl::StrCat(path, ": no poses"));
  if (columns == 8) return TrajectoryFormat::kTum;
  if (columns == 12) return TrajectoryFormat::kKitti;
  return absl::InvalidArgumentError(absl::StrCat(path, ":", first_line, ": ", columns,
                                                 " values per line is neither TUM (8) nor KITTI (12)"));
}

}  // namespace ratslam::eval
