// Maps a short drive on a ratslam-server: the options from a config file, checked by the
// engine's own rules (ratslam::core), then the frames streamed with ratslam::client, the
// poses printed as they come back, and the map's statistics at the end.
//
//   stream_frames SERVER CONFIG MAP FRAMES
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

#include "client/map_client.h"
#include "core/options.h"

namespace {

int Fail(const std::string& what, const absl::Status& status) {
  std::fprintf(stderr, "stream_frames: %s: %s\n", what.c_str(), ratslam::client::StatusText(status).c_str());
  return 1;
}

// A grey 160x60 view of a corridor whose stripes drift with the distance driven.
ratslam::v1::Image View(double distance) {
  constexpr uint32_t kWidth = 160, kHeight = 60;
  std::string pixels(kWidth * kHeight, '\0');
  for (uint32_t y = 0; y < kHeight; ++y) {
    for (uint32_t x = 0; x < kWidth; ++x) {
      const double shade = 127.5 + 100 * std::sin(0.15 * x + 0.4 * distance) * std::cos(0.2 * y + 0.07 * distance);
      pixels[y * kWidth + x] = static_cast<char>(static_cast<uint8_t>(shade));
    }
  }
  ratslam::v1::Image image;
  image.set_encoding(ratslam::v1::Image::ENCODING_GRAY8);
  image.set_width(kWidth);
  image.set_height(kHeight);
  image.set_data(std::move(pixels));
  return image;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 5) {
    std::fprintf(stderr, "usage: stream_frames SERVER CONFIG MAP FRAMES\n");
    return 2;
  }
  const std::string server = argv[1], config = argv[2], map = argv[3];
  const int frames = std::atoi(argv[4]);

  std::ifstream file(config);
  std::stringstream text;
  text << file.rdbuf();
  absl::StatusOr<ratslam::v1::RatSlamOptions> options = ratslam::ParseOptionsText(text.str(), config);
  if (!options.ok()) return Fail("reading " + config, options.status());
  if (absl::Status valid = ratslam::ValidateOptions(*options); !valid.ok()) return Fail("options", valid);

  absl::StatusOr<std::unique_ptr<ratslam::client::MapClient>> client = ratslam::client::MapClient::Connect(server, {});
  if (!client.ok()) return Fail("connecting to " + server, client.status());
  if (absl::StatusOr<ratslam::v1::MapInfo> created = (*client)->CreateMap(map, *options); !created.ok()) {
    return Fail("creating map " + map, created.status());
  }
  ratslam::v1::OpenSession open;
  open.set_map(map);
  open.set_mode(ratslam::v1::OpenSession::MODE_MAPPING);
  open.set_client_name("consumer");
  absl::StatusOr<std::unique_ptr<ratslam::client::Session>> session = (*client)->OpenSession(open);
  if (!session.ok()) return Fail("opening a session", session.status());

  // Sends on one thread while the replies are read on this one, as the client allows.
  std::thread sender([&] {
    for (int i = 0; i < frames; ++i) {
      ratslam::v1::Frame frame;
      frame.set_seq(static_cast<uint64_t>(i + 1));
      frame.set_timestamp(0.2 * (i + 1));
      *frame.mutable_image() = View(0.4 * i);
      frame.mutable_odometry()->set_v_trans(2.0);
      frame.mutable_odometry()->set_v_rot(0.1);
      if (!(*session)->Send(frame)) break;
    }
    (*session)->CloseSend();
  });
  int answered = 0;
  ratslam::v1::PoseUpdate pose;
  while ((*session)->Receive(&pose)) {
    ++answered;
    std::printf("frame %llu: x %.2f y %.2f theta %.3f\n", static_cast<unsigned long long>(pose.seq()), pose.pose().x(),
                pose.pose().y(), pose.pose().theta());
  }
  sender.join();
  if (absl::Status finished = (*session)->Finish(); !finished.ok()) return Fail("the session", finished);

  absl::StatusOr<ratslam::v1::MapStats> stats = (*client)->GetMapStats(map);
  if (!stats.ok()) return Fail("map statistics", stats.status());
  std::printf("answered %d of %d frames; map '%s': %llu landmarks, %llu experiences, %llu links\n", answered, frames,
              map.c_str(), static_cast<unsigned long long>(stats->landmarks()),
              static_cast<unsigned long long>(stats->experiences()), static_cast<unsigned long long>(stats->links()));
  return answered == frames ? 0 : 1;
}
