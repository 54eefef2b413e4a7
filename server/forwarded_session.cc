#include "server/forwarded_session.h"

#include <thread>

#include "absl/strings/str_cat.h"
#include "grpcpp/create_channel.h"
#include "spdlog/spdlog.h"

namespace ratslam::server {

std::shared_ptr<ForwardedSession> ForwardedSession::Start(const std::string& owner,
                                                          std::shared_ptr<grpc::Channel> channel,
                                                          std::shared_ptr<grpc::ClientContext> context,
                                                          const v1::OpenSession& open, Proven proven,
                                                          std::shared_ptr<SessionSink> sink) {
  std::shared_ptr<ForwardedSession> session(new ForwardedSession(owner, std::move(context), std::move(sink)));
  // The thread holds the session until the owner's stream has ended and been reported.
  std::thread([session, channel = std::move(channel), open, proven = std::move(proven)]() mutable {
    session->Run(std::move(channel), std::move(open), proven);
  }).detach();
  return session;
}

ForwardedSession::~ForwardedSession() = default;

void ForwardedSession::Submit(v1::Frame frame) {
  MutexLock lock(&mu_);
  queue_.push_back(std::move(frame));
  cv_.Signal();
}

void ForwardedSession::Close(const absl::Status& status, bool cleanly) {
  MutexLock lock(&mu_);
  if (closing_ && (!cleanly_ || cleanly)) return;
  closing_ = true;
  cleanly_ = cleanly;
  close_status_ = status;
  cv_.Signal();
  // Not cleanly: the owner is told at once (a cancelled stream), queued frames or not. A
  // context cancelled before its call exists cancels the call as it starts, and a call
  // still starting (the stream's constructor waits until its headers are sent, which a
  // stopped writer never takes) ends at once.
  if (!cleanly) context_->TryCancel();
}

void ForwardedSession::Run(std::shared_ptr<grpc::Channel> channel, v1::OpenSession open, const Proven& proven) {
  std::unique_ptr<v1::SlamService::Stub> stub = v1::SlamService::NewStub(channel);
  std::unique_ptr<grpc::ClientReaderWriter<v1::StreamRequest, v1::StreamResponse>> stream =
      stub->Stream(context_.get());
  // The owner sends its proof first: until it has, not even the open crosses (a stranger
  // at the writer's address learns nothing of the client and can acknowledge nothing).
  stream->WaitForInitialMetadata();
  const bool answered = proven(*context_);
  if (!answered) context_->TryCancel();
  v1::StreamRequest first;
  *first.mutable_open() = std::move(open);
  std::thread writer;
  if (answered && stream->Write(first)) writer = std::thread([this, s = stream.get()] { WriteLoop(s); });
  v1::StreamResponse response;
  while (answered && stream->Read(&response)) sink_->OnResponse(std::move(response));
  {
    MutexLock lock(&mu_);
    upstream_done_ = true;
    cv_.Signal();
  }
  if (writer.joinable()) writer.join();
  const grpc::Status finished = stream->Finish();
  absl::Status ended(static_cast<absl::StatusCode>(finished.error_code()), finished.error_message());
  if (!answered && !proven(*context_)) {
    ended = absl::UnavailableError(absl::StrCat("the server at ", owner_,
                                                ", which the database names as this map's writer, did not prove "
                                                "itself one of this cluster (a different cluster_key_file, or not a "
                                                "ratslam-server); nothing was sent to it: reconnect and resume"));
  } else if (absl::IsUnavailable(ended)) {
    ended = absl::UnavailableError(absl::StrCat("the server writing this map (", owner_,
                                                ") is unavailable: ", ended.message(), "; reconnect and resume"));
  }
  {
    MutexLock lock(&mu_);
    // A close asked for here reports why it was asked for, as a local session does; an
    // end the owner chose reports the owner's status. A stream cancelled here before the
    // owner's proof came (the client went away) reports the cancel.
    if (close_status_ && (!answered ? !cleanly_ : (cleanly_ ? ended.ok() : true))) ended = *close_status_;
  }
  if (!ended.ok()) spdlog::info("forwarded stream to {} ended: {}", owner_, ended.ToString());
  sink_->OnEnded(ended);
}

void ForwardedSession::WriteLoop(grpc::ClientReaderWriter<v1::StreamRequest, v1::StreamResponse>* stream) {
  v1::StreamRequest request;
  for (;;) {
    {
      MutexLock lock(&mu_);
      while (queue_.empty() && !closing_ && !upstream_done_) cv_.Wait(&mu_);
      if (upstream_done_) return;
      if (queue_.empty()) {
        // closing_, everything sent.
        if (!cleanly_) return;
        break;
      }
      *request.mutable_frame() = std::move(queue_.front());
      queue_.pop_front();
    }
    if (!stream->Write(request)) return;  // the owner ended the stream: the reader reports it
  }
  stream->WritesDone();
}

}  // namespace ratslam::server
