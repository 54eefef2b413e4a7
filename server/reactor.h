#ifndef RATSLAM_SERVER_REACTOR_H_
#define RATSLAM_SERVER_REACTOR_H_

// gRPC runs a reactor's reactions (OnReadDone, OnWriteDone, OnDone) after the Start* or
// Finish call that caused them, often on another thread, but orders them with its own
// synchronisation inside Debian's libraries, which ThreadSanitizer has not instrumented.
// Unless told, it reports every reactor member that a reaction touches after the thread
// that called Start* did as a race. HandingOff<Base> tells it: each StartRead, StartWrite
// and Finish hands off, and a reaction that begins with ReadTookOver(), WriteTookOver()
// or DoneTookOver() takes over from the calls gRPC orders it after (OnDone comes after
// all of them). Outside a ThreadSanitizer build this compiles to nothing.

#include <memory>
#include <utility>

#include "absl/base/thread_annotations.h"
#include "common/mutex.h"
#include "grpcpp/grpcpp.h"

#if defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define RATSLAM_THREAD_SANITIZER 1
#endif
#endif
#if defined(__SANITIZE_THREAD__)
#define RATSLAM_THREAD_SANITIZER 1
#endif

#ifdef RATSLAM_THREAD_SANITIZER
extern "C" void __tsan_acquire(void* addr);
extern "C" void __tsan_release(void* addr);
#endif

namespace ratslam::server {

inline void HandOff(void* tag) {
#ifdef RATSLAM_THREAD_SANITIZER
  __tsan_release(tag);
#else
  (void)tag;
#endif
}

inline void TakeOver(void* tag) {
#ifdef RATSLAM_THREAD_SANITIZER
  __tsan_acquire(tag);
#else
  (void)tag;
#endif
}

// A gRPC reactor (ServerBidiReactor<...>, ServerUnaryReactor, ...) whose Start* and Finish
// calls hand off to the reactions they cause.
template <class Base>
class HandingOff : public Base {
 public:
  template <class... Args>
  void StartRead(Args... args) {
    HandOff(&read_);
    Base::StartRead(args...);
  }
  template <class... Args>
  void StartWrite(Args... args) {
    HandOff(&write_);
    Base::StartWrite(args...);
  }
  void Finish(grpc::Status status) {
    HandOff(&finish_);
    Base::Finish(std::move(status));
  }

 protected:
  // The first statement of OnReadDone, OnWriteDone and OnDone respectively.
  void ReadTookOver() { TakeOver(&read_); }
  void WriteTookOver() { TakeOver(&write_); }
  void DoneTookOver() {
    TakeOver(&read_);
    TakeOver(&write_);
    TakeOver(&finish_);
  }

 private:
  // Only their addresses matter: one per kind of operation.
  char read_ = 0, write_ = 0, finish_ = 0;
};

// A unary call's reactor: unlike gRPC's default one, it says when the call is done, so
// that the request and response that gRPC destroys after OnDone are known to come after
// the thread that filled the response and called Finish.
// A unary call forwarded to another server passes its client's cancel on (CancelWith).
class UnaryReactor final : public HandingOff<grpc::ServerUnaryReactor> {
 public:
  // The call is answered through `client`, a call to another server: the client's cancel
  // ends that one too (at once if it came already), so that a writer that stopped
  // answering holds no slot here once the clients gave up.
  void CancelWith(std::shared_ptr<grpc::ClientContext> client) {
    bool cancelled = false;
    {
      MutexLock lock(&mu_);
      forwarded_ = client;
      cancelled = cancelled_;
    }
    if (cancelled) client->TryCancel();
  }
  void OnCancel() override {
    std::shared_ptr<grpc::ClientContext> forwarded;
    {
      MutexLock lock(&mu_);
      cancelled_ = true;
      forwarded = forwarded_;
    }
    if (forwarded != nullptr) forwarded->TryCancel();
  }
  void OnDone() override {
    DoneTookOver();
    // CancelWith handed the forwarded call's context over on our executor before the call
    // began, and gRPC orders that call's end before OnDone, inside its uninstrumented
    // library: taking the lock shows ThreadSanitizer the order too (it reported the context
    // freed here racing with its making there).
    { MutexLock lock(&mu_); }
    delete this;
  }

 private:
  Mutex mu_;
  bool cancelled_ ABSL_GUARDED_BY(mu_) = false;
  std::shared_ptr<grpc::ClientContext> forwarded_ ABSL_GUARDED_BY(mu_);
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_REACTOR_H_
