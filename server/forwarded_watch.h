// A WatchMap call on a map that another server writes (a shared PostgreSQL store,
// docs/scale-out.md): the events come from that server's WatchMap, relayed to the call's
// watcher as a local map's worker would offer them, so that a viewer may watch through
// any server.
#ifndef RATSLAM_SERVER_FORWARDED_WATCH_H_
#define RATSLAM_SERVER_FORWARDED_WATCH_H_

#include <functional>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>
#include "server/watch_hub.h"

namespace ratslam::server {

class ForwardedWatch {
 public:
  // Whether the call's answer came from the server it was signed for (its proof in the
  // call's metadata; ServiceContext::AnsweredBy).
  using Proven = std::function<bool(const grpc::ClientContext&)>;

  // Watches `map` on `owner` through `channel`, with `context` (signed for `owner`), on a
  // thread of its own: every event goes to `watcher` once `proven` holds for the call,
  // and the end of the owner's call (or a failure to reach it, or an answer not proven:
  // UNAVAILABLE) ends it.
  static std::shared_ptr<ForwardedWatch> Start(std::shared_ptr<grpc::Channel> channel,
                                               std::shared_ptr<grpc::ClientContext> context, const std::string& map,
                                               const std::string& owner, Proven proven,
                                               std::shared_ptr<MapWatcher> watcher);

  // Ends the owner's call (any thread, any number of times); the watcher is ended then.
  void Cancel();

 private:
  ForwardedWatch(std::shared_ptr<grpc::ClientContext> context, std::string owner)
      : context_(std::move(context)), owner_(std::move(owner)) {}
  void Run(std::shared_ptr<grpc::Channel> channel, const std::string& map, const Proven& proven,
           std::shared_ptr<MapWatcher> watcher);

  const std::shared_ptr<grpc::ClientContext> context_;
  const std::string owner_;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_FORWARDED_WATCH_H_
