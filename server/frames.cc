#include "server/frames.h"

#include <cmath>

#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_cat.h"

namespace ratslam::server {
namespace {

uint32_t BigEndian32(const unsigned char* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}

uint32_t BigEndian16(const unsigned char* p) { return (uint32_t{p[0]} << 8) | uint32_t{p[1]}; }

uint32_t BytesPerPixelOf(v1::Image::Encoding encoding) {
  return encoding == v1::Image::ENCODING_GRAY8 ? 1 : 3;
}

}  // namespace

std::optional<std::pair<uint32_t, uint32_t>> CompressedImageSize(const std::string& data) {
  const auto* p = reinterpret_cast<const unsigned char*>(data.data());
  const size_t n = data.size();
  static constexpr unsigned char kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (n >= 24 && std::equal(kPng, kPng + 8, p) && std::equal(p + 12, p + 16, "IHDR")) {
    return std::make_pair(BigEndian32(p + 16), BigEndian32(p + 20));
  }
  if (n >= 4 && p[0] == 0xff && p[1] == 0xd8) {
    // Walk the JPEG markers to the first start-of-frame.
    size_t i = 2;
    while (i + 4 <= n) {
      if (p[i] != 0xff) return std::nullopt;
      const unsigned char marker = p[i + 1];
      if (marker == 0xff) {  // fill byte
        ++i;
        continue;
      }
      const size_t length = BigEndian16(p + i + 2);
      const bool sof = marker >= 0xc0 && marker <= 0xcf && marker != 0xc4 && marker != 0xc8 && marker != 0xcc;
      if (sof) {
        if (i + 9 > n) return std::nullopt;
        return std::make_pair(BigEndian16(p + i + 7), BigEndian16(p + i + 5));
      }
      if (length < 2) return std::nullopt;
      i += 2 + length;
    }
  }
  return std::nullopt;
}

absl::Status CheckImage(const v1::Image& image, uint32_t max_pixels) {
  const uint64_t w = image.width(), h = image.height();
  switch (image.encoding()) {
    case v1::Image::ENCODING_GRAY8:
    case v1::Image::ENCODING_BGR8:
    case v1::Image::ENCODING_RGB8: {
      if (w == 0 || h == 0) {
        return absl::InvalidArgumentError("image.width and image.height are required for raw encodings");
      }
      if (w * h > max_pixels) {
        return absl::ResourceExhaustedError(
            absl::StrCat("image is ", w, "x", h, " pixels, more than the server's limit of ", max_pixels));
      }
      const uint64_t expected = w * h * BytesPerPixelOf(image.encoding());
      if (image.data().size() != expected) {
        return absl::InvalidArgumentError(absl::StrCat("image.data has ", image.data().size(), " bytes; a ", w, "x",
                                                       h, " ", v1::Image::Encoding_Name(image.encoding()),
                                                       " image has ", expected));
      }
      return absl::OkStatus();
    }
    case v1::Image::ENCODING_PNG_OR_JPEG: {
      const auto size = CompressedImageSize(image.data());
      if (!size) return absl::InvalidArgumentError("image.data is not a PNG or JPEG file");
      if (uint64_t{size->first} * size->second > max_pixels || size->first == 0 || size->second == 0) {
        return absl::ResourceExhaustedError(absl::StrCat("image is ", size->first, "x", size->second,
                                                         " pixels; the server takes 1 to ", max_pixels));
      }
      if ((w != 0 && w != size->first) || (h != 0 && h != size->second)) {
        return absl::InvalidArgumentError(absl::StrCat("image.width/height say ", w, "x", h, " but the file is ",
                                                       size->first, "x", size->second));
      }
      return absl::OkStatus();
    }
    default:
      return absl::InvalidArgumentError("image.encoding must be set (ENCODING_PNG_OR_JPEG, _GRAY8, _BGR8, _RGB8)");
  }
}

absl::Status CheckFrame(const v1::Frame& frame, uint32_t max_pixels) {
  if (!std::isfinite(frame.timestamp())) {
    return absl::InvalidArgumentError(absl::StrCat("frame ", frame.seq(), ": timestamp must be finite"));
  }
  if (frame.has_odometry() && (!std::isfinite(frame.odometry().v_trans()) || !std::isfinite(frame.odometry().v_rot()))) {
    return absl::InvalidArgumentError(absl::StrCat("frame ", frame.seq(), ": odometry.v_trans and v_rot must be finite"));
  }
  if (!frame.has_image() && !frame.has_odometry()) {
    return absl::InvalidArgumentError(absl::StrCat("frame ", frame.seq(), ": needs an image, odometry, or both"));
  }
  if (frame.has_image()) {
    if (absl::Status s = CheckImage(frame.image(), max_pixels); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat("frame ", frame.seq(), ": ", s.message()));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<ImageView> DecodeImage(const v1::Image& image, cv::Mat& decoded) {
  const auto* data = reinterpret_cast<const uint8_t*>(image.data().data());
  const int w = static_cast<int>(image.width()), h = static_cast<int>(image.height());
  switch (image.encoding()) {
    case v1::Image::ENCODING_GRAY8:
      return ImageView{data, w, h, w, PixelFormat::kGray8};
    case v1::Image::ENCODING_BGR8:
      return ImageView{data, w, h, 3 * w, PixelFormat::kBgr8};
    case v1::Image::ENCODING_RGB8:
      return ImageView{data, w, h, 3 * w, PixelFormat::kRgb8};
    default: {
      const cv::Mat bytes(1, static_cast<int>(image.data().size()), CV_8UC1, const_cast<uint8_t*>(data));
      try {
        decoded = cv::imdecode(bytes, cv::IMREAD_ANYCOLOR);
      } catch (const cv::Exception& e) {
        return absl::InvalidArgumentError(absl::StrCat("image does not decode: ", e.what()));
      }
      if (decoded.empty() || decoded.depth() != CV_8U || (decoded.channels() != 1 && decoded.channels() != 3)) {
        return absl::InvalidArgumentError("image does not decode as an 8-bit grey or colour PNG/JPEG");
      }
      return ImageView{decoded.data, decoded.cols, decoded.rows, static_cast<int>(decoded.step[0]),
                       decoded.channels() == 1 ? PixelFormat::kGray8 : PixelFormat::kBgr8};
    }
  }
}

absl::StatusOr<Frame> ToEngineFrame(const v1::Frame& frame, cv::Mat& decoded) {
  Frame f;
  f.timestamp = frame.timestamp();
  if (frame.has_odometry()) f.odometry = Odometry{frame.odometry().v_trans(), frame.odometry().v_rot()};
  if (frame.has_image()) {
    absl::StatusOr<ImageView> image = DecodeImage(frame.image(), decoded);
    if (!image.ok()) return image.status();
    f.image = *image;
  }
  return f;
}

v1::LandmarkEvent ToLandmarkEvent(const LandmarkEvent& event) {
  v1::LandmarkEvent out;
  switch (event.kind) {
    case LandmarkKind::kMatched:
      out.set_kind(v1::LandmarkEvent::KIND_MATCHED);
      break;
    case LandmarkKind::kCreated:
      out.set_kind(v1::LandmarkEvent::KIND_CREATED);
      break;
    case LandmarkKind::kNone:
      out.set_kind(v1::LandmarkEvent::KIND_NONE);
      break;
  }
  if (event.id != kNoId) out.set_id(event.id);
  out.set_distance(std::isfinite(event.distance) ? event.distance : -1.0);
  return out;
}

v1::PoseUpdate ToPoseUpdate(uint64_t seq, const FrameResult& result) {
  v1::PoseUpdate update;
  update.set_seq(seq);
  update.mutable_pose()->set_x(result.pose.x);
  update.mutable_pose()->set_y(result.pose.y);
  update.mutable_pose()->set_theta(result.pose.theta);
  if (result.experience_id) {
    update.set_experience_id(*result.experience_id);
    update.set_has_experience(true);
  }
  *update.mutable_landmark() = ToLandmarkEvent(result.landmark);
  update.set_loop_closure(result.loop_closure);
  update.set_new_experience(result.new_experience.has_value());
  return update;
}

}  // namespace ratslam::server
