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
#include <vector>

#include <grpcpp/grpcpp.h>
#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "common/mutex.h"

#include "ratslam/v1/slam.grpc.pb.h"
#include "server/map_worker.h"

namespace ratslam::server {

class ForwardedSession : public std::enable_shared_from_this<ForwardedSession> {
 public:
  // Whether the call's answer came from the server it was signed for (its proof in the
  // call's initial metadata; ServiceContext::AnsweredBy).
  using Proven = std::function<bool(const grpc::ClientContext&)>;

  // Opens a stream to `owner` (HOST:PORT) through `channel`, on `context` (signed for
  // `owner`); once the owner's initial metadata proves it (`proven`), sends `open` as the
  // first message. Replies and the end go to `sink`. The connection is made in the
  // background: a failure to reach the owner, or an owner that does not prove itself,
  // ends the session through `sink` (UNAVAILABLE) with nothing sent.
  static std::shared_ptr<ForwardedSession> Start(const std::string& owner, std::shared_ptr<grpc::Channel> channel,
                                                 std::shared_ptr<grpc::ClientContext> context,
                                                 const v1::OpenSession& open, Proven proven,
                                                 std::shared_ptr<SessionSink> sink);
  ~ForwardedSession();

  const std::string& owner() const { return owner_; }

  // Queues a frame for the owner (any thread; never blocks).
  void Submit(v1::Frame frame);
  // Ends the session after the queued frames: cleanly (the owner closes it with its state
  // saved) or not (the call is cancelled, and the owner marks it abandoned). The sink's
  // OnEnded then gets `status`. A clean close asked for before may be made unclean (the
  // client went away while the owner was still finishing), not the reverse.
  void Close(const absl::Status& status, bool cleanly);

 private:
  ForwardedSession(std::string owner, std::shared_ptr<grpc::ClientContext> context, std::shared_ptr<SessionSink> sink)
      : owner_(std::move(owner)), sink_(std::move(sink)), context_(std::move(context)) {}
  void Run(std::shared_ptr<grpc::Channel> channel, v1::OpenSession open, const Proven& proven);
  void WriteLoop(grpc::ClientReaderWriter<v1::StreamRequest, v1::StreamResponse>* stream);

  const std::string owner_;
  const std::shared_ptr<SessionSink> sink_;
  const std::shared_ptr<grpc::ClientContext> context_;
  Mutex mu_;
  CondVar cv_;
  std::deque<v1::Frame> queue_ ABSL_GUARDED_BY(mu_);
  bool closing_ ABSL_GUARDED_BY(mu_) = false;
  bool cleanly_ ABSL_GUARDED_BY(mu_) = true;
  bool upstream_done_ ABSL_GUARDED_BY(mu_) = false;  // the owner ended the stream
  std::optional<absl::Status> close_status_ ABSL_GUARDED_BY(mu_);
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_FORWARDED_SESSION_H_
