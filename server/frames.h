// Frames on the wire: checking them, decoding their images, and the replies.
#ifndef RATSLAM_SERVER_FRAMES_H_
#define RATSLAM_SERVER_FRAMES_H_

#include <cstdint>
#include <optional>

#include <opencv2/core/mat.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/engine.h"
#include "core/types.h"
#include "ratslam/v1/slam.pb.h"

namespace ratslam::server {

// Width and height a PNG or JPEG header declares, as the decoder will read them, without
// decoding (nullopt when the bytes are neither).
std::optional<std::pair<uint32_t, uint32_t>> CompressedImageSize(const std::string& data);

// The cheap checks, before a frame is queued: finite numbers, an encoding, sizes that
// agree with the data, at most `max_pixels` pixels. InvalidArgument naming the field
// (a FieldError, its path from the Frame; `image.*` is the same path from a
// LocalizeRequest), and ResourceExhausted for an image over the limit.
absl::Status CheckImage(const v1::Image& image, uint32_t max_pixels);
absl::Status CheckFrame(const v1::Frame& frame, uint32_t max_pixels);

// A progressive JPEG with more scans than this is refused: each scan costs a pass over the
// whole image (5000 empty scans took 8.5 s), and encoders write about 10.
inline constexpr int kMaxJpegScans = 32;

// The image as the engine takes it: raw pixels are viewed in place (the message must
// outlive the view); PNG and JPEG are decoded into `decoded`. InvalidArgument (naming
// `image.data`) for bytes
// that do not decode (a JPEG of more than kMaxJpegScans scans among them),
// ResourceExhausted for an image that decodes to more than `max_pixels`.
// The pixels `image` decodes to, for one that CheckImage accepted.
uint64_t ImagePixels(const v1::Image& image);

absl::StatusOr<ImageView> DecodeImage(const v1::Image& image, uint32_t max_pixels, cv::Mat& decoded);

// The engine's frame for a checked wire frame; the image is decoded into `decoded`.
absl::StatusOr<Frame> ToEngineFrame(const v1::Frame& frame, uint32_t max_pixels, cv::Mat& decoded);

v1::PoseUpdate ToPoseUpdate(uint64_t seq, const FrameResult& result);

// A localisation status as the wire has it.
v1::Localisation ToProto(PlaceStatus status);
v1::LandmarkEvent ToLandmarkEvent(const LandmarkEvent& event);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_FRAMES_H_
