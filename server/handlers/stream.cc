#include "server/handlers/stream.h"

#include <chrono>
#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <utility>

#include "absl/base/thread_annotations.h"
#include "absl/strings/str_cat.h"
#include "common/check.h"
#include "common/field_error.h"
#include "common/mutex.h"
#include "server/forwarded_session.h"
#include "server/frames.h"
#include "server/reactor.h"
#include "server/status.h"
#include "spdlog/spdlog.h"

namespace ratslam::server {
namespace {

class StreamReactor;

// The stream as its map worker and the server's housekeeping see it: outlives the
// reactor, and forwards to it only while the reactor may still act.
class StreamLink final : public SessionSink, public OpenStream {
 public:
  explicit StreamLink(StreamReactor* reactor) : reactor_(reactor) {}
  void OnResponse(v1::StreamResponse response) override;
  void OnEnded(const absl::Status& status) override;
  void Drain() override;
  void EndIfIdleSince(std::chrono::steady_clock::time_point deadline, uint32_t timeout_s) override;
  // The reactor is done (its OnDone): nothing is forwarded from now on.
  void Detach() {
    MutexLock lock(&mu_);
    reactor_ = nullptr;
  }

 private:
  // The reactor with a pin taken (StreamReactor::TryPin), or null once it has finished.
  StreamReactor* Pin();

  Mutex mu_;
  StreamReactor* reactor_ ABSL_GUARDED_BY(mu_);
};

// One stream. Its state is under its own lock, which it never holds while it calls gRPC
// (StartRead, StartWrite, Finish, TryCancel): gRPC may run a reaction inline, on the
// calling thread, before such a call returns. What is due is decided under the lock (Ops)
// and done after it. The reactor is deleted in OnDone, which follows Finish; a pin keeps
// Finish back while a thread may still act on the reactor outside its lock: one doing what
// it decided, a map worker or the control thread forwarding through the link, and the
// open running on the control thread.
class StreamReactor final : public HandingOff<grpc::ServerBidiReactor<v1::StreamRequest, v1::StreamResponse>> {
 public:
  StreamReactor(ServiceContext& context, grpc::CallbackServerContext* call)
      : context_(context),
        call_(call),
        link_(std::make_shared<StreamLink>(this)),
        depth_(context.config.limits().queue_depth()) {
    std::optional<PeerCall> peer;
    const grpc::Status auth = context_.Authorize(call, Access::kRead, &access_, &peer);
    host_ = ClientHost(*call, peer);
    forwarded_ = peer.has_value();
    if (auth.ok()) context_.streams.Add(link_);
    // The server that forwarded the stream waits for this server's proof (in the initial
    // metadata) before it sends the open.
    if (auth.ok() && forwarded_) StartSendInitialMetadata();
    Ops ops;
    {
      MutexLock lock(&mu_);
      if (!auth.ok()) EndLocked(auth);
      ops = NextOpsLocked();
    }
    Perform(std::move(ops));
  }

  void OnReadDone(bool ok) override {
    ReadTookOver();
    Ops ops;
    {
      MutexLock lock(&mu_);
      reading_ = false;
      last_heard_ = std::chrono::steady_clock::now();
      if (!ok) {
        // The client has sent everything, or is gone (then the call is cancelled, now or
        // soon: OnCancel marks the session abandoned if it comes later).
        if (call_->IsCancelled()) {
          ClientGoneLocked();
        } else {
          if (client_ == Client::kSending) client_ = Client::kHalfClosed;
          if (phase_ == Phase::kOpen) {
            CloseSessionLocked(absl::OkStatus(), true);
          } else if (phase_ == Phase::kAwaitingOpen) {
            EndLocked(absl::OkStatus());
          }
        }
      } else if (phase_ == Phase::kAwaitingOpen) {
        if (request_.has_open()) {
          OpenLocked(request_.open());
        } else {
          EndLocked(FieldError("open", "the first message of a stream must be `open`"));
        }
      } else if (phase_ == Phase::kOpen) {
        AcceptFrameLocked();
      }
      ops = NextOpsLocked();
    }
    Perform(std::move(ops));
  }

  void OnWriteDone(bool ok) override {
    WriteTookOver();
    Ops ops;
    {
      MutexLock lock(&mu_);
      writing_ = false;
      if (!outbox_.empty()) outbox_.pop_front();
      if (!ok) ClientGoneLocked();  // nothing more can be delivered
      ops = NextOpsLocked();
    }
    Perform(std::move(ops));
  }

  void OnCancel() override {
    Ops ops;
    {
      MutexLock lock(&mu_);
      ClientGoneLocked();
      ops = NextOpsLocked();
    }
    Perform(std::move(ops));
  }

  void OnDone() override {
    DoneTookOver();
    link_->Detach();
    context_.streams.Remove(link_);
    delete this;
  }

  // One more pin unless the reactor has finished (false then). For the link.
  bool TryPin() {
    MutexLock lock(&mu_);
    if (phase_ == Phase::kFinished) return false;
    ++pins_;
    return true;
  }

  // From the map's worker and the control thread, through the link, each with a pin that
  // it gives back.
  void Deliver(v1::StreamResponse response) {
    Ops ops;
    {
      MutexLock lock(&mu_);
      last_answer_ = std::chrono::steady_clock::now();
      if (response.has_pose()) {
        --in_flight_;
        if (counted_.answered != nullptr && !accepted_at_.empty()) {
          counted_.answered->Increment();
          counted_.reply_seconds->Observe(std::chrono::duration<double>(last_answer_ - accepted_at_.front()).count());
          accepted_at_.pop_front();
        }
      }
      if (client_ != Client::kGone) outbox_.push_back(std::move(response));
      ops = UnpinLocked();
    }
    Perform(std::move(ops));
  }

  void Ended(const absl::Status& status) {
    std::shared_ptr<MapWorker> worker;
    {
      MutexLock lock(&mu_);
      session_.reset();
      remote_.reset();
      worker = std::move(worker_);
      // A session the worker ended on its own drops the frames queued behind the end, and
      // their replies never come: none is in flight any more, so an idle stream is ended.
      in_flight_ = 0;
      EndLocked(status);
    }
    // Given back before the stream ends (the pin holds it back), so that a client whose
    // next call follows the answer finds them free.
    if (worker) {
      const std::string name = worker->name();
      worker.reset();  // before Release: unloading must find the registry's reference the last
      context_.registry.Release(name);
    }
    context_.limits.ReleaseSession(host_);
    Unpin();
  }

  void EndIfIdleSince(std::chrono::steady_clock::time_point deadline, uint32_t timeout_s) {
    bool cancel = false;
    {
      MutexLock lock(&mu_);
      if (remote_ && (in_flight_ > 0 || phase_ == Phase::kClosing) && last_heard_ <= deadline &&
          last_answer_ <= deadline) {
        // Forwarded, and the owner owes an answer it has not given for the whole timeout
        // (a writer that stopped): the stream ends, not cleanly, rather than waiting on.
        remote_->Close(absl::UnavailableError(absl::StrCat("the server writing this map (", remote_->owner(),
                                                           ") answered nothing for ", timeout_s,
                                                           " s (limits.session_idle_timeout_s); reconnect and resume")),
                       false);
        if (phase_ == Phase::kOpen) phase_ = Phase::kClosing;
      } else if (last_heard_ <= deadline && in_flight_ == 0 && phase_ != Phase::kOpening) {
        const absl::Status idle = absl::DeadlineExceededError(
            absl::StrCat("no frame for ", timeout_s, " s (limits.session_idle_timeout_s); the session is closed with ",
                         "its state saved: open it again with resume"));
        if (phase_ == Phase::kOpen) {
          CloseSessionLocked(idle, true);
        } else if (phase_ == Phase::kAwaitingOpen) {
          EndLocked(idle);
        }
        // A client that does not read leaves a write outstanding, and the call could not
        // finish behind it.
        cancel = writing_;
      }
    }
    if (cancel) call_->TryCancel();
    Unpin();
  }

  void Drain() {
    Ops ops;
    {
      MutexLock lock(&mu_);
      DrainLocked();
      ops = UnpinLocked();
    }
    Perform(std::move(ops));
  }

 private:
  enum class Phase {
    kAwaitingOpen,  // reading the stream's first message
    kOpening,       // the session is being opened on the control thread
    kOpen,          // frames go to the map's worker
    kClosing,       // the worker has been asked to end the session; its Ended follows
    kEnding,        // the stream's status is chosen; the replies queued are being written
    kFinished,      // Finish has been called
  };
  enum class Client {
    kSending,     // may send more
    kHalfClosed,  // has sent everything
    kGone,        // cancelled or unreachable: nothing more can be delivered
  };

  // What to ask of gRPC, decided under mu_ and done after it is released.
  struct Ops {
    bool read = false;
    v1::StreamResponse* write = nullptr;
    std::optional<grpc::Status> finish;
  };

  // Decides the next read, write or Finish, and marks it under way. A read or write takes
  // a pin, which Perform gives back once it has asked for them; Finish waits until no pin
  // is held, and is the last that any thread does with the reactor.
  Ops NextOpsLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    Ops ops;
    if (phase_ == Phase::kFinished) return ops;
    if (!writing_ && !outbox_.empty()) {
      writing_ = true;
      ops.write = &outbox_.front();  // stays put: a deque's push_back moves no element
    }
    // After the open, a client that does not read its replies stops being read once
    // `depth_` frames are queued or answered but not yet written, instead of having them
    // pile up here.
    const bool wanted =
        phase_ == Phase::kAwaitingOpen || (phase_ == Phase::kOpen && in_flight_ + outbox_.size() < depth_);
    if (wanted && !reading_ && client_ == Client::kSending) {
      reading_ = true;
      ops.read = true;
    }
    if (ops.read || ops.write != nullptr) {
      ++pins_;
    } else if (phase_ == Phase::kEnding && !writing_ && outbox_.empty() && pins_ == 0) {
      RATSLAM_CHECK(final_status_.has_value());
      phase_ = Phase::kFinished;
      ops.finish = *final_status_;
    }
    return ops;
  }

  // Does `ops`, and then whatever has become due meanwhile.
  void Perform(Ops ops) ABSL_LOCKS_EXCLUDED(mu_) {
    for (;;) {
      if (ops.finish) {
        Finish(std::move(*ops.finish));  // OnDone may have deleted the reactor when it returns
        return;
      }
      if (!ops.read && ops.write == nullptr) return;
      if (ops.write != nullptr) StartWrite(ops.write);
      if (ops.read) StartRead(&request_);
      MutexLock lock(&mu_);
      ops = UnpinLocked();
    }
  }

  Ops UnpinLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    RATSLAM_CHECK(pins_ > 0);
    --pins_;
    return NextOpsLocked();
  }

  void Unpin() ABSL_LOCKS_EXCLUDED(mu_) {
    Ops ops;
    {
      MutexLock lock(&mu_);
      ops = UnpinLocked();
    }
    Perform(std::move(ops));
  }

  void AcceptFrameLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (!request_.has_frame()) {
      CloseSessionLocked(request_.has_open() ? FieldError("open", "the session is already open")
                                             : FieldError("frame", "a request must carry `open` or `frame`"),
                         false);
      return;
    }
    const v1::Frame& frame = request_.frame();
    if (last_seq_ && frame.seq() <= *last_seq_) {
      CloseSessionLocked(FieldError("frame.seq", absl::StrCat("frame seq ", frame.seq(), " is not after ", *last_seq_,
                                                              "; seq must increase")),
                         false);
      return;
    }
    if (absl::Status s = CheckFrame(frame, context_.config.limits().max_image_pixels()); !s.ok()) {
      CloseSessionLocked(WithFieldPrefix(s, "frame."), false);
      return;
    }
    last_seq_ = frame.seq();
    ++in_flight_;
    if (counted_.received != nullptr) {
      counted_.received->Increment();
      accepted_at_.push_back(std::chrono::steady_clock::now());
    }
    if (remote_) {
      remote_->Submit(std::move(*request_.mutable_frame()));
      return;
    }
    RATSLAM_CHECK(worker_ != nullptr);
    worker_->Submit(session_, std::move(*request_.mutable_frame()));
  }

  void CountLocked(const v1::OpenSession& open) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    const std::string mode = open.mode() == v1::OpenSession::MODE_MAPPING ? "mapping" : "localization";
    counted_.received = context_.metrics.frames_received.Shared({open.map(), mode});
    counted_.answered = context_.metrics.frames_answered.Shared({open.map(), mode});
    counted_.reply_seconds = &context_.metrics.reply_seconds.With({mode});
  }

  void OpenLocked(const v1::OpenSession& open) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (context_.draining) {
      EndLocked(absl::UnavailableError("the server is shutting down"));
      return;
    }
    if (open.mode() != v1::OpenSession::MODE_MAPPING && open.mode() != v1::OpenSession::MODE_LOCALIZATION) {
      EndLocked(FieldError("open.mode", "open.mode must be MODE_MAPPING or MODE_LOCALIZATION"));
      return;
    }
    if (open.mode() == v1::OpenSession::MODE_MAPPING && access_ != Access::kWrite) {
      EndLocked(absl::PermissionDeniedError(
          "this token may only read: open a MODE_LOCALIZATION session, or use the read-write token to map"));
      return;
    }
    if (absl::Status s = context_.limits.AcquireSession(host_); !s.ok()) {
      EndLocked(s);
      return;
    }
    phase_ = Phase::kOpening;
    ++pins_;  // Opened gives it back
    // On the control thread, which may load the map from disk.
    context_.control.Post([this, open] { Opened(open, context_.OpenSession(open, access_, link_, forwarded_)); });
  }

  void Opened(const v1::OpenSession& open, absl::StatusOr<OpenedMapSession> result) ABSL_LOCKS_EXCLUDED(mu_) {
    if (!result.ok()) {
      spdlog::info("refused a session on map '{}' for '{}': {}", ForLog(open.map()), ForLog(open.client_name()),
                   ForLog(result.status()));
      context_.limits.ReleaseSession(host_);
      {
        MutexLock lock(&mu_);
        EndLocked(WithFieldPrefix(result.status(), "open."));
      }
      Unpin();
      return;
    }
    if (!result->forward_to.empty()) {
      ForwardTo(open, result->forward_to);
      Unpin();
      return;
    }
    const std::optional<uint32_t> resumed_from = result->session->opened.session.resumed_from;
    spdlog::info("map '{}': session {} opened by '{}' ({}{})", open.map(), result->session->id(),
                 ForLog(open.client_name()), storage::SessionModeName(result->session->mode()),
                 resumed_from ? absl::StrCat(", resuming session ", *resumed_from) : "");
    {
      MutexLock lock(&mu_);
      session_ = std::move(result->session);
      worker_ = std::move(result->worker);
      phase_ = Phase::kOpen;
      CountLocked(open);
      last_heard_ = std::chrono::steady_clock::now();  // an open that waited is not idle
      v1::StreamResponse opened;
      opened.mutable_opened()->set_session_id(session_->id());
      if (resumed_from) opened.mutable_opened()->set_resumed_from(*resumed_from);
      worker_->Attach(session_, std::move(opened));
      if (client_ != Client::kSending) {
        if (client_ == Client::kGone || call_->IsCancelled()) session_->abandoned = true;
        CloseSessionLocked(absl::CancelledError("the client went away"), !session_->abandoned);
      } else if (context_.draining) {
        DrainLocked();
      }
    }
    Unpin();
  }

  // The map is written by the server at `owner`: the session goes on there, signed for
  // what the client's token allows here (the token stays here), and its replies come
  // back through the link as a worker's would.
  void ForwardTo(const v1::OpenSession& open, const std::string& owner) ABSL_LOCKS_EXCLUDED(mu_) {
    spdlog::info("map '{}': the stream of '{}' is forwarded to {}, which writes the map", open.map(),
                 ForLog(open.client_name()), owner);
    Forwarder::ForwardedCall forwarded =
        context_.forwarder.ContextFor(owner, access_, host_, call_->deadline(), /*streaming=*/true);
    context_.metrics.forwarded_calls.With({"stream"}).Increment();
    ForwardedSession::Proven proven = context_.forwarder.AnsweredBy(owner, forwarded.nonce);
    MutexLock lock(&mu_);
    remote_ = ForwardedSession::Start(owner, context_.forwarder.ChannelTo(owner), std::move(forwarded.context), open,
                                      std::move(proven), link_, context_.forward_executor, context_.forwarder.calls());
    phase_ = Phase::kOpen;  // its frames are counted where the map is written, not here too
    last_heard_ = std::chrono::steady_clock::now();
    last_answer_ = last_heard_;
    if (client_ != Client::kSending) {
      CloseSessionLocked(absl::CancelledError("the client went away"),
                         client_ != Client::kGone && !call_->IsCancelled());
    } else if (context_.draining) {
      DrainLocked();
    }
  }

  void ClientGoneLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    client_ = Client::kGone;
    // The reply being written stays until its OnWriteDone: gRPC may still read it.
    outbox_.erase(writing_ ? outbox_.begin() + 1 : outbox_.begin(), outbox_.end());
    if (session_) session_->abandoned = true;
    if (phase_ == Phase::kOpen) {
      CloseSessionLocked(absl::CancelledError("the client went away"), false);
    } else if (phase_ == Phase::kClosing && remote_) {
      // A forwarded stream the client half-closed waits for the owner's end, which a
      // writer that stopped answering never sends: the cancel goes on to it.
      remote_->Close(absl::CancelledError("the client went away"), false);
    } else if (phase_ == Phase::kAwaitingOpen) {
      EndLocked(absl::CancelledError("the client went away"));
    }
  }

  void DrainLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (phase_ == Phase::kOpen) {
      CloseSessionLocked(absl::UnavailableError("the server is shutting down; reconnect to another or later"), true);
    } else if (phase_ == Phase::kAwaitingOpen) {
      EndLocked(absl::UnavailableError("the server is shutting down"));
    }
  }

  // Asks the worker to end the session after its queued frames; its Ended follows.
  void CloseSessionLocked(const absl::Status& status, bool cleanly) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    RATSLAM_CHECK(phase_ == Phase::kOpen && (remote_ != nullptr || (session_ != nullptr && worker_ != nullptr)));
    phase_ = Phase::kClosing;
    if (remote_) {
      remote_->Close(status, cleanly);
      return;
    }
    worker_->Close(session_, status, cleanly);
  }

  // The stream ends with `status` once every queued reply is written.
  void EndLocked(const absl::Status& status) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { EndLocked(context_.Reply(status)); }
  void EndLocked(grpc::Status status) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (phase_ == Phase::kFinished) return;
    if (!final_status_) final_status_ = std::move(status);
    phase_ = Phase::kEnding;
  }

  ServiceContext& context_;
  grpc::CallbackServerContext* const call_;
  const std::shared_ptr<StreamLink> link_;
  const uint32_t depth_;
  // Set by the constructor:
  std::string host_;               // the client's, for limits.max_sessions_per_host
  bool forwarded_ = false;         // by another server of the cluster (ServiceContext::Authorize)
  Access access_ = Access::kRead;  // what the stream's token allows (set by the constructor)

  // gRPC's from StartRead until OnReadDone, then OnReadDone's.
  v1::StreamRequest request_;

  Mutex mu_;
  Phase phase_ ABSL_GUARDED_BY(mu_) = Phase::kAwaitingOpen;
  Client client_ ABSL_GUARDED_BY(mu_) = Client::kSending;
  bool reading_ ABSL_GUARDED_BY(mu_) = false;  // a read asked for, or about to be
  bool writing_ ABSL_GUARDED_BY(mu_) = false;  // the same for a write (of outbox_.front())
  int pins_ ABSL_GUARDED_BY(mu_) = 0;
  std::deque<v1::StreamResponse> outbox_ ABSL_GUARDED_BY(mu_);
  std::shared_ptr<WorkerSession> session_ ABSL_GUARDED_BY(mu_);  // from kOpen until Ended
  std::shared_ptr<MapWorker> worker_ ABSL_GUARDED_BY(mu_);
  std::shared_ptr<ForwardedSession> remote_ ABSL_GUARDED_BY(mu_);  // instead, for a map written elsewhere
  std::optional<uint64_t> last_seq_ ABSL_GUARDED_BY(mu_);
  std::optional<grpc::Status> final_status_ ABSL_GUARDED_BY(mu_);  // from kEnding
  uint32_t in_flight_ ABSL_GUARDED_BY(mu_) = 0;                    // frames submitted, not yet answered
  std::chrono::steady_clock::time_point last_heard_ ABSL_GUARDED_BY(mu_) = std::chrono::steady_clock::now();
  // A forwarded stream's last reply from the map's writer.
  std::chrono::steady_clock::time_point last_answer_ ABSL_GUARDED_BY(mu_) = std::chrono::steady_clock::now();
  // The metrics of the session's map and mode, once it is open (a map that exists: a
  // client naming maps at random makes no labels); and when each frame in flight came.
  struct Counted {
    std::shared_ptr<Counter> received, answered;  // the map's series, which a DeleteMap drops
    Histogram* reply_seconds = nullptr;
  } counted_ ABSL_GUARDED_BY(mu_);
  std::deque<std::chrono::steady_clock::time_point> accepted_at_ ABSL_GUARDED_BY(mu_);
};

StreamReactor* StreamLink::Pin() {
  MutexLock lock(&mu_);
  return reactor_ != nullptr && reactor_->TryPin() ? reactor_ : nullptr;
}

void StreamLink::OnResponse(v1::StreamResponse response) {
  if (StreamReactor* reactor = Pin()) reactor->Deliver(std::move(response));
}

void StreamLink::OnEnded(const absl::Status& status) {
  if (StreamReactor* reactor = Pin()) reactor->Ended(status);
}

void StreamLink::Drain() {
  if (StreamReactor* reactor = Pin()) reactor->Drain();
}

void StreamLink::EndIfIdleSince(std::chrono::steady_clock::time_point deadline, uint32_t timeout_s) {
  if (StreamReactor* reactor = Pin()) reactor->EndIfIdleSince(deadline, timeout_s);
}

}  // namespace

grpc::ServerBidiReactor<v1::StreamRequest, v1::StreamResponse>* NewStreamReactor(ServiceContext& context,
                                                                                 grpc::CallbackServerContext* call) {
  return new StreamReactor(context, call);
}

}  // namespace ratslam::server
