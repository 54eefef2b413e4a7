// How a server that shares its store (PostgreSQL, docs/scale-out.md) passes calls on to
// the server writing a map, and how it knows its peers: the cluster key they prove
// themselves with, the address this server advertises, a channel per peer, and the signed
// context each forwarded call goes out with. With no cluster key nothing is forwarded.
#ifndef RATSLAM_SERVER_FORWARDER_H_
#define RATSLAM_SERVER_FORWARDER_H_

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/mutex.h"
#include "server/auth.h"
#include "server/peer_auth.h"

namespace ratslam::server {

// The calls this server has forwarded that are still in flight (ForwardedSession,
// ForwardedWatch): each adds itself as it starts and removes itself in its OnDone. At
// shutdown they are cancelled and waited for, so that none reports to a server context
// that is gone. Shared by the calls and the forwarder, so that a call that ends after a
// wait gave up still finds it.
class ForwardedCalls {
 public:
  class Call {
   public:
    // Ends the call (any thread, holding no lock the call's end takes: gRPC may run its
    // reactions, OnDone among them, on this thread).
    virtual void Cancel() = 0;

   protected:
    ~Call() = default;
  };
  void Add(const std::shared_ptr<Call>& call);
  void Remove(const Call* call);
  // Cancels every call in flight, with no lock held.
  void CancelAll();
  // Waits until none is in flight, or the deadline; true when none is.
  bool WaitUntilEmpty(std::chrono::steady_clock::time_point deadline);
  size_t size() const;

 private:
  mutable Mutex mu_;
  CondVar cv_;
  absl::flat_hash_map<const Call*, std::weak_ptr<Call>> calls_ ABSL_GUARDED_BY(mu_);
};

class Forwarder {
 public:
  // Forwarded unary calls end within `call_timeout_s` (limits.forwarded_call_timeout_s).
  explicit Forwarder(uint32_t call_timeout_s) : call_timeout_s_(call_timeout_s) {}
  Forwarder(const Forwarder&) = delete;
  Forwarder& operator=(const Forwarder&) = delete;

  // Before serving: the secret of cluster_key_file (null: none, and nothing is forwarded)
  // with the policy of this server's `tokens`, and how to reach the others.
  void SetClusterKey(std::shared_ptr<const ClusterKey> key, const AccessTokens& tokens);
  void SetCredentials(std::shared_ptr<grpc::ChannelCredentials> credentials) { credentials_ = std::move(credentials); }
  // Whether this server forwards calls at all (and takes maps placed on it to write).
  bool has_cluster_key() const { return key_ != nullptr; }

  // Where this server serves the maps it writes (HOST:PORT), once it listens.
  void Advertise(const std::string& address);
  std::string advertised() const;
  // Its listener started (again): calls signed before are refused, for they may have gone
  // to whoever held the address meanwhile.
  void ListenerStarted();

  // For a call that came signed as forwarded (`signed_call`, its kPeerCallMetadata): what
  // the signature vouches for; why it does not hold otherwise (no cluster key, another
  // server's, too old, made before this listener started, ...).
  absl::StatusOr<PeerCall> Verify(absl::string_view signed_call) const;
  // Takes `peer`'s signature as used (a replay is refused: an error) and adds this
  // server's proof to the call's initial metadata, which the forwarder checks before it
  // relays anything.
  absl::Status Accept(grpc::CallbackServerContext* call, const PeerCall& peer) const;

  // A channel to `owner` (kept for the next call), with keepalive pings that find a
  // writer gone silent.
  std::shared_ptr<grpc::Channel> ChannelTo(const std::string& owner);
  // OK when this server may forward a call on `map` to `owner`: UNAVAILABLE, naming the
  // owner, when it has no cluster key to prove itself with, or the address is not HOST:PORT.
  absl::Status CanForward(const std::string& map, const std::string& owner) const;

  // A client context for forwarding a call to `owner`: signed (server/peer_auth.h) for a
  // client that `access` allows, from `host` (ClientHost), with no client token; with the
  // call's `deadline`, no later than the call timeout from now unless `streaming`. Needs
  // CanForward.
  struct ForwardedCall {
    std::shared_ptr<grpc::ClientContext> context;
    std::string nonce;  // for AnsweredBy
  };
  ForwardedCall ContextFor(const std::string& owner, Access access, const std::string& host,
                           std::chrono::system_clock::time_point deadline, bool streaming = false) const;
  // Whether `client`, a call forwarded to `owner` as `nonce`, was answered by that server
  // (its proof in the initial or trailing metadata), once the answer is in. Holds the key
  // only, so that a call ending after the server's context went can still ask.
  using Proven = std::function<bool(const grpc::ClientContext& client)>;
  Proven AnsweredBy(const std::string& owner, const std::string& nonce) const;
  // `status` as the forwarded call's client gets it: UNAVAILABLE unless it was answered
  // by `owner` (`proven`), or it ended here (a deadline, a cancel) before any answer.
  static grpc::Status ProvenAnswer(const grpc::ClientContext& client, const Proven& proven, const std::string& owner,
                                   const grpc::Status& status);

  // The streams and watches forwarded from here, for them to join, and for shutdown.
  const std::shared_ptr<ForwardedCalls>& calls() const { return calls_; }

 private:
  const uint32_t call_timeout_s_;
  const std::shared_ptr<ForwardedCalls> calls_ = std::make_shared<ForwardedCalls>();
  std::shared_ptr<grpc::ChannelCredentials> credentials_ = grpc::InsecureChannelCredentials();
  std::shared_ptr<const ClusterKey> key_;
  std::string token_policy_;  // ClusterKey::TokenPolicy of this server's tokens
  mutable Mutex advertised_mu_;
  std::string advertised_ ABSL_GUARDED_BY(advertised_mu_);
  std::chrono::system_clock::time_point listening_since_ ABSL_GUARDED_BY(advertised_mu_);
  Mutex channels_mu_;
  absl::flat_hash_map<std::string, std::shared_ptr<grpc::Channel>> channels_ ABSL_GUARDED_BY(channels_mu_);
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_FORWARDER_H_
