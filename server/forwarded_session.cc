#include "server/forwarded_session.h"

#include "absl/strings/str_cat.h"
#include "server/reactor.h"
#include "spdlog/spdlog.h"

namespace ratslam::server {

std::shared_ptr<ForwardedSession> ForwardedSession::Start(const std::string& owner,
                                                          const std::shared_ptr<grpc::Channel>& channel,
                                                          std::shared_ptr<grpc::ClientContext> context,
                                                          const v1::OpenSession& open, Proven proven,
                                                          std::shared_ptr<SessionSink> sink, Executor& executor,
                                                          std::shared_ptr<ForwardedCalls> calls) {
  std::shared_ptr<ForwardedSession> session(
      new ForwardedSession(owner, std::move(context), std::move(proven), std::move(sink), executor, std::move(calls)));
  session->self_ = session;
  session->calls_->Add(session);
  {
    MutexLock lock(&session->mu_);
    v1::StreamRequest first;
    *first.mutable_open() = open;
    session->queue_.push_back(std::move(first));
  }
  session->stub_ = v1::SlamService::NewStub(channel);
  session->stub_->async()->Stream(session->context_.get(), session.get());
  // Started on the executor: a call that fails at once runs its reactions, the sink's
  // OnEnded among them, on the thread that starts it.
  executor.Post([session] {
    session->AddHold();  // Pump writes from outside the reactions until writes_over_
    HandOff(&session->done_tag_);
    session->StartCall();
  });
  return session;
}

void ForwardedSession::Submit(v1::Frame frame) {
  MutexLock lock(&mu_);
  if (closing_ || writes_over_ || refused_) return;  // the stream's end reports why
  v1::StreamRequest request;
  *request.mutable_frame() = std::move(frame);
  queue_.push_back(std::move(request));
  SchedulePumpLocked();
}

void ForwardedSession::Close(const absl::Status& status, bool cleanly) {
  MutexLock lock(&mu_);
  if (closing_ && (!cleanly_ || cleanly)) return;
  closing_ = true;
  cleanly_ = cleanly;
  close_status_ = status;
  SchedulePumpLocked();
}

void ForwardedSession::SchedulePumpLocked() {
  if (pump_scheduled_) return;
  pump_scheduled_ = true;
  executor_.Post([session = shared_from_this()] {
    {
      MutexLock lock(&session->mu_);
      session->pump_scheduled_ = false;
    }
    session->Pump();
  });
}

ForwardedSession::Ops ForwardedSession::NextOpsLocked() {
  Ops ops;
  const bool abandon = refused_ || (closing_ && !cleanly_);
  if (abandon && !cancelled_) {
    // Not cleanly: the owner is told at once (a cancelled stream), queued frames or not.
    cancelled_ = true;
    ops.cancel = true;
  }
  if (abandon || upstream_done_) {
    if (!writing_) writes_over_ = true;
  } else if (answered_ && !writing_ && !writes_over_) {
    if (!queue_.empty()) {
      request_ = std::move(queue_.front());
      queue_.pop_front();
      writing_ = true;
      ops.write = true;
    } else if (closing_) {
      writing_ = true;
      writes_over_ = true;
      ops.writes_done = true;
    }
  }
  if (writes_over_ && hold_) {
    hold_ = false;
    ops.remove_hold = true;
  }
  return ops;
}

void ForwardedSession::Perform(const Ops& ops) {
  if (ops.write) StartWrite(&request_);
  if (ops.writes_done) StartWritesDone();
  if (ops.cancel) context_->TryCancel();
  if (ops.remove_hold) RemoveHold();  // may run OnDone
}

void ForwardedSession::Pump() {
  const std::shared_ptr<ForwardedSession> keep = shared_from_this();  // past an OnDone that Perform runs
  Ops ops;
  {
    MutexLock lock(&mu_);
    ops = NextOpsLocked();
  }
  Perform(ops);
}

void ForwardedSession::OnReadInitialMetadataDone(bool ok) {
  // The owner sends its proof first: until it has, not even the open crosses (a stranger
  // at the writer's address learns nothing of the client and can acknowledge nothing).
  const bool answered = ok && proven_(*context_);
  {
    MutexLock lock(&mu_);
    answered_ = answered;
    refused_ = !answered;
  }
  if (answered) {
    HandOff(&read_tag_);
    StartRead(&response_);
  }
  Pump();
}

void ForwardedSession::OnReadDone(bool ok) {
  TakeOver(&read_tag_);
  if (ok) {
    sink_->OnResponse(std::move(response_));
    response_.Clear();
    HandOff(&read_tag_);
    StartRead(&response_);
    return;
  }
  {
    MutexLock lock(&mu_);
    upstream_done_ = true;
  }
  Pump();
}

void ForwardedSession::OnWriteDone(bool ok) {
  {
    MutexLock lock(&mu_);
    writing_ = false;
    if (!ok) writes_over_ = true;  // the owner ended the stream: OnDone reports it
  }
  Pump();
}

void ForwardedSession::OnWritesDoneDone(bool /*ok*/) {
  MutexLock lock(&mu_);
  writing_ = false;
}

void ForwardedSession::OnDone(const grpc::Status& finished) {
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
  calls_->Remove(this);
  const std::shared_ptr<ForwardedSession> self = std::move(self_);  // the last reference, perhaps
}

}  // namespace ratslam::server
