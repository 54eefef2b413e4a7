#include "server/forwarded_watch.h"

#include <thread>
#include <utility>

#include "absl/strings/str_cat.h"
#include "ratslam/v1/slam.grpc.pb.h"

namespace ratslam::server {

std::shared_ptr<ForwardedWatch> ForwardedWatch::Start(std::shared_ptr<grpc::Channel> channel,
                                                      std::shared_ptr<grpc::ClientContext> context,
                                                      const std::string& map, const std::string& owner,
                                                      Proven proven, std::shared_ptr<MapWatcher> watcher) {
  std::shared_ptr<ForwardedWatch> watch(new ForwardedWatch(std::move(context), owner));
  // The thread holds the watch until the owner's call has ended and been reported.
  std::thread([watch, channel = std::move(channel), map, proven = std::move(proven),
               watcher = std::move(watcher)]() mutable { watch->Run(std::move(channel), map, proven, std::move(watcher)); })
      .detach();
  return watch;
}

void ForwardedWatch::Cancel() {
  // Before the call exists too: a context cancelled first cancels its call as it starts.
  context_->TryCancel();
}

void ForwardedWatch::Run(std::shared_ptr<grpc::Channel> channel, const std::string& map, const Proven& proven,
                         std::shared_ptr<MapWatcher> watcher) {
  v1::WatchMapRequest request;
  request.set_map(map);
  std::unique_ptr<v1::MapService::Stub> stub = v1::MapService::NewStub(channel);
  std::unique_ptr<grpc::ClientReader<v1::MapEvent>> reader = stub->WatchMap(context_.get(), request);
  bool answered = false;  // by the server the call was signed for
  for (;;) {
    auto event = std::make_shared<v1::MapEvent>();
    if (!reader->Read(event.get())) break;
    if (!answered && !(answered = proven(*context_))) {
      context_->TryCancel();  // a stranger at the writer's address: nothing it says is relayed
      break;
    }
    const size_t bytes = event->ByteSizeLong();
    watcher->Offer(std::move(event), bytes);
  }
  const grpc::Status finished = reader->Finish();
  absl::Status ended(static_cast<absl::StatusCode>(finished.error_code()), finished.error_message());
  if (!answered && !proven(*context_)) {
    ended = absl::UnavailableError(absl::StrCat("the server at ", owner_,
                                                ", which the database names as the writer of map '", map,
                                                "', did not prove itself one of this cluster (a different cluster_key_file, or not a "
                                                "ratslam-server); "
                                                "watch again"));
  } else if (absl::IsUnavailable(ended) || ended.ok()) {
    // The owner stopped, or let go of the map: the watch goes on wherever it is written now.
    ended = absl::UnavailableError(absl::StrCat("the server writing map '", map, "' (", owner_,
                                                ") ended the watch: ", ended.ok() ? "it let go of the map" : ended.message(),
                                                "; watch again"));
  }
  watcher->End(ended);
}

}  // namespace ratslam::server
