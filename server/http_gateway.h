// The web viewer and its JSON API over HTTP (cpp-httplib): a gateway to the server's own
// gRPC services, called in process, so that the JSON carries exactly what the gRPC calls
// answer and every call is checked as gRPC checks it (tokens, limits, bad input).
//
//   GET /                                  the viewer (HTML, CSS and JS compiled in)
//   GET /api/maps                          ListMaps
//   GET /api/maps/MAP/stats                GetMapStats
//   GET /api/maps/MAP/graph?page_token=&page_size=   GetMapGraph, one page
//   GET /api/maps/MAP/landmarks/ID         GetLandmark (JSON, the PNG in base64)
//   GET /api/maps/MAP/landmarks/ID.png     its template as a PNG
//   GET /api/maps/MAP/watch                WatchMap as server-sent events, one per MapEvent
//
// JSON is protobuf's JSON form of the reply. Errors are {"code": "NOT_FOUND", "message":
// "..."} with the HTTP status that fits the gRPC code. /api requests carry the gRPC token
// as "Authorization: Bearer TOKEN".
#ifndef RATSLAM_SERVER_HTTP_GATEWAY_H_
#define RATSLAM_SERVER_HTTP_GATEWAY_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "absl/status/statusor.h"

namespace httplib {
class Server;
}

namespace ratslam::server {

class HttpGateway {
 public:
  struct Options {
    std::string listen;  // HOST:PORT, port 0 for any
    // HTTPS with this certificate chain and key (PEM files) when both are set.
    std::string tls_cert_file, tls_key_file;
    // Event streams at once (each holds a thread and a watch).
    uint32_t max_watchers = 64;
  };

  // Listens on options.listen, calling the services through the channels `channel` makes
  // (null while the gRPC server is down). InvalidArgument for a bad address,
  // FailedPrecondition when it cannot listen.
  static absl::StatusOr<std::unique_ptr<HttpGateway>> Start(const Options& options,
                                                            std::function<std::shared_ptr<grpc::Channel>()> channel);
  ~HttpGateway();  // Stop()

  // "http://127.0.0.1:8080/" (https with TLS), with the port it got.
  const std::string& url() const { return url_; }
  // Stops listening and waits for the requests in flight (event streams end when their
  // watches do: stop the watches first).
  void Stop();

 private:
  HttpGateway() = default;

  std::unique_ptr<httplib::Server> http_;
  std::thread thread_;
  std::string url_;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_HTTP_GATEWAY_H_
