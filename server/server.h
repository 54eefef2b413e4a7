// The map server: the store, the services, gRPC's health service and server reflection,
// on one listening address.
#ifndef RATSLAM_SERVER_SERVER_H_
#define RATSLAM_SERVER_SERVER_H_

#include <atomic>
#include <memory>
#include <string>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "common/mutex.h"
#include "server/config.h"
#include "server/http_gateway.h"
#include "server/service.h"

namespace ratslam::server {

class Server {
 public:
  // Validates `config`, opens (or creates) the database, ends sessions a previous process
  // left open, and starts listening. FailedPrecondition / InvalidArgument with the reason
  // when it cannot (a bad config, a database that is not ours, an address in use).
  static absl::StatusOr<std::unique_ptr<Server>> Start(const ServerConfig& config);
  ~Server();  // Shutdown()

  // The address it listens on, with the port it got (for a configured port 0).
  const std::string& address() const { return address_; }
  int port() const { return port_.load(); }
  // The viewer's URL (http_listen), or empty when it is not served.
  const std::string& viewer_url() const { return viewer_url_; }

  // Stops taking sessions, lets open streams answer their queued frames and close their
  // sessions cleanly (up to limits.drain_timeout_s), stops gRPC and the map workers (each
  // checkpoints). Safe to call twice.
  void Shutdown();

  // How many times the listener was started again after gRPC's stopped (see Watch).
  int listener_restarts() const;

 private:
  Server() = default;

  // Builds and starts the gRPC server on `address` (port 0: any), as the config says.
  absl::Status Listen(const std::string& address);
  // gRPC 1.51's listener stops for good when accept() fails for want of descriptors. Once
  // it has, and descriptors are free again, the gRPC server is rebuilt on the same port
  // (the calls open on it end; sessions can resume). Runs on watchdog_.
  void Watch();

  // A channel to this server's own services, in process (the viewer's gateway calls them):
  // one per gRPC server, made on first use, so that a request costs no channel set-up.
  std::shared_ptr<grpc::Channel> InProcessChannel();

  std::unique_ptr<ServiceContext> context_;
  std::unique_ptr<SlamServiceImpl> slam_;
  std::unique_ptr<MapServiceImpl> maps_;
  std::shared_ptr<grpc::ServerCredentials> credentials_;
  mutable Mutex mu_;
  std::unique_ptr<grpc::Server> server_ ABSL_GUARDED_BY(mu_);
  std::shared_ptr<grpc::Channel> in_process_ ABSL_GUARDED_BY(mu_);  // to server_; reset with it
  int restarts_ ABSL_GUARDED_BY(mu_) = 0;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  CondVar wake_;
  std::thread watchdog_;
  std::string address_;
  std::atomic<int> port_{0};  // rewritten (the same) when the listener restarts
  std::unique_ptr<HttpGateway> http_;
  std::string viewer_url_;
  bool shut_down_ = false;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_SERVER_H_
