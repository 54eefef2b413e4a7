#include "server/forwarded_watch.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "server/reactor.h"

namespace ratslam::server {

std::shared_ptr<ForwardedWatch> ForwardedWatch::Start(const std::shared_ptr<grpc::Channel>& channel,
                                                      std::shared_ptr<grpc::ClientContext> context,
                                                      const std::string& map, const std::string& owner, Proven proven,
                                                      std::shared_ptr<MapWatcher> watcher,
                                                      std::shared_ptr<ForwardedCalls> calls) {
  std::shared_ptr<ForwardedWatch> watch(
      new ForwardedWatch(std::move(context), map, owner, std::move(proven), std::move(watcher), std::move(calls)));
  watch->self_ = watch;
  watch->calls_->Add(watch);
  watch->request_.set_map(map);
  watch->event_ = std::make_shared<v1::MapEvent>();
  watch->stub_ = v1::MapService::NewStub(channel);
  watch->stub_->async()->WatchMap(watch->context_.get(), &watch->request_, watch.get());
  v1::MapEvent* const first = watch->event_.get();
  HandOff(&watch->read_tag_);
  watch->StartRead(first);
  HandOff(&watch->done_tag_);
  watch->StartCall();
  return watch;
}

void ForwardedWatch::OnReadDone(bool ok) {
  TakeOver(&read_tag_);
  if (!ok) return;  // OnDone follows
  bool answered = false;
  {
    MutexLock lock(&mu_);
    answered = answered_ = answered_ || proven_(*context_);
  }
  if (!answered) {
    context_->TryCancel();  // a stranger at the writer's address: nothing it says is relayed
    return;
  }
  const size_t bytes = event_->ByteSizeLong();
  watcher_->Offer(std::move(event_), bytes);
  event_ = std::make_shared<v1::MapEvent>();
  // Read the member before handing off: the next OnReadDone may replace it at once.
  v1::MapEvent* const next = event_.get();
  HandOff(&read_tag_);
  StartRead(next);
}

void ForwardedWatch::OnDone(const grpc::Status& finished) {
  TakeOver(&read_tag_);
  TakeOver(&done_tag_);
  absl::Status ended(static_cast<absl::StatusCode>(finished.error_code()), finished.error_message());
  bool answered = false;
  {
    MutexLock lock(&mu_);
    answered = answered_;
  }
  if (!answered && !proven_(*context_)) {
    ended = absl::UnavailableError(absl::StrCat("the server at ", owner_,
                                                ", which the database names as the writer of map '", map_,
                                                "', did not prove itself one of this cluster (a different "
                                                "cluster_key_file, or not a ratslam-server); watch again"));
  } else if (absl::IsUnavailable(ended) || ended.ok()) {
    // The owner stopped, or let go of the map: the watch goes on wherever it is written now.
    ended = absl::UnavailableError(
        absl::StrCat("the server writing map '", map_, "' (", owner_,
                     ") ended the watch: ", ended.ok() ? "it let go of the map" : ended.message(), "; watch again"));
  }
  watcher_->End(ended);
  calls_->Remove(this);
  const std::shared_ptr<ForwardedWatch> self = std::move(self_);  // the last reference, perhaps
}

}  // namespace ratslam::server
