// Wire images as an attacker sends them: the size check reads a JPEG as the decoder does,
// and a decode costs what the limits say.
#include "server/frames.h"

#include <opencv2/imgcodecs.hpp>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam::server {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

std::string Jpeg(int width, int height, bool progressive) {
  cv::Mat image(height, width, CV_8UC1);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) image.at<uint8_t>(y, x) = static_cast<uint8_t>((x * 7 + y * 13) % 256);
  }
  std::vector<uint8_t> bytes;
  EXPECT_TRUE(cv::imencode(".jpg", image, bytes, {cv::IMWRITE_JPEG_PROGRESSIVE, progressive ? 1 : 0}));
  return std::string(bytes.begin(), bytes.end());
}

v1::Image Compressed(std::string data) {
  v1::Image image;
  image.set_encoding(v1::Image::ENCODING_PNG_OR_JPEG);
  image.set_data(std::move(data));
  return image;
}

// The offset of the frame header (SOF0 or SOF2) of an encoder's JPEG.
size_t FrameHeader(const std::string& jpeg) {
  for (size_t i = 2; i + 1 < jpeg.size(); ++i) {
    const auto m = static_cast<unsigned char>(jpeg[i + 1]);
    if (static_cast<unsigned char>(jpeg[i]) == 0xff && (m == 0xc0 || m == 0xc2)) return i;
  }
  ADD_FAILURE() << "no frame header";
  return 0;
}

TEST(FramesTest, JpegDimensionsAreTheDecodersAndHeadersWithoutALengthHideNothing) {
  const std::string plain = Jpeg(64, 48, false);
  EXPECT_EQ(CompressedImageSize(plain), std::make_pair(64u, 48u));
  EXPECT_TRUE(CheckImage(Compressed(plain), 64 * 48).ok());

  // The attack: FF D8 FF 01 (TEM, which carries no length) before a real frame header of
  // 32768x32768, and a fake 64x64 one where a walker reading a length after TEM lands.
  std::string real = plain;
  const size_t sof = FrameHeader(real);
  real[sof + 5] = static_cast<char>(0x80);  // height 0x8000
  real[sof + 6] = 0;
  real[sof + 7] = static_cast<char>(0x80);  // width 0x8000
  real[sof + 8] = 0;
  std::string crafted = "\xff\xd8\xff\x01" + real.substr(2);
  const size_t landing = 2 + 2 + ((static_cast<unsigned char>(real[2]) << 8) | static_cast<unsigned char>(real[3]));
  ASSERT_GT(landing, crafted.size());
  crafted.resize(landing, '\0');
  crafted += std::string("\xff\xc0\x00\x0b\x08\x00\x40\x00\x40\x01\x01\x11\x00", 13);
  EXPECT_EQ(CompressedImageSize(crafted), std::make_pair(32768u, 32768u));
  absl::Status s = CheckImage(Compressed(crafted), 16777216);
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kResourceExhausted)) << s;
  EXPECT_THAT(s.message(), HasSubstr("32768x32768"));
  // Decoding checks again, whatever was checked before.
  cv::Mat decoded;
  EXPECT_EQ(DecodeImage(Compressed(crafted), 16777216, decoded).status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_TRUE(decoded.empty());
}

TEST(FramesTest, AProgressiveJpegOfEndlessScansIsRefused) {
  const std::string progressive = Jpeg(64, 64, true);
  cv::Mat decoded;
  absl::StatusOr<ImageView> view = DecodeImage(Compressed(progressive), 1 << 20, decoded);
  ASSERT_THAT(view, IsOk());
  EXPECT_EQ(view->width, 64);
  // Its last scan again and again before the end of the image: each is decoded over the
  // whole image (5000 such scans of a 4096x4096 image took 8.5 s).
  const size_t last_scan = progressive.rfind("\xff\xda");
  const size_t end = progressive.rfind("\xff\xd9");
  ASSERT_LT(last_scan, end);
  std::string bomb = progressive.substr(0, end);
  for (int i = 0; i < 200; ++i) bomb += progressive.substr(last_scan, end - last_scan);
  bomb += "\xff\xd9";
  EXPECT_TRUE(CheckImage(Compressed(bomb), 1 << 20).ok());  // within every size limit
  absl::Status s = DecodeImage(Compressed(bomb), 1 << 20, decoded).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument)) << s;
  EXPECT_THAT(s.message(), HasSubstr("scans"));
}

TEST(FramesTest, ColourAndGreyJpegsDecodeAsOpenCvWould) {
  cv::Mat colour(30, 40, CV_8UC3);
  cv::randu(colour, 0, 255);
  std::vector<uint8_t> bytes;
  ASSERT_TRUE(cv::imencode(".jpg", colour, bytes));
  const std::string data(bytes.begin(), bytes.end());
  cv::Mat ours;
  absl::StatusOr<ImageView> view = DecodeImage(Compressed(data), 1 << 20, ours);
  ASSERT_THAT(view, IsOk());
  EXPECT_EQ(view->format, PixelFormat::kBgr8);
  const cv::Mat theirs = cv::imdecode(bytes, cv::IMREAD_ANYCOLOR);
  ASSERT_EQ(theirs.size(), ours.size());
  EXPECT_LE(cv::norm(theirs, ours, cv::NORM_INF), 2);  // the same library, perhaps other IDCT settings
  const std::string grey = Jpeg(20, 10, false);
  view = DecodeImage(Compressed(grey), 1 << 20, ours);
  ASSERT_TRUE(view.ok());
  EXPECT_EQ(view->format, PixelFormat::kGray8);
  EXPECT_FALSE(DecodeImage(Compressed("\xff\xd8\xff garbage"), 1 << 20, ours).ok());
}

}  // namespace
}  // namespace ratslam::server
