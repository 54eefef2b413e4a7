#include "server/frames.h"

#include <cmath>
#include <csetjmp>
#include <cstdio>

#include <jpeglib.h>
#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_cat.h"
#include "common/field_error.h"
#include "common/status_macros.h"

namespace ratslam::server {
namespace {

uint32_t BigEndian32(const unsigned char* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}

uint32_t BytesPerPixelOf(v1::Image::Encoding encoding) { return encoding == v1::Image::ENCODING_GRAY8 ? 1 : 3; }

// libjpeg, as the decoder reads a file: errors jump back to the call that met them (no
// C++ object lives between the setjmp and the calls that may jump), and a progressive file
// stops at kMaxJpegScans scans, the cost of each of which is a pass over the whole image.
class JpegReader {
 public:
  explicit JpegReader(const std::string& data) : data_(data) {
    cinfo_.err = jpeg_std_error(&error_.pub);
    error_.pub.error_exit = &JpegReader::OnError;
    error_.pub.output_message = [](j_common_ptr) {};  // warnings are not news
    progress_.progress_monitor = &JpegReader::OnProgress;
    cinfo_.client_data = this;  // kept by jpeg_create_decompress, which may fail first
  }
  // Safe on a decompressor never (or half) created: it frees only what was allocated.
  ~JpegReader() { jpeg_destroy_decompress(&cinfo_); }
  JpegReader(const JpegReader&) = delete;
  JpegReader& operator=(const JpegReader&) = delete;

  // Reads up to the first scan: the frame header the decoder will use. (Creating the
  // decompressor may fail too, out of memory, so it is done under the same setjmp.)
  bool ReadHeader() {
    if (setjmp(error_.jump) != 0) return false;
    jpeg_create_decompress(&cinfo_);
    cinfo_.progress = &progress_;
    jpeg_mem_src(&cinfo_, reinterpret_cast<const unsigned char*>(data_.data()),
                 static_cast<unsigned long>(data_.size()));
    return jpeg_read_header(&cinfo_, TRUE) == JPEG_HEADER_OK;
  }
  uint32_t width() const { return cinfo_.image_width; }
  uint32_t height() const { return cinfo_.image_height; }
  bool gray() const { return cinfo_.num_components == 1; }

  // Decodes into `out` (rows of `stride` bytes, gray or BGR as gray() says).
  bool Decode(uint8_t* out, size_t stride) {
    if (setjmp(error_.jump) != 0) return false;
    cinfo_.out_color_space = gray() ? JCS_GRAYSCALE : JCS_EXT_BGR;
    jpeg_start_decompress(&cinfo_);
    while (cinfo_.output_scanline < cinfo_.output_height) {
      JSAMPROW row = out + stride * cinfo_.output_scanline;
      jpeg_read_scanlines(&cinfo_, &row, 1);
    }
    jpeg_finish_decompress(&cinfo_);
    return true;
  }

  // Why the last call failed.
  const char* error() const { return message_; }

 private:
  struct Error {
    jpeg_error_mgr pub;
    std::jmp_buf jump;
  };
  static JpegReader* Of(j_common_ptr cinfo) { return static_cast<JpegReader*>(cinfo->client_data); }
  [[noreturn]] static void OnError(j_common_ptr cinfo) {
    JpegReader* self = Of(cinfo);
    (*cinfo->err->format_message)(cinfo, self->message_);
    std::longjmp(self->error_.jump, 1);
  }
  static void OnProgress(j_common_ptr cinfo) {
    auto* d = reinterpret_cast<j_decompress_ptr>(cinfo);
    if (d->input_scan_number > kMaxJpegScans) {
      JpegReader* self = Of(cinfo);
      std::snprintf(self->message_, sizeof self->message_, "the JPEG has more than %d scans", kMaxJpegScans);
      std::longjmp(self->error_.jump, 1);
    }
  }

  const std::string& data_;
  jpeg_decompress_struct cinfo_{};
  Error error_{};
  jpeg_progress_mgr progress_{};
  char message_[JMSG_LENGTH_MAX] = "";
};

bool IsJpeg(const std::string& data) {
  return data.size() >= 3 && static_cast<unsigned char>(data[0]) == 0xff &&
         static_cast<unsigned char>(data[1]) == 0xd8 && static_cast<unsigned char>(data[2]) == 0xff;
}

}  // namespace

std::optional<std::pair<uint32_t, uint32_t>> CompressedImageSize(const std::string& data) {
  const auto* p = reinterpret_cast<const unsigned char*>(data.data());
  const size_t n = data.size();
  static constexpr unsigned char kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  // libpng reads IHDR first and only there, as this does.
  if (n >= 24 && std::equal(kPng, kPng + 8, p) && std::equal(p + 12, p + 16, "IHDR")) {
    return std::make_pair(BigEndian32(p + 16), BigEndian32(p + 20));
  }
  if (IsJpeg(data)) {
    // Markers as libjpeg walks them (some carry no length; a hand-written walk was fooled).
    JpegReader reader(data);
    if (reader.ReadHeader()) return std::make_pair(reader.width(), reader.height());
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
        return FieldError(w == 0 ? "image.width" : "image.height",
                          "image.width and image.height are required for raw encodings");
      }
      if (w * h > max_pixels) {
        return absl::ResourceExhaustedError(
            absl::StrCat("image is ", w, "x", h, " pixels, more than the server's limit of ", max_pixels));
      }
      const uint64_t expected = w * h * BytesPerPixelOf(image.encoding());
      if (image.data().size() != expected) {
        return FieldError("image.data",
                          absl::StrCat("image.data has ", image.data().size(), " bytes; a ", w, "x", h, " ",
                                       v1::Image::Encoding_Name(image.encoding()), " image has ", expected));
      }
      return absl::OkStatus();
    }
    case v1::Image::ENCODING_PNG_OR_JPEG: {
      const auto size = CompressedImageSize(image.data());
      if (!size) return FieldError("image.data", "image.data is not a PNG or JPEG file");
      if (uint64_t{size->first} * size->second > max_pixels || size->first == 0 || size->second == 0) {
        return absl::ResourceExhaustedError(
            absl::StrCat("image is ", size->first, "x", size->second, " pixels; the server takes 1 to ", max_pixels));
      }
      if ((w != 0 && w != size->first) || (h != 0 && h != size->second)) {
        return FieldError(
            w != 0 && w != size->first ? "image.width" : "image.height",
            absl::StrCat("image.width/height say ", w, "x", h, " but the file is ", size->first, "x", size->second));
      }
      return absl::OkStatus();
    }
    default:
      return FieldError("image.encoding", "image.encoding must be set (ENCODING_PNG_OR_JPEG, _GRAY8, _BGR8, _RGB8)");
  }
}

absl::Status CheckFrame(const v1::Frame& frame, uint32_t max_pixels) {
  if (!std::isfinite(frame.timestamp())) {
    return FieldError("timestamp", absl::StrCat("frame ", frame.seq(), ": timestamp must be finite"));
  }
  if (frame.has_odometry() &&
      (!std::isfinite(frame.odometry().v_trans()) || !std::isfinite(frame.odometry().v_rot()))) {
    return FieldError(std::isfinite(frame.odometry().v_trans()) ? "odometry.v_rot" : "odometry.v_trans",
                      absl::StrCat("frame ", frame.seq(), ": odometry.v_trans and v_rot must be finite"));
  }
  if (!frame.has_image() && !frame.has_odometry()) {
    return FieldError("image", absl::StrCat("frame ", frame.seq(), ": needs an image, odometry, or both"));
  }
  if (frame.has_image()) {
    if (absl::Status s = CheckImage(frame.image(), max_pixels); !s.ok()) {
      return WithMessagePrefix(s, absl::StrCat("frame ", frame.seq(), ": "));
    }
  }
  return absl::OkStatus();
}

uint64_t ImagePixels(const v1::Image& image) {
  if (image.encoding() == v1::Image::ENCODING_PNG_OR_JPEG) {
    const auto size = CompressedImageSize(image.data());
    return size ? uint64_t{size->first} * size->second : 0;
  }
  return uint64_t{image.width()} * image.height();
}

absl::StatusOr<ImageView> DecodeImage(const v1::Image& image, uint32_t max_pixels, cv::Mat& decoded) {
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
      if (IsJpeg(image.data())) {
        JpegReader reader(image.data());
        if (!reader.ReadHeader())
          return FieldError("image.data", absl::StrCat("image does not decode: ", reader.error()));
        if (uint64_t{reader.width()} * reader.height() > max_pixels || reader.width() == 0 || reader.height() == 0) {
          return absl::ResourceExhaustedError(absl::StrCat("image is ", reader.width(), "x", reader.height(),
                                                           " pixels; the server takes 1 to ", max_pixels));
        }
        decoded.create(static_cast<int>(reader.height()), static_cast<int>(reader.width()),
                       reader.gray() ? CV_8UC1 : CV_8UC3);
        if (!reader.Decode(decoded.data, decoded.step[0])) {
          return FieldError("image.data", absl::StrCat("image does not decode: ", reader.error()));
        }
        return ImageView{decoded.data, decoded.cols, decoded.rows, static_cast<int>(decoded.step[0]),
                         reader.gray() ? PixelFormat::kGray8 : PixelFormat::kBgr8};
      }
      const cv::Mat bytes(1, static_cast<int>(image.data().size()), CV_8UC1, const_cast<uint8_t*>(data));
      try {
        decoded = cv::imdecode(bytes, cv::IMREAD_ANYCOLOR);
      } catch (const cv::Exception& e) {
        // err, not what(): what() names OpenCV's source file and line.
        return FieldError("image.data", absl::StrCat("image does not decode: ", e.err));
      }
      if (decoded.empty() || decoded.depth() != CV_8U || (decoded.channels() != 1 && decoded.channels() != 3)) {
        return FieldError("image.data", "image does not decode as an 8-bit grey or colour PNG/JPEG");
      }
      if (decoded.total() > max_pixels) {
        return absl::ResourceExhaustedError(absl::StrCat("image decodes to ", decoded.cols, "x", decoded.rows,
                                                         " pixels; the server takes at most ", max_pixels));
      }
      return ImageView{decoded.data, decoded.cols, decoded.rows, static_cast<int>(decoded.step[0]),
                       decoded.channels() == 1 ? PixelFormat::kGray8 : PixelFormat::kBgr8};
    }
  }
}

absl::StatusOr<Frame> ToEngineFrame(const v1::Frame& frame, uint32_t max_pixels, cv::Mat& decoded) {
  Frame f;
  f.timestamp = frame.timestamp();
  if (frame.has_odometry()) f.odometry = Odometry{frame.odometry().v_trans(), frame.odometry().v_rot()};
  if (frame.has_image()) {
    RATSLAM_ASSIGN_OR_RETURN(f.image, DecodeImage(frame.image(), max_pixels, decoded));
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
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
    update.set_has_experience(true);  // for clients older than experience_id's presence
#pragma GCC diagnostic pop
  }
  *update.mutable_landmark() = ToLandmarkEvent(result.landmark);
  update.set_loop_closure(result.loop_closure);
  update.set_new_experience(result.new_experience.has_value());
  if (result.place) {
    update.set_localisation(ToProto(result.place->status));
    update.set_confidence(result.place->confidence);
    if (result.place->place != kNoId) update.set_place_id(result.place->place);
    update.set_relocalised(result.relocalised);
  }
  return update;
}

v1::Localisation ToProto(PlaceStatus status) {
  switch (status) {
    case PlaceStatus::kLost:
      return v1::LOCALISATION_LOST;
    case PlaceStatus::kTentative:
      return v1::LOCALISATION_TENTATIVE;
    case PlaceStatus::kLocalised:
      return v1::LOCALISATION_LOCALISED;
  }
  return v1::LOCALISATION_UNSPECIFIED;
}

}  // namespace ratslam::server
