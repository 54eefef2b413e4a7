// Decoding a wire image: what the worst JPEG the limits let in costs a map worker.
//
//   build/bench/ratslam-bench --benchmark_filter=DecodeJpeg
//
// BM_DecodeJpeg/S/P decodes an SxS grey JPEG, baseline (P = 0) or progressive with its last
// scan repeated up to the server's cap of kMaxJpegScans scans (P = 1): every scan is a pass
// over the whole image, so this is the most one frame within max_image_pixels can cost.
#include <opencv2/imgcodecs.hpp>

#include <string>
#include <vector>

#include "benchmark/benchmark.h"
#include "server/frames.h"

namespace ratslam {
namespace {

std::string WorstJpeg(int size, bool progressive) {
  // A textured scene, as a camera sees one (noise would not fit a message).
  cv::Mat image(size, size, CV_8UC1);
  for (int y = 0; y < size; ++y) {
    for (int x = 0; x < size; ++x)
      image.at<uint8_t>(y, x) = static_cast<uint8_t>(((x / 16) * 37 + (y / 16) * 91) % 256);
  }
  std::vector<uint8_t> bytes;
  cv::imencode(".jpg", image, bytes, {cv::IMWRITE_JPEG_PROGRESSIVE, progressive ? 1 : 0});
  std::string jpeg(bytes.begin(), bytes.end());
  if (!progressive) return jpeg;
  int scans = 0;
  for (size_t at = jpeg.find("\xff\xda"); at != std::string::npos; at = jpeg.find("\xff\xda", at + 2)) ++scans;
  const size_t last = jpeg.rfind("\xff\xda"), end = jpeg.rfind("\xff\xd9");
  std::string out = jpeg.substr(0, end);
  for (int i = scans; i < server::kMaxJpegScans; ++i) out += jpeg.substr(last, end - last);
  return out + "\xff\xd9";
}

void BM_DecodeJpeg(benchmark::State& state) {
  v1::Image image;
  image.set_encoding(v1::Image::ENCODING_PNG_OR_JPEG);
  image.set_data(WorstJpeg(static_cast<int>(state.range(0)), state.range(1) != 0));
  cv::Mat decoded;
  for (auto _ : state) {
    absl::StatusOr<ImageView> view = server::DecodeImage(image, 1u << 24, decoded);
    if (!view.ok()) state.SkipWithError(std::string(view.status().message()).c_str());
    benchmark::DoNotOptimize(decoded.data);
  }
  state.counters["MiB"] = static_cast<double>(image.data().size()) / (1 << 20);
}
BENCHMARK(BM_DecodeJpeg)->Args({640, 0})->Args({4096, 0})->Args({4096, 1})->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace ratslam
