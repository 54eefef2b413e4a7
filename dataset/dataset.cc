#include "dataset/dataset.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "core/angles.h"
#include "dataset/rosbag_dataset.h"
#include "dataset/text_file.h"
#include "dataset/trajectory_io.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "opencv2/videoio.hpp"

namespace ratslam::dataset {
namespace {

namespace fs = std::filesystem;

bool IsImageFile(const fs::path& p) {
  const std::string ext = absl::AsciiStrToLower(p.extension().string());
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".bmp" || ext == ".pgm" || ext == ".ppm" ||
         ext == ".tif" || ext == ".tiff";
}

std::vector<std::string> ImagesIn(const fs::path& dir) {
  std::vector<std::string> images;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.is_regular_file() && IsImageFile(entry.path())) images.push_back(entry.path().string());
  }
  std::sort(images.begin(), images.end());
  return images;
}

// Makes 8-bit grey or BGR out of whatever the decoder produced.
absl::StatusOr<cv::Mat> Normalise(cv::Mat image, const std::string& name) {
  if (image.empty()) return absl::InvalidArgumentError(absl::StrCat("cannot decode ", name));
  if (image.depth() != CV_8U) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": only 8-bit images are supported"));
  }
  if (image.channels() == 4) cv::cvtColor(image, image, cv::COLOR_BGRA2BGR);
  if (image.channels() != 1 && image.channels() != 3) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": ", image.channels(), " channels are not supported"));
  }
  return image;
}

class FileListDataset : public Dataset {
 public:
  std::vector<std::string> paths;

 protected:
  absl::StatusOr<cv::Mat> LoadImage(size_t i, std::string* name) override {
    *name = fs::path(paths[i]).filename().string();
    if (!fs::exists(paths[i])) return absl::NotFoundError(absl::StrCat("image ", paths[i], " does not exist"));
    return Normalise(cv::imread(paths[i], cv::IMREAD_UNCHANGED), paths[i]);
  }
};

// A dataset whose frames are a container's frames `frame_numbers` (a video, a bag).
class ContainerDataset : public Dataset {
 public:
  std::vector<size_t> frame_numbers;  // the container's frame of each dataset frame
};

class VideoDataset : public ContainerDataset {
 public:
  std::string path;
  cv::VideoCapture capture;
  size_t next = 0;  // the decoder's next frame

 protected:
  absl::StatusOr<cv::Mat> LoadImage(size_t i, std::string* name) override {
    const size_t wanted = frame_numbers[i];
    *name = absl::StrCat("frame ", wanted);
    if (wanted < next) {
      capture.set(cv::CAP_PROP_POS_FRAMES, static_cast<double>(wanted));
      next = wanted;
    }
    while (next < wanted) {
      if (!capture.grab()) return absl::DataLossError(absl::StrCat(path, ": cannot decode frame ", next));
      ++next;
    }
    cv::Mat image;
    if (!capture.read(image)) return absl::DataLossError(absl::StrCat(path, ": cannot decode frame ", wanted));
    ++next;
    return Normalise(image, absl::StrCat(path, " frame ", wanted));
  }
};

class RosbagDataset : public ContainerDataset {
 public:
  std::unique_ptr<bag::BagReader> reader;

 protected:
  absl::StatusOr<cv::Mat> LoadImage(size_t i, std::string* name) override {
    absl::StatusOr<cv::Mat> image = reader->DecodeImage(frame_numbers[i], name);
    if (!image.ok()) return image.status();
    return Normalise(std::move(*image), absl::StrCat(reader->path(), " ", *name));
  }
};

// One timestamp per line (KITTI's times.txt).
absl::StatusOr<std::vector<double>> ReadTimes(const std::string& path) {
  std::vector<double> stamps;
  absl::Status s = ForEachRecord(path, [&](int line, const std::vector<absl::string_view>& fields) {
    absl::StatusOr<std::vector<double>> v = ParseNumbers(path, line, fields, 1, "a time");
    if (!v.ok()) return v.status();
    stamps.push_back((*v)[0]);
    return absl::OkStatus();
  });
  if (!s.ok()) return s;
  return stamps;
}

struct OdometryRows {
  std::vector<double> t;
  std::vector<Odometry> odometry;
};

absl::StatusOr<OdometryRows> ReadOdometryCsv(const std::string& path) {
  OdometryRows rows;
  absl::Status s = ForEachRecord(path, [&](int line, const std::vector<absl::string_view>& fields) -> absl::Status {
    if (rows.t.empty() && !fields.empty() && !ParseNumber(path, line, fields[0]).ok()) {
      return absl::OkStatus();  // a header line
    }
    absl::StatusOr<std::vector<double>> v = ParseNumbers(path, line, fields, 3, "t, v_trans, v_rot");
    if (!v.ok()) return v.status();
    if (!rows.t.empty() && !((*v)[0] > rows.t.back())) {
      return absl::InvalidArgumentError(absl::StrCat(path, ":", line, ": timestamps must increase"));
    }
    rows.t.push_back((*v)[0]);
    rows.odometry.push_back({(*v)[1], (*v)[2]});
    return absl::OkStatus();
  });
  if (!s.ok()) return s;
  return rows;
}

// Pairs TUM-format ground truth with frame timestamps.
absl::Status AttachTumTruth(const std::string& path, const std::vector<double>& stamps, double max_dt,
                            Pose2D (*planar)(const Eigen::Vector3d&, const Eigen::Quaterniond&),
                            std::vector<std::optional<Pose2D>>& truth) {
  absl::StatusOr<Trajectory> gt = ReadTumTrajectory(path);
  if (!gt.ok()) return gt.status();
  for (const auto& [g, f] : AssociateByTime(gt->stamps, stamps, max_dt)) {
    truth[f] = planar(gt->positions[g], gt->orientations[g]);
  }
  return absl::OkStatus();
}

double DefaultRate(DatasetFormat format, double rate) {
  if (rate > 0) return rate;
  return format == DatasetFormat::kNordland ? 2.5 : 10.0;
}

// The formats that are one file rather than a folder (a rosbag2 bag is a folder, but one
// recording like a file: its side files are beside it).
bool IsFileFormat(DatasetFormat format) { return format == DatasetFormat::kVideo || format == DatasetFormat::kRosbag; }

absl::StatusOr<DatasetFormat> Detect(const fs::path& path) {
  if (fs::is_regular_file(path)) {
    const std::string ext = absl::AsciiStrToLower(path.extension().string());
    return ext == ".bag" || ext == ".db3" ? DatasetFormat::kRosbag : DatasetFormat::kVideo;
  }
  if (!fs::is_directory(path)) return absl::NotFoundError(absl::StrCat("no dataset at ", path.string()));
  if (fs::exists(path / "metadata.yaml")) return DatasetFormat::kRosbag;  // rosbag2
  if (fs::exists(path / "times.txt") && (fs::is_directory(path / "image_0") || fs::is_directory(path / "image_2"))) {
    return DatasetFormat::kKitti;
  }
  if (fs::exists(path / "rgb.txt")) return DatasetFormat::kTum;
  for (const auto& entry : fs::directory_iterator(path)) {
    const std::string name = entry.path().filename().string();
    if (absl::StartsWith(name, "images-") && IsImageFile(entry.path())) return DatasetFormat::kNordland;
  }
  return DatasetFormat::kFolder;
}

}  // namespace

absl::StatusOr<DatasetFormat> ParseDatasetFormat(const std::string& name) {
  static const std::map<std::string, DatasetFormat> kNames = {
      {"auto", DatasetFormat::kAuto},     {"kitti", DatasetFormat::kKitti}, {"tum", DatasetFormat::kTum},
      {"folder", DatasetFormat::kFolder}, {"video", DatasetFormat::kVideo}, {"nordland", DatasetFormat::kNordland},
      {"rosbag", DatasetFormat::kRosbag}};
  auto it = kNames.find(name);
  if (it == kNames.end()) {
    return absl::InvalidArgumentError(absl::StrCat("unknown dataset format \"", name,
                                                   "\"; expected auto, kitti, tum, folder, video, nordland or rosbag"));
  }
  return it->second;
}

absl::StatusOr<OdometrySource> ParseOdometrySource(const std::string& name) {
  if (name == "auto") return OdometrySource::kAuto;
  if (name == "dataset") return OdometrySource::kDataset;
  if (name == "groundtruth") return OdometrySource::kGroundTruth;
  if (name == "visual") return OdometrySource::kVisual;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown odometry source \"", name, "\"; expected auto, dataset, groundtruth or visual"));
}

const char* DatasetFormatName(DatasetFormat format) {
  switch (format) {
    case DatasetFormat::kAuto:
      return "auto";
    case DatasetFormat::kKitti:
      return "kitti";
    case DatasetFormat::kTum:
      return "tum";
    case DatasetFormat::kFolder:
      return "folder";
    case DatasetFormat::kVideo:
      return "video";
    case DatasetFormat::kNordland:
      return "nordland";
    case DatasetFormat::kRosbag:
      return "rosbag";
    case DatasetFormat::kSimulated:
      return "simulated";
  }
  return "?";
}

void Dataset::Init(DatasetFormat format, std::string description, std::vector<double> stamps,
                   std::vector<std::optional<Pose2D>> truth, std::vector<Odometry> odometry) {
  format_ = format;
  description_ = std::move(description);
  stamps_ = std::move(stamps);
  truth_ = std::move(truth);
  odometry_ = std::move(odometry);
}

bool Dataset::has_ground_truth() const {
  return std::any_of(truth_.begin(), truth_.end(), [](const auto& t) { return t.has_value(); });
}

absl::Status Dataset::Read(size_t i, DatasetFrame* frame) {
  if (i >= size()) return absl::OutOfRangeError(absl::StrCat("frame ", i, " of a ", size(), "-frame dataset"));
  absl::StatusOr<cv::Mat> image = LoadImage(i, &frame->name);
  if (!image.ok()) return image.status();
  frame->index = i;
  frame->timestamp = stamps_[i];
  frame->image = std::move(*image);
  frame->truth = truth_[i];
  frame->odometry = odometry_.empty() ? std::nullopt : std::optional<Odometry>(odometry_[i]);
  return absl::OkStatus();
}

class SubsetDataset final : public Dataset {
 public:
  SubsetDataset(std::unique_ptr<Dataset> inner, std::vector<size_t> keep)
      : inner_(std::move(inner)), keep_(std::move(keep)) {
    format_ = inner_->format_;
    camera_fov_deg_ = inner_->camera_fov_deg_;
    for (size_t i : keep_) {
      stamps_.push_back(inner_->stamps_[i]);
      truth_.push_back(inner_->truth_[i]);
      if (!inner_->odometry_.empty()) odometry_.push_back(inner_->odometry_[i]);
    }
    description_ = absl::StrCat(inner_->description_, "; ", keep_.size(), " of its frames, from ", keep_.front(),
                                keep_.size() > 1 ? absl::StrCat(" every ", keep_[1] - keep_[0]) : "");
  }

 private:
  absl::StatusOr<cv::Mat> LoadImage(size_t i, std::string* name) override {
    DatasetFrame frame;
    if (absl::Status s = inner_->Read(keep_[i], &frame); !s.ok()) return s;
    *name = std::move(frame.name);
    return std::move(frame.image);
  }

  std::unique_ptr<Dataset> inner_;
  std::vector<size_t> keep_;
};

absl::StatusOr<std::unique_ptr<Dataset>> Subset(std::unique_ptr<Dataset> dataset, size_t first, size_t step,
                                                size_t count) {
  if (step == 0) return absl::InvalidArgumentError("--step must be at least 1");
  const size_t n = dataset->size();
  if (first >= n) {
    return absl::InvalidArgumentError(
        absl::StrCat("first frame ", first, " is beyond the ", n, " frames of ", dataset->description()));
  }
  std::vector<size_t> keep;
  for (size_t i = first; i < n && (count == 0 || keep.size() < count); i += step) keep.push_back(i);
  return std::unique_ptr<Dataset>(new SubsetDataset(std::move(dataset), std::move(keep)));
}

namespace {

// What a format's reader finds on disk: every frame, before the subset is taken.
struct Frames {
  std::unique_ptr<ContainerDataset> container;  // a video or a bag; null for image files
  std::vector<std::string> paths;               // image files, for the file-list formats
  std::vector<double> stamps;
  std::vector<std::optional<Pose2D>> truth;
  std::optional<OdometryRows> own_odometry;
  std::optional<BagFrames> bag;
};

// The format asked for, or the one detected; NotFound when `path_text` is not the file or
// folder that format needs.
absl::StatusOr<DatasetFormat> FormatAt(const std::string& path_text, DatasetFormat format) {
  const fs::path path(path_text);
  if (format == DatasetFormat::kAuto) {
    absl::StatusOr<DatasetFormat> detected = Detect(path);
    if (!detected.ok()) return detected.status();
    format = *detected;
  }
  if (format == DatasetFormat::kRosbag ? !fs::exists(path)
      : IsFileFormat(format)           ? !fs::is_regular_file(path)
                                       : !fs::is_directory(path)) {
    return absl::NotFoundError(absl::StrCat(path_text, " is not a ", IsFileFormat(format) ? "file" : "folder"));
  }
  return format;
}

absl::StatusOr<Frames> ReadKitti(const fs::path& path, const DatasetOptions& options) {
  Frames frames;
  const fs::path camera = path / options.kitti_camera;
  if (!fs::is_directory(camera)) return absl::NotFoundError(absl::StrCat("no ", camera.string(), " folder"));
  frames.paths = ImagesIn(camera);
  absl::StatusOr<std::vector<double>> times = ReadTimes((path / "times.txt").string());
  if (!times.ok()) return times.status();
  frames.stamps = std::move(*times);
  if (frames.stamps.size() != frames.paths.size()) {
    return absl::InvalidArgumentError(absl::StrCat((path / "times.txt").string(), " has ", frames.stamps.size(),
                                                   " times for the ", frames.paths.size(), " images of ",
                                                   camera.string()));
  }
  frames.truth.resize(frames.paths.size());
  const fs::path poses = path.parent_path().parent_path() / "poses" / (path.filename().string() + ".txt");
  if (fs::exists(poses)) {
    absl::StatusOr<Trajectory> gt = ReadKittiTrajectory(poses.string());
    if (!gt.ok()) return gt.status();
    if (gt->size() != frames.paths.size()) {
      return absl::InvalidArgumentError(
          absl::StrCat(poses.string(), " has ", gt->size(), " poses for ", frames.paths.size(), " images"));
    }
    for (size_t i = 0; i < frames.paths.size(); ++i)
      frames.truth[i] = PlanarFromKittiCamera(gt->positions[i], gt->orientations[i]);
  }
  return frames;
}

absl::StatusOr<Frames> ReadTum(const fs::path& path, const DatasetOptions& options) {
  Frames frames;
  const std::string rgb = (path / "rgb.txt").string();
  absl::Status s = ForEachRecord(rgb, [&](int line, const std::vector<absl::string_view>& fields) -> absl::Status {
    if (fields.size() != 2) {
      return absl::InvalidArgumentError(absl::StrCat(rgb, ":", line, ": expected \"timestamp filename\""));
    }
    absl::StatusOr<double> t = ParseNumber(rgb, line, fields[0]);
    if (!t.ok()) return t.status();
    frames.stamps.push_back(*t);
    frames.paths.push_back((path / std::string(fields[1])).string());
    return absl::OkStatus();
  });
  if (!s.ok()) return s;
  frames.truth.resize(frames.paths.size());
  if (fs::exists(path / "groundtruth.txt")) {
    s = AttachTumTruth((path / "groundtruth.txt").string(), frames.stamps, options.max_dt, &PlanarFromOpticalFrame,
                       frames.truth);
    if (!s.ok()) return s;
  }
  return frames;
}

// An image folder, or Nordland's (only its images-NNNNN files).
Frames ReadImageFolder(const fs::path& path, DatasetFormat format) {
  Frames frames;
  frames.paths = ImagesIn(path);
  if (format == DatasetFormat::kNordland) {
    std::erase_if(frames.paths,
                  [](const std::string& p) { return !absl::StartsWith(fs::path(p).filename().string(), "images-"); });
  }
  return frames;
}

absl::StatusOr<Frames> ReadVideo(const std::string& path_text) {
  Frames frames;
  auto video = std::make_unique<VideoDataset>();
  video->path = path_text;
  if (!video->capture.open(path_text)) return absl::InvalidArgumentError(absl::StrCat("cannot open video ", path_text));
  const double fps = video->capture.get(cv::CAP_PROP_FPS);
  // Count the frames by grabbing them: container frame counts are often wrong.
  for (size_t n = 0; video->capture.grab(); ++n) {
    const double ms = video->capture.get(cv::CAP_PROP_POS_MSEC);
    frames.stamps.push_back(ms > 0 || n == 0 ? ms / 1000.0 : static_cast<double>(n) / (fps > 0 ? fps : 25.0));
    video->frame_numbers.push_back(n);
  }
  video->capture.set(cv::CAP_PROP_POS_FRAMES, 0);
  if (frames.stamps.empty()) return absl::InvalidArgumentError(absl::StrCat(path_text, ": no frames could be decoded"));
  frames.container = std::move(video);
  return frames;
}

absl::StatusOr<Frames> ReadRosbag(const std::string& path_text, const DatasetOptions& options) {
  Frames frames;
  absl::StatusOr<BagFrames> read = ReadBagFrames(path_text, options);
  if (!read.ok()) return read.status();
  frames.bag = std::move(*read);
  frames.stamps = frames.bag->stamps;
  if (!frames.bag->odometry.empty()) frames.own_odometry = OdometryRows{frames.bag->stamps, frames.bag->odometry};
  auto bag = std::make_unique<RosbagDataset>();
  bag->reader = std::move(frames.bag->reader);
  for (size_t i = 0; i < frames.stamps.size(); ++i) bag->frame_numbers.push_back(i);
  frames.container = std::move(bag);
  return frames;
}

absl::StatusOr<Frames> ReadFormat(DatasetFormat format, const std::string& path_text, const DatasetOptions& options) {
  const fs::path path(path_text);
  switch (format) {
    case DatasetFormat::kKitti:
      return ReadKitti(path, options);
    case DatasetFormat::kTum:
      return ReadTum(path, options);
    case DatasetFormat::kNordland:
    case DatasetFormat::kFolder:
      return ReadImageFolder(path, format);
    case DatasetFormat::kVideo:
      return ReadVideo(path_text);
    case DatasetFormat::kRosbag:
      return ReadRosbag(path_text, options);
    case DatasetFormat::kAuto:
    case DatasetFormat::kSimulated:
      break;
  }
  return absl::InvalidArgumentError("simulated datasets are made by the simulator, not opened");
}

// groundtruth.txt in `side_dir` (TUM format, the body's pose), when there is one.
absl::Status AttachSideTruth(const fs::path& side_dir, size_t n, double max_dt, Frames& frames) {
  frames.truth.assign(n, std::nullopt);
  if (!fs::exists(side_dir / "groundtruth.txt")) return absl::OkStatus();
  return AttachTumTruth((side_dir / "groundtruth.txt").string(), frames.stamps, max_dt, &PlanarFromBodyFrame,
                        frames.truth);
}

// An image folder's or a video's clock (odometry.csv, else times.txt, else the rate) and
// ground truth, from the files beside it.
absl::Status ReadFolderSideFiles(const fs::path& side_dir, DatasetFormat format, size_t n,
                                 const DatasetOptions& options, Frames& frames) {
  const fs::path csv = side_dir / "odometry.csv";
  if (fs::exists(csv)) {
    absl::StatusOr<OdometryRows> rows = ReadOdometryCsv(csv.string());
    if (!rows.ok()) return rows.status();
    if (rows->t.size() != n) {
      return absl::InvalidArgumentError(
          absl::StrCat(csv.string(), " has ", rows->t.size(), " rows for ", n, " frames; it needs one per frame"));
    }
    frames.stamps = rows->t;  // the odometry's clock is the frames' clock
    frames.own_odometry = std::move(*rows);
  }
  const fs::path times = side_dir / "times.txt";
  if (frames.stamps.empty() && fs::exists(times)) {
    absl::StatusOr<std::vector<double>> read = ReadTimes(times.string());
    if (!read.ok()) return read.status();
    frames.stamps = std::move(*read);
    if (frames.stamps.size() != n) {
      return absl::InvalidArgumentError(
          absl::StrCat(times.string(), " has ", frames.stamps.size(), " times for ", n, " frames"));
    }
  }
  if (frames.stamps.empty()) {
    for (size_t i = 0; i < n; ++i)
      frames.stamps.push_back(static_cast<double>(i) / DefaultRate(format, options.rate_hz));
  }
  return AttachSideTruth(side_dir, n, options.max_dt, frames);
}

// What the format's own files did not give: the clock and the ground truth.
absl::Status AddClockAndTruth(DatasetFormat format, const std::string& path_text, size_t n,
                              const DatasetOptions& options, Frames& frames) {
  // Side files (groundtruth.txt) are beside a file, and beside a rosbag2 folder too.
  const fs::path path(path_text);
  const fs::path side_dir = IsFileFormat(format) ? path.parent_path() : path;
  if (format == DatasetFormat::kFolder || format == DatasetFormat::kVideo) {
    return ReadFolderSideFiles(side_dir, format, n, options, frames);
  }
  if (format == DatasetFormat::kRosbag) return AttachSideTruth(side_dir, n, options.max_dt, frames);
  if (format == DatasetFormat::kNordland) {
    for (size_t i = 0; i < n; ++i) {
      frames.stamps.push_back(static_cast<double>(i) / DefaultRate(format, options.rate_hz));
      frames.truth.push_back(Pose2D{static_cast<double>(i), 0, 0});  // frames along the line
    }
  }
  return absl::OkStatus();
}

absl::Status CheckStampsIncrease(const std::string& path_text, const std::vector<double>& stamps) {
  for (size_t i = 1; i < stamps.size(); ++i) {
    if (!(stamps[i] > stamps[i - 1])) {
      return absl::InvalidArgumentError(absl::StrCat(path_text, ": frame ", i, " is not later than frame ", i - 1, " (",
                                                     stamps[i], " <= ", stamps[i - 1], ")"));
    }
  }
  return absl::OkStatus();
}

// The subset asked for.
absl::StatusOr<std::vector<size_t>> FramesToKeep(const std::string& path_text, size_t n,
                                                 const DatasetOptions& options) {
  std::vector<size_t> keep;
  const size_t step = std::max<size_t>(options.step, 1);
  for (size_t i = options.first; i < n && (options.count == 0 || keep.size() < options.count); i += step)
    keep.push_back(i);
  if (keep.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("first frame ", options.first, " is beyond the ", n, " frames of ", path_text));
  }
  return keep;
}

// The reader of the kept frames: the image files' list, or the container's frame numbers.
std::unique_ptr<Dataset> ReaderOfKept(Frames& frames, const std::vector<size_t>& keep) {
  if (!frames.container) {
    auto files = std::make_unique<FileListDataset>();
    for (size_t i : keep) files->paths.push_back(frames.paths[i]);
    return files;
  }
  std::vector<size_t> numbers;
  for (size_t i : keep) numbers.push_back(frames.container->frame_numbers[i]);
  frames.container->frame_numbers = std::move(numbers);
  return std::move(frames.container);
}

OdometrySource ChosenOdometry(const DatasetOptions& options, const Frames& frames) {
  if (options.odometry != OdometrySource::kAuto) return options.odometry;
  return frames.own_odometry ? OdometrySource::kDataset : OdometrySource::kVisual;
}

// The odometry each kept frame carries (empty: visual odometry).
absl::StatusOr<std::vector<Odometry>> OdometryOfKept(OdometrySource source, DatasetFormat format,
                                                     const std::string& path_text, const DatasetOptions& options,
                                                     const Frames& frames, const std::vector<size_t>& keep) {
  std::vector<Odometry> odometry;
  if (source == OdometrySource::kDataset) {
    if (!frames.own_odometry) {
      return absl::InvalidArgumentError(
          absl::StrCat(path_text, " has no odometry.csv; use visual or groundtruth odometry"));
    }
    if (format == DatasetFormat::kRosbag) return KeepOdometry(frames.stamps, frames.own_odometry->odometry, keep);
    for (size_t i : keep) odometry.push_back(frames.own_odometry->odometry[i]);
  } else if (source == OdometrySource::kGroundTruth) {
    std::vector<TimedPose> route;
    for (size_t i : keep) {
      if (!frames.truth[i]) {
        return absl::InvalidArgumentError(
            absl::StrCat("frame ", i, " of ", path_text, " has no ground truth to difference into odometry"));
      }
      route.push_back({frames.stamps[i], *frames.truth[i]});
    }
    odometry = OdometryFromRoute(route, options.noise);
  }
  return odometry;
}

std::string Describe(DatasetFormat format, const std::string& path_text, const Dataset& dataset, OdometrySource source,
                     const Frames& frames) {
  std::string odometry_name = source == OdometrySource::kDataset       ? "its own odometry"
                              : source == OdometrySource::kGroundTruth ? "odometry from ground truth"
                                                                       : "visual odometry";
  const std::optional<BagFrames>& bag = frames.bag;
  if (bag) {
    odometry_name = absl::StrCat("images from ", bag->image_topic, ", ", odometry_name,
                                 source == OdometrySource::kDataset ? absl::StrCat(" from ", bag->odom_topic) : "");
  }
  return absl::StrCat(DatasetFormatName(format), " dataset ", path_text, ": ", dataset.size(), " frames, ",
                      odometry_name,
                      !dataset.has_ground_truth()   ? ", no ground truth"
                      : dataset.truth_is_position() ? ", with ground truth"
                                                    : ", truth: each frame's place along the route",
                      bag ? bag->notes : "");
}

// KITTI calibration: the horizontal field of view of the chosen camera, when calib.txt
// gives its focal length and the first image can be read.
absl::StatusOr<std::optional<double>> KittiFieldOfView(const fs::path& path, const std::string& kitti_camera,
                                                       Dataset& dataset) {
  if (!fs::exists(path / "calib.txt")) return std::nullopt;
  // Lines "P0: 12 numbers" ..., or the same without the names, P0 to P3 in order.
  const int wanted = kitti_camera == "image_2" ? 2 : 0;
  const std::string key = absl::StrCat("P", wanted, ":");
  double fx = 0;
  int record = 0;
  absl::Status s = ForEachRecord((path / "calib.txt").string(), [&](int line, const auto& fields) -> absl::Status {
    const bool named = fields.size() == 13 && fields[0] == key;
    const bool unnamed = fields.size() == 12 && record == wanted;
    ++record;
    if (named || unnamed) {
      absl::StatusOr<double> v = ParseNumber((path / "calib.txt").string(), line, fields[named ? 1 : 0]);
      if (!v.ok()) return v.status();
      fx = *v;
    }
    return absl::OkStatus();
  });
  if (!s.ok()) return s;
  DatasetFrame first;
  if (fx > 0 && dataset.Read(0, &first).ok()) return 2 * std::atan(first.image.cols / (2 * fx)) * 180 / kPi;
  return std::nullopt;
}

}  // namespace

absl::StatusOr<std::unique_ptr<Dataset>> OpenDataset(const std::string& path_text, const DatasetOptions& options) {
  absl::StatusOr<DatasetFormat> format = FormatAt(path_text, options.format);
  if (!format.ok()) return format.status();
  absl::StatusOr<Frames> frames = ReadFormat(*format, path_text, options);
  if (!frames.ok()) return frames.status();
  const size_t n = IsFileFormat(*format) ? frames->stamps.size() : frames->paths.size();
  if (n == 0) return absl::InvalidArgumentError(absl::StrCat("no images in ", path_text));
  if (absl::Status s = AddClockAndTruth(*format, path_text, n, options, *frames); !s.ok()) return s;
  if (absl::Status s = CheckStampsIncrease(path_text, frames->stamps); !s.ok()) return s;

  absl::StatusOr<std::vector<size_t>> keep = FramesToKeep(path_text, n, options);
  if (!keep.ok()) return keep.status();
  std::unique_ptr<Dataset> dataset = ReaderOfKept(*frames, *keep);
  dataset->format_ = *format;
  for (size_t i : *keep) {
    dataset->stamps_.push_back(frames->stamps[i]);
    dataset->truth_.push_back(frames->truth[i]);
  }
  const OdometrySource source = ChosenOdometry(options, *frames);
  absl::StatusOr<std::vector<Odometry>> odometry = OdometryOfKept(source, *format, path_text, options, *frames, *keep);
  if (!odometry.ok()) return odometry.status();
  dataset->odometry_ = std::move(*odometry);
  dataset->description_ = Describe(*format, path_text, *dataset, source, *frames);

  if (*format == DatasetFormat::kKitti) {
    absl::StatusOr<std::optional<double>> fov = KittiFieldOfView(path_text, options.kitti_camera, *dataset);
    if (!fov.ok()) return fov.status();
    dataset->camera_fov_deg_ = *fov;
  }
  return dataset;
}

}  // namespace ratslam::dataset
