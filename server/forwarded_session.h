// A stream's session on a map that another server writes (a shared PostgreSQL store,
// docs/scale-out.md): the frames go on to that server, its owner, in a stream of this
// server's own, and its replies come back through the same SessionSink a local map
// worker answers through. So a client, or a load balancer, may reach any server.
#ifndef RATSLAM_SERVER_FORWARDED_SESSION_H_
#define RATSLAM_SERVER_FORWARDED_SESSION_H_

#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>

#include <grpcpp/grpcpp.h>
#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "common/mutex.h"

#include "ratslam/v1/slam.grpc.pb.h"
#include "server/executor.h"
#include "server/forwarder.h"
#include "server/map_worker.h"

namespace ratslam::server {

// The owner's stream is a gRPC callback reactor: no thread of its own. Whatever this
// server asks of it from outside its reactions (Submit, Close, from a stream's reactor
// that holds its own lock) is done on `executor`, never inline: gRPC may run reactions,
// and so the sink, on the thread that starts an operation or cancels a call.
class ForwardedSession final : public grpc::ClientBidiReactor<v1::StreamRequest, v1::StreamResponse>,
                               public ForwardedCalls::Call,
                               public std::enable_shared_from_this<ForwardedSession> {
 public:
  // Whether the call's answer came from the server it was signed for (its proof in the
  // call's initial metadata; Forwarder::AnsweredBy). It must not need the server's
  // context, which may be gone when a forwarded call ends.
  using Proven = std::function<bool(const grpc::ClientContext&)>;

  // Opens a stream to `owner` (HOST:PORT) through `channel`, on `context` (signed for
  // `owner`); once the owner's initial metadata proves it (`proven`), sends `open` as the
  // first message. Replies and the end go to `sink`. A failure to reach the owner, or an
  // owner that does not prove itself, ends the session through `sink` (UNAVAILABLE) with
  // nothing sent. `executor` must outlive the session; the session is one of `calls`
  // until it ends.
  static std::shared_ptr<ForwardedSession> Start(const std::string& owner,
                                                 const std::shared_ptr<grpc::Channel>& channel,
                                                 std::shared_ptr<grpc::ClientContext> context,
                                                 const v1::OpenSession& open, Proven proven,
                                                 std::shared_ptr<SessionSink> sink, Executor& executor,
                                                 std::shared_ptr<ForwardedCalls> calls);

  const std::string& owner() const { return owner_; }

  // Queues a frame for the owner (any thread; never blocks, never calls gRPC).
  void Submit(v1::Frame frame);
  // Ends the session after the queued frames: cleanly (the owner closes it with its state
  // saved) or not (the call is cancelled, and the owner marks it abandoned). The sink's
  // OnEnded then gets `status`. A clean close asked for before may be made unclean (the
  // client went away while the owner was still finishing), not the reverse.
  void Close(const absl::Status& status, bool cleanly);
  // ForwardedCalls::Call: ends the call at once (server shutdown); the owner marks the
  // session abandoned.
  void Cancel() override { context_->TryCancel(); }

  void OnReadInitialMetadataDone(bool ok) override;
  void OnReadDone(bool ok) override;
  void OnWriteDone(bool ok) override;
  void OnWritesDoneDone(bool ok) override;
  void OnDone(const grpc::Status& status) override;

 private:
  ForwardedSession(std::string owner, std::shared_ptr<grpc::ClientContext> context, Proven proven,
                   std::shared_ptr<SessionSink> sink, Executor& executor, std::shared_ptr<ForwardedCalls> calls)
      : owner_(std::move(owner)),
        context_(std::move(context)),
        proven_(std::move(proven)),
        sink_(std::move(sink)),
        executor_(executor),
        calls_(std::move(calls)) {}

  // What is due on the stream, decided under mu_ and done after it.
  struct Ops {
    bool write = false;        // request_ holds the next message
    bool writes_done = false;  // the last message has been written
    bool cancel = false;
    bool remove_hold = false;  // nothing more will be written from outside a reaction
  };
  Ops NextOpsLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void Perform(const Ops& ops);
  // Decides and does what is due: from a reaction, or on the executor.
  void Pump();
  // Has Pump run on the executor, unless a run is pending already.
  void SchedulePumpLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const std::string owner_;
  const std::shared_ptr<grpc::ClientContext> context_;
  const Proven proven_;
  const std::shared_ptr<SessionSink> sink_;
  Executor& executor_;
  const std::shared_ptr<ForwardedCalls> calls_;
  std::unique_ptr<v1::SlamService::Stub> stub_;
  std::shared_ptr<ForwardedSession> self_;  // the reactor lives until OnDone
  // gRPC orders the reactions after the calls that caused them, unseen by ThreadSanitizer
  // (server/reactor.h): a read's, and the whole call's for OnDone. Writes are ordered by mu_.
  char read_tag_ = 0, done_tag_ = 0;

  // gRPC's from StartRead until OnReadDone; from StartWrite until OnWriteDone.
  v1::StreamResponse response_;
  v1::StreamRequest request_;

  Mutex mu_;
  std::deque<v1::StreamRequest> queue_ ABSL_GUARDED_BY(mu_);  // the open first
  bool answered_ ABSL_GUARDED_BY(mu_) = false;                // the owner proved itself
  bool refused_ ABSL_GUARDED_BY(mu_) = false;                 // it did not, or never answered
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  bool writes_over_ ABSL_GUARDED_BY(mu_) = false;  // WritesDone sent, or writing given up
  bool hold_ ABSL_GUARDED_BY(mu_) = true;          // see Ops::remove_hold
  bool cancelled_ ABSL_GUARDED_BY(mu_) = false;
  bool pump_scheduled_ ABSL_GUARDED_BY(mu_) = false;
  bool upstream_done_ ABSL_GUARDED_BY(mu_) = false;  // the owner ended its side
  bool closing_ ABSL_GUARDED_BY(mu_) = false;
  bool cleanly_ ABSL_GUARDED_BY(mu_) = true;
  std::optional<absl::Status> close_status_ ABSL_GUARDED_BY(mu_);
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_FORWARDED_SESSION_H_
