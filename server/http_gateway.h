// The web viewer and its JSON API over HTTP/1.1 (Boost.Beast on Asio): a gateway to the
// server's own gRPC services, called in process, so that the JSON carries exactly what
// the gRPC calls answer and every call is checked as gRPC checks it (tokens, limits, bad
// input).
//
//   GET /                                  the viewer (HTML, CSS and JS compiled in)
//   GET /api/maps                          ListMaps
//   GET /api/maps/MAP/stats                GetMapStats
//   GET /api/maps/MAP/graph?page_token=&page_size=   GetMapGraph, one page
//   GET /api/maps/MAP/landmarks/ID         GetLandmark (JSON, the PNG in base64)
//   GET /api/maps/MAP/landmarks/ID.png     its template as a PNG
//   GET /api/maps/MAP/watch                WatchMap as server-sent events, one per MapEvent
//   GET /metrics                           GetMetrics: Prometheus's text format (any token)
//
// JSON is protobuf's JSON form of the reply. Errors are {"code": "NOT_FOUND", "message":
// "..."} with the HTTP status that fits the gRPC code. /api requests carry the gRPC token
// as "Authorization: Bearer TOKEN", and so does /metrics (Prometheus's `authorization` with
// `credentials_file`, docs/operations.md).
//
// The listener is open to anyone who can reach it, before any token is checked, so what a
// connection may cost is bounded here (limits.max_http_*, limits.http_*): connections at
// once, overall and per client host (those over are answered 503 and closed at once); a
// whole request (TLS handshake, request line and headers, at most kMaxHeaderBytes) within
// limits.http_request_timeout_s, whether it trickles in or not, and no body at all; a
// reply within limits.http_write_timeout_s. Connections wait on one event loop, not on a
// thread each: only the gRPC calls in progress hold a thread, so slow clients hold no
// worker.
#ifndef RATSLAM_SERVER_HTTP_GATEWAY_H_
#define RATSLAM_SERVER_HTTP_GATEWAY_H_

#include <cstddef>
#include <functional>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "absl/status/statusor.h"
#include "ratslam/v1/server.pb.h"

namespace ratslam::server {

// The request metadata that names the HTTP client's host on a call the gateway makes in
// process (the services trust it only on a call that IsInProcessCall, server/auth.h).
inline constexpr char kHttpPeerMetadata[] = "x-ratslam-http-peer";

class HttpGateway {
 public:
  // Request line and headers together, bytes.
  static constexpr size_t kMaxHeaderBytes = 32 << 10;

  // Listens on config.http_listen (HTTPS with config.tls), bounded by config.limits, and
  // calls the services through the channels `channel` makes (null while the gRPC server
  // is down). InvalidArgument for a bad address, FailedPrecondition when it cannot
  // listen (the port taken, by another server or anyone) or load the certificate.
  static absl::StatusOr<std::unique_ptr<HttpGateway>> Start(const v1::ServerConfig& config,
                                                            std::function<std::shared_ptr<grpc::Channel>()> channel);
  ~HttpGateway();  // Stop()

  // "http://127.0.0.1:8080/" (https with TLS), with the port it got.
  const std::string& url() const;
  // Connections open now (for tests and the log).
  size_t connections() const;
  // Stops listening, closes every connection and waits for the calls in flight. Safe to
  // call twice.
  void Stop();

  class Impl;

 private:
  explicit HttpGateway(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<Impl> impl_;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_HTTP_GATEWAY_H_
