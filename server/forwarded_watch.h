// A WatchMap call on a map that another server writes (a shared PostgreSQL store,
// docs/scale-out.md): the events come from that server's WatchMap, relayed to the call's
// watcher as a local map's worker would offer them, so that a viewer may watch through
// any server. A gRPC callback reactor: a watch costs no thread.
#ifndef RATSLAM_SERVER_FORWARDED_WATCH_H_
#define RATSLAM_SERVER_FORWARDED_WATCH_H_

#include <functional>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>
#include "absl/base/thread_annotations.h"
#include "common/mutex.h"
#include "ratslam/v1/slam.grpc.pb.h"
#include "server/forwarder.h"
#include "server/watch_hub.h"

namespace ratslam::server {

class ForwardedWatch final : public grpc::ClientReadReactor<v1::MapEvent>, public ForwardedCalls::Call {
 public:
  // Whether the call's answer came from the server it was signed for (its proof in the
  // call's metadata; Forwarder::AnsweredBy).
  using Proven = std::function<bool(const grpc::ClientContext&)>;

  // Watches `map` on `owner` through `channel`, with `context` (signed for `owner`): every
  // event goes to `watcher` once `proven` holds for the call, and the end of the owner's
  // call (or a failure to reach it, or an answer not proven: UNAVAILABLE) ends it. The
  // watcher may be ended before this returns; hold no lock that its End takes. The watch
  // is one of `calls` until it ends.
  static std::shared_ptr<ForwardedWatch> Start(const std::shared_ptr<grpc::Channel>& channel,
                                               std::shared_ptr<grpc::ClientContext> context, const std::string& map,
                                               const std::string& owner, Proven proven,
                                               std::shared_ptr<MapWatcher> watcher,
                                               std::shared_ptr<ForwardedCalls> calls);

  // Ends the owner's call (any thread, any number of times, holding no lock the
  // watcher's End takes: gRPC may end the watcher on this thread); the watcher is ended
  // then.
  void Cancel() override { context_->TryCancel(); }

  void OnReadDone(bool ok) override;
  void OnDone(const grpc::Status& status) override;

 private:
  ForwardedWatch(std::shared_ptr<grpc::ClientContext> context, std::string map, std::string owner, Proven proven,
                 std::shared_ptr<MapWatcher> watcher, std::shared_ptr<ForwardedCalls> calls)
      : context_(std::move(context)),
        map_(std::move(map)),
        owner_(std::move(owner)),
        proven_(std::move(proven)),
        watcher_(std::move(watcher)),
        calls_(std::move(calls)) {}

  const std::shared_ptr<grpc::ClientContext> context_;
  const std::string map_, owner_;
  const Proven proven_;
  const std::shared_ptr<MapWatcher> watcher_;
  const std::shared_ptr<ForwardedCalls> calls_;
  std::unique_ptr<v1::MapService::Stub> stub_;
  v1::WatchMapRequest request_;
  std::shared_ptr<v1::MapEvent> event_;  // gRPC's from StartRead until OnReadDone
  // Reactions of one call never overlap, and OnDone comes after all of them; the lock
  // says so to ThreadSanitizer, which cannot see gRPC's ordering.
  Mutex mu_;
  bool answered_ ABSL_GUARDED_BY(mu_) = false;  // by the server the call was signed for
  std::shared_ptr<ForwardedWatch> self_;        // the reactor lives until OnDone
  // gRPC orders the reactions after the calls that caused them, unseen by ThreadSanitizer
  // (server/reactor.h): a read's, and the whole call's for OnDone.
  char read_tag_ = 0, done_tag_ = 0;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_FORWARDED_WATCH_H_
