#include "server/handlers/watch.h"

#include <memory>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "server/forwarded_watch.h"
#include "server/handlers/maps.h"
#include "server/reactor.h"
#include "server/status.h"
#include "spdlog/spdlog.h"

namespace ratslam::server {
namespace {

class WatchReactor;

// What the map's worker, the server's housekeeping and the reactor share: the changes not
// sent yet, coalesced into one event, and whose turn it is to act on the call. Only the
// thread that set writing_ starts a write, and only the one that set finishing_ finishes,
// after the write in flight is done; neither calls gRPC under mu_, since gRPC may run the
// reaction inline.
class WatchLink final : public MapWatcher, public OpenStream, public std::enable_shared_from_this<WatchLink> {
 public:
  WatchLink(const ServiceContext& context, WatchReactor* reactor, grpc::CallbackServerContext* call)
      : context_(context),
        reactor_(reactor),
        call_(call),
        max_event_bytes_(context.config.limits().max_watch_event_bytes()) {}

  void Offer(std::shared_ptr<const v1::MapEvent> event, size_t bytes) override {
    Action action;
    {
      MutexLock lock(&mu_);
      if (finishing_) return;
      version_ = event->map_version();
      if (event->has_stats()) stats_ = event->stats();
      if (event->resync()) resync_ = true;
      if (!resync_) {
        if (pending_bytes_ == 0) {
          // Kept as it is: a watcher that keeps up sends the shared event itself.
          pending_shared_ = std::move(event);
        } else {
          // Behind: the changes coalesce into an event of its own.
          if (pending_shared_ != nullptr) {
            pending_ = *pending_shared_;
            pending_shared_.reset();
          }
          pending_.MergeFrom(*event);
        }
        pending_bytes_ += bytes;
        // Fallen behind by this much: dropping the changes and asking for a fetch of the
        // graph costs the watcher less than the server holding them.
        if (pending_bytes_ > max_event_bytes_) {
          resync_ = true;
          ClearPendingLocked();
        }
      }
      action = NextLocked();
    }
    Do(action);
  }
  void End(const absl::Status& status) override {
    Action action;
    {
      MutexLock lock(&mu_);
      if (!finish_asked_) {
        finish_asked_ = true;
        final_status_ = context_.Reply(status);
      }
      action = NextLocked();
    }
    CancelRelay();
    Do(action);
  }
  // For a map another server writes: the events come from `relay`, which ends with the
  // watch (at once, when the watch has ended already).
  void Relay(std::shared_ptr<ForwardedWatch> relay) {
    {
      MutexLock lock(&mu_);
      if (!finish_asked_) {
        relay_ = std::move(relay);
        return;
      }
    }
    relay->Cancel();
  }
  // Lets go of the relay as well: it holds this link (its watcher) until its own call is
  // done, and a link still holding it would keep both alive for good.
  void CancelRelay() {
    std::shared_ptr<ForwardedWatch> relay;
    {
      MutexLock lock(&mu_);
      relay = std::move(relay_);
    }
    if (relay != nullptr) relay->Cancel();
  }
  void Drain() override { End(absl::UnavailableError("the server is shutting down")); }
  // A watch is meant to last, idle or not: it holds at most one bounded event, not a
  // session. But a write its client has not taken since `deadline` (a client alive to
  // keepalive that never reads) would hold the watch and its place for good: the call is
  // cancelled. The pin keeps the call from finishing, and going, while it is cancelled.
  void EndIfIdleSince(std::chrono::steady_clock::time_point deadline, uint32_t timeout_s) override {
    {
      MutexLock lock(&mu_);
      if (!writing_ || finishing_ || pinned_ || write_started_ > deadline) return;
      pinned_ = true;
      if (!finish_asked_) {
        finish_asked_ = true;
        final_status_ = grpc::Status(
            grpc::StatusCode::DEADLINE_EXCEEDED,
            absl::StrCat("the watcher took no event for ", timeout_s, " s (limits.session_idle_timeout_s)"));
      }
    }
    call_->TryCancel();  // the write in flight fails (WriteDone), then the call finishes
    Action action;
    {
      MutexLock lock(&mu_);
      pinned_ = false;
      action = NextLocked();
    }
    Do(action);
  }

  // The first event: a resync with the map's statistics.
  void Start(const v1::MapStats& stats, uint64_t version) {
    auto first = std::make_shared<v1::MapEvent>();
    first->set_resync(true);
    first->set_map_version(version);
    *first->mutable_stats() = stats;
    const size_t bytes = first->ByteSizeLong();
    Offer(std::move(first), bytes);
  }
  void WriteDone(bool ok) {
    Action action;
    {
      MutexLock lock(&mu_);
      writing_ = false;
      if (!ok && !finish_asked_) {
        finish_asked_ = true;
        final_status_ = grpc::Status(grpc::StatusCode::CANCELLED, "the client went away");
      }
      action = NextLocked();
    }
    Do(action);
  }
  bool finishing() {
    MutexLock lock(&mu_);
    return finishing_;
  }

 private:
  struct Action {
    enum { kNone, kWrite, kFinish } what = kNone;
    grpc::Status status;
  };

  Action NextLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (writing_ || finishing_ || pinned_) return {};
    if (finish_asked_) {
      finishing_ = true;
      return {Action::kFinish, final_status_};
    }
    sending_shared_.reset();  // the write that held it is done
    if (resync_) {
      resync_ = false;
      ClearPendingLocked();
      sending_.Clear();
      sending_.set_resync(true);
      sending_.set_map_version(version_);
      *sending_.mutable_stats() = stats_;
      to_send_ = &sending_;
    } else if (pending_shared_ != nullptr) {
      sending_shared_ = std::move(pending_shared_);
      pending_bytes_ = 0;
      to_send_ = sending_shared_.get();
    } else if (pending_bytes_ > 0) {
      sending_.Clear();
      sending_.Swap(&pending_);
      // A merge keeps a field's last non-zero value (proto3): the latest statistics go
      // whole, or a count that fell to 0 would not.
      *sending_.mutable_stats() = stats_;
      pending_bytes_ = 0;
      to_send_ = &sending_;
    } else {
      return {};
    }
    writing_ = true;
    write_started_ = std::chrono::steady_clock::now();
    return {Action::kWrite, {}};
  }

  void Do(const Action& action);

  void ClearPendingLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    pending_.Clear();
    pending_shared_.reset();
    pending_bytes_ = 0;
  }

  const ServiceContext& context_;
  WatchReactor* const reactor_;              // alive until finishing_ is acted on
  grpc::CallbackServerContext* const call_;  // the same
  const uint32_t max_event_bytes_;
  Mutex mu_;
  // What is not sent yet: one shared event as the worker published it, or (behind by
  // more than one) the changes merged into pending_.
  std::shared_ptr<const v1::MapEvent> pending_shared_ ABSL_GUARDED_BY(mu_);
  v1::MapEvent pending_ ABSL_GUARDED_BY(mu_);
  size_t pending_bytes_ ABSL_GUARDED_BY(mu_) = 0;
  bool resync_ ABSL_GUARDED_BY(mu_) = false;
  uint64_t version_ ABSL_GUARDED_BY(mu_) = 0;
  v1::MapStats stats_ ABSL_GUARDED_BY(mu_);
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  std::chrono::steady_clock::time_point write_started_ ABSL_GUARDED_BY(mu_);
  bool pinned_ ABSL_GUARDED_BY(mu_) = false;  // EndIfIdleSince is cancelling the call
  bool finish_asked_ ABSL_GUARDED_BY(mu_) = false;
  bool finishing_ ABSL_GUARDED_BY(mu_) = false;
  grpc::Status final_status_ ABSL_GUARDED_BY(mu_);
  std::shared_ptr<ForwardedWatch> relay_ ABSL_GUARDED_BY(mu_);
  // The event being written, to_send_: sending_ or the shared event sending_shared_
  // holds. Only the writing thread and gRPC touch them while writing_.
  v1::MapEvent sending_;
  std::shared_ptr<const v1::MapEvent> sending_shared_;
  const v1::MapEvent* to_send_ = nullptr;
};

class WatchReactor final : public HandingOff<grpc::ServerWriteReactor<v1::MapEvent>> {
 public:
  WatchReactor(ServiceContext& context, grpc::CallbackServerContext* call, const v1::WatchMapRequest& request)
      : context_(context), map_(request.map()) {
    std::optional<PeerCall> peer;
    if (grpc::Status auth = context_.Authorize(call, Access::kRead, nullptr, &peer); !auth.ok()) {
      Finish(auth);
      return;
    }
    const std::string host = ClientHost(*call, peer);
    absl::StatusOr<WatcherPlace> place = context_.limits.AcquireWatcher(host, IsInProcessCall(*call));
    if (!place.ok()) {
      Finish(context_.Reply(place.status()));
      return;
    }
    place_ = *std::move(place);
    if (context_.draining) {
      Finish(grpc::Status(grpc::StatusCode::UNAVAILABLE, "the server is shutting down"));
      return;
    }
    link_ = std::make_shared<WatchLink>(context_, this, call);
    // A watch forwarded to this server is served here, never forwarded again.
    const bool may_forward = !peer.has_value();
    if (peer) StartSendInitialMetadata();  // the forwarding server waits for this server's proof
    context_.control.Post(
        [&context = context_, map = map_, link = link_, may_forward, host, deadline = call->deadline()] {
          v1::MapStats stats;
          if (absl::Status s = FillMapStats(context, map, &stats); !s.ok()) {
            link->End(s);
            return;
          }
          if (const std::string owner = may_forward ? context.WriterElsewhere(map) : ""; !owner.empty()) {
            if (absl::Status s = context.forwarder.CanForward(map, owner); !s.ok()) {
              link->End(s);
              return;
            }
            spdlog::info("map '{}': a watch is forwarded to {}, which writes the map", ForLog(map), owner);
            context.streams.Add(link);  // a drain ends it
            Forwarder::ForwardedCall forwarded =
                context.forwarder.ContextFor(owner, Access::kRead, host, deadline, /*streaming=*/true);
            context.metrics.forwarded_calls.With({"watch"}).Increment();
            std::shared_ptr<grpc::ClientContext> client = forwarded.context;
            link->Relay(ForwardedWatch::Start(context.forwarder.ChannelTo(owner), client, map, owner,
                                              context.forwarder.AnsweredBy(owner, forwarded.nonce), link,
                                              context.forwarder.calls()));
            if (context.draining) link->Drain();
            if (link->finishing()) context.streams.Remove(link);
            return;
          }
          std::shared_ptr<MapWatchers> watchers = context.watch_hub.For(map);
          // The resync first: whatever the worker publishes once the link is added comes
          // after it, so the first event is always the resync.
          link->Start(stats, watchers->version());
          watchers->Add(link);
          context.streams.Add(link);
          // Ended meanwhile (cancelled, done, or the server began to drain): OnDone may have
          // run before the adds.
          if (context.draining) link->Drain();
          if (link->finishing()) {
            watchers->Remove(link.get());
            context.streams.Remove(link);
          }
        });
  }

  // Every end of the call gives its place back first (see Slot::Release).
  void Finish(grpc::Status status) {
    place_.Release();
    HandingOff::Finish(std::move(status));
  }
  void OnWriteDone(bool ok) override {
    WriteTookOver();
    link_->WriteDone(ok);
  }
  void OnCancel() override {
    if (link_ != nullptr) link_->End(absl::CancelledError("the client went away"));
  }
  void OnDone() override {
    DoneTookOver();
    place_.Release();
    if (link_ != nullptr) {
      link_->CancelRelay();
      if (std::shared_ptr<MapWatchers> watchers = context_.watch_hub.Find(map_)) watchers->Remove(link_.get());
      // The last thing this call does with the context: shutdown waits for it (Server::Shutdown).
      context_.streams.Remove(link_);
    }
    delete this;
  }

 private:
  ServiceContext& context_;
  const std::string map_;
  WatcherPlace place_;
  std::shared_ptr<WatchLink> link_;
};

void WatchLink::Do(const Action& action) {
  switch (action.what) {
    case Action::kNone:
      return;
    case Action::kWrite:
      reactor_->StartWrite(to_send_);
      return;
    case Action::kFinish:
      reactor_->Finish(action.status);
      return;
  }
}

}  // namespace

grpc::ServerWriteReactor<v1::MapEvent>* NewWatchReactor(ServiceContext& context, grpc::CallbackServerContext* call,
                                                        const v1::WatchMapRequest& request) {
  return new WatchReactor(context, call, request);
}

}  // namespace ratslam::server
