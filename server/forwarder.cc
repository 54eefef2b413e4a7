#include "server/forwarder.h"

#include <algorithm>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "common/check.h"
#include "server/status.h"

namespace ratslam::server {

void ForwardedCalls::Add(const std::shared_ptr<Call>& call) {
  MutexLock lock(&mu_);
  calls_[call.get()] = call;
}

void ForwardedCalls::Remove(const Call* call) {
  MutexLock lock(&mu_);
  calls_.erase(call);
  cv_.SignalAll();
}

void ForwardedCalls::CancelAll() {
  std::vector<std::shared_ptr<Call>> live;
  {
    MutexLock lock(&mu_);
    for (const auto& [raw, call] : calls_) {
      if (std::shared_ptr<Call> held = call.lock()) live.push_back(std::move(held));
    }
  }
  for (const std::shared_ptr<Call>& call : live) call->Cancel();
}

bool ForwardedCalls::WaitUntilEmpty(std::chrono::steady_clock::time_point deadline) {
  MutexLock lock(&mu_);
  while (!calls_.empty()) {
    const auto now = std::chrono::steady_clock::now();
    if (now >= deadline) return false;
    cv_.WaitWithTimeout(&mu_, absl::FromChrono(deadline - now));
  }
  return true;
}

size_t ForwardedCalls::size() const {
  MutexLock lock(&mu_);
  return calls_.size();
}

void Forwarder::SetClusterKey(std::shared_ptr<const ClusterKey> key, const AccessTokens& tokens) {
  key_ = std::move(key);
  if (key_ != nullptr) token_policy_ = key_->TokenPolicy(tokens);
}

void Forwarder::Advertise(const std::string& address) {
  MutexLock lock(&advertised_mu_);
  advertised_ = address;
}

std::string Forwarder::advertised() const {
  MutexLock lock(&advertised_mu_);
  return advertised_;
}

void Forwarder::ListenerStarted() {
  MutexLock lock(&advertised_mu_);
  listening_since_ = std::chrono::system_clock::now();
}

absl::StatusOr<PeerCall> Forwarder::Verify(absl::string_view signed_call) const {
  if (key_ == nullptr) return absl::UnauthenticatedError("this server has no cluster_key_file");
  std::string self;
  std::chrono::system_clock::time_point since;
  {
    MutexLock lock(&advertised_mu_);
    self = advertised_;
    since = listening_since_;
  }
  return key_->VerifyCall(signed_call, self, token_policy_, std::chrono::system_clock::now(), since);
}

absl::Status Forwarder::Accept(grpc::CallbackServerContext* call, const PeerCall& peer) const {
  RATSLAM_CHECK(key_ != nullptr);  // Verify first
  if (absl::Status first = key_->FirstUse(peer.nonce); !first.ok()) return first;
  call->AddInitialMetadata(kPeerProofMetadata, key_->Prove(peer.nonce, advertised()));
  return absl::OkStatus();
}

std::shared_ptr<grpc::Channel> Forwarder::ChannelTo(const std::string& owner) {
  MutexLock lock(&channels_mu_);
  std::shared_ptr<grpc::Channel>& channel = channels_[owner];
  if (channel == nullptr) {
    grpc::ChannelArguments args;
    args.SetMaxReceiveMessageSize(-1);  // what the owner answers, this server passed on
    args.SetMaxSendMessageSize(-1);     // and what a client sent, within this server's limits
    // A writer that stops answering (paused, its machine cut off) is found by its missed
    // pings, and its connection with every call on it ended, instead of holding them. The
    // writer allows a ping every 10 s (GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS).
    args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, 10000);
    args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 5000);
    args.SetInt(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
    args.SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
    channel = grpc::CreateCustomChannel(owner, credentials_, args);
  }
  return channel;
}

namespace {

// An address as the database names it, fit to dial and to sign: HOST:PORT in printable
// characters, nothing a signed line could be split on.
bool IsPlainAddress(const std::string& address) {
  return !address.empty() && address.size() <= 255 &&
         std::all_of(address.begin(), address.end(), [](char c) { return c > ' ' && c < 127; });
}

}  // namespace

absl::Status Forwarder::CanForward(const std::string& map, const std::string& owner) const {
  if (key_ == nullptr) {
    return absl::UnavailableError(absl::StrCat(
        "map '", map, "' is written by the server at ", ForLog(owner),
        "; this server has no cluster_key_file, so it forwards no call to another: call that server, or give the "
        "servers sharing this store a cluster key (docs/scale-out.md)"));
  }
  if (!IsPlainAddress(owner)) {
    return absl::UnavailableError(absl::StrCat("map '", map, "' is written by a server whose address in the database (",
                                               ForLog(owner), ") is not HOST:PORT; nothing is sent there"));
  }
  return absl::OkStatus();
}

Forwarder::ForwardedCall Forwarder::ContextFor(const std::string& owner, Access access, const std::string& host,
                                               std::chrono::system_clock::time_point deadline, bool streaming) const {
  RATSLAM_CHECK(key_ != nullptr);  // CanForward first
  ForwardedCall forwarded;
  forwarded.context = std::make_shared<grpc::ClientContext>();
  SignedCall signed_call = key_->SignCall(owner, access, host, token_policy_);
  forwarded.context->AddMetadata(kPeerCallMetadata, signed_call.value);
  forwarded.nonce = std::move(signed_call.nonce);
  if (!streaming) {
    deadline = std::min(deadline, std::chrono::system_clock::now() + std::chrono::seconds(call_timeout_s_));
  }
  forwarded.context->set_deadline(deadline);
  return forwarded;
}

Forwarder::Proven Forwarder::AnsweredBy(const std::string& owner, const std::string& nonce) const {
  return [key = key_, owner, nonce](const grpc::ClientContext& client) {
    if (key == nullptr) return false;
    // A call that ends before any message may come back trailers-only, its initial
    // metadata folded into the trailing one.
    for (const auto* metadata : {&client.GetServerInitialMetadata(), &client.GetServerTrailingMetadata()}) {
      auto it = metadata->find(kPeerProofMetadata);
      if (it != metadata->end() &&
          key->CheckProof(absl::string_view(it->second.data(), it->second.size()), nonce, owner)) {
        return true;
      }
    }
    return false;
  };
}

grpc::Status Forwarder::ProvenAnswer(const grpc::ClientContext& client, const Proven& proven, const std::string& owner,
                                     const grpc::Status& status) {
  if (proven(client)) return status;
  // Ended here, by the client's deadline or cancel, before the owner said anything.
  const bool nothing_received = client.GetServerInitialMetadata().empty() && client.GetServerTrailingMetadata().empty();
  if (nothing_received && (status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED ||
                           status.error_code() == grpc::StatusCode::CANCELLED)) {
    return status;
  }
  return grpc::Status(grpc::StatusCode::UNAVAILABLE,
                      absl::StrCat("the server at ", owner,
                                   ", which the database names as the map's writer, did not prove itself one of this "
                                   "cluster (a different cluster_key_file, or not a ratslam-server) and its answer was "
                                   "dropped",
                                   status.ok() ? "" : absl::StrCat(" (", status.error_message(), ")"),
                                   "; try again: the map passes to a live server when its lease runs out"));
}

}  // namespace ratslam::server
