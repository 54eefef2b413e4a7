// The HTTP side in a build without it (RATSLAM_WITH_HTTP=OFF): a server told to serve
// http_listen does not start, and says how to get it.
#include "server/http_gateway.h"

namespace ratslam::server {

class HttpGateway::Impl {};

absl::StatusOr<std::unique_ptr<HttpGateway>> HttpGateway::Start(
    const v1::ServerConfig& /*config*/, std::function<std::shared_ptr<grpc::Channel>()> /*channel*/) {
  return absl::UnimplementedError(
      "http_listen is set, but this build has no HTTP side (the viewer and the JSON API): configure with "
      "-DRATSLAM_WITH_HTTP=ON, with libboost-dev installed (scripts/debian-packages.txt)");
}

HttpGateway::~HttpGateway() = default;

const std::string& HttpGateway::url() const {
  static const std::string* const kNone = new std::string;
  return *kNone;
}
size_t HttpGateway::connections() const { return 0; }
void HttpGateway::Stop() {}

}  // namespace ratslam::server
