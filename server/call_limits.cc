#include "server/call_limits.h"

#include <vector>

#include "absl/strings/str_cat.h"
#include "common/check.h"
#include "common/status_macros.h"
#include "server/auth.h"
#include "server/http_gateway.h"

namespace ratslam::server {

grpc::Status AllSlotsTaken(uint32_t max, absl::string_view calls, absl::string_view key) {
  return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, absl::StrCat("the server is busy with ", max, " ", calls,
                                                                         " (limits.", key, "); try again later"));
}

namespace {

// The client's host from gRPC's peer string ("ipv4:10.0.0.2:5123", "ipv6:[::1]:5123"):
// the address without its port.
std::string PeerHost(const std::string& peer) {
  if (peer.rfind("ipv4:", 0) == 0 || peer.rfind("ipv6:", 0) == 0) {
    const size_t colon = peer.rfind(':');
    if (colon != std::string::npos && colon > 5) return peer.substr(0, colon);
  }
  return peer;
}

}  // namespace

std::string ClientHost(const grpc::CallbackServerContext& call, const std::optional<PeerCall>& peer) {
  if (peer) return peer->host;
  if (IsInProcessCall(call)) {
    auto it = call.client_metadata().find(kHttpPeerMetadata);
    if (it != call.client_metadata().end()) {
      return absl::StrCat("http:", absl::string_view(it->second.data(), it->second.size()));
    }
  }
  return PeerHost(call.peer());
}

absl::Status CallLimits::AcquireSession(const std::string& host) {
  MutexLock lock(&sessions_mu_);
  const uint32_t max = limits_.max_sessions();
  const uint32_t per_host = limits_.max_sessions_per_host();
  if (sessions_ >= static_cast<int>(max)) {
    return absl::ResourceExhaustedError(absl::StrCat("the server has its limit of ", max, " sessions open"));
  }
  int& from_host = host_sessions_[host];
  if (from_host >= static_cast<int>(per_host)) {
    return absl::ResourceExhaustedError(
        absl::StrCat(host, " has its limit of ", per_host, " sessions open (limits.max_sessions_per_host)"));
  }
  ++from_host;
  ++sessions_;
  return absl::OkStatus();
}

void CallLimits::ReleaseSession(const std::string& host) {
  MutexLock lock(&sessions_mu_);
  RATSLAM_CHECK(sessions_ > 0);  // a ReleaseSession without its AcquireSession
  --sessions_;
  if (auto it = host_sessions_.find(host); it != host_sessions_.end() && --it->second <= 0) host_sessions_.erase(it);
}

absl::StatusOr<WatcherPlace> CallLimits::AcquireWatcher(const std::string& host, bool viewer) {
  MutexLock lock(&watchers_mu_);
  if (watchers_ >= limits_.max_watchers()) {
    return absl::ResourceExhaustedError(absl::StrCat("the server is busy with ", limits_.max_watchers(),
                                                     " watchers (limits.max_watchers); try again later"));
  }
  if (viewer && viewer_watchers_ >= limits_.max_watchers() / 2) {
    return absl::ResourceExhaustedError(absl::StrCat("the viewer has ", viewer_watchers_,
                                                     " maps watched, half of limits.max_watchers (the rest are "
                                                     "kept for gRPC clients); try again later"));
  }
  auto it = host_watchers_.find(host);
  if (it != host_watchers_.end() && it->second >= limits_.max_watchers_per_host()) {
    return absl::ResourceExhaustedError(absl::StrCat("this host has its limit of ", limits_.max_watchers_per_host(),
                                                     " watches open (limits.max_watchers_per_host)"));
  }
  ++host_watchers_[host];
  ++watchers_;
  if (viewer) ++viewer_watchers_;
  WatcherPlace place;
  place.limits_ = this;
  place.host_ = host;
  place.viewer_ = viewer;
  return place;
}

void CallLimits::ReleaseWatcher(const std::string& host, bool viewer) {
  MutexLock lock(&watchers_mu_);
  RATSLAM_CHECK(watchers_ > 0);  // a place given back twice
  --watchers_;
  if (viewer) --viewer_watchers_;
  if (auto it = host_watchers_.find(host); it != host_watchers_.end() && --it->second == 0) host_watchers_.erase(it);
}

WatcherPlace& WatcherPlace::operator=(WatcherPlace&& other) noexcept {
  if (this != &other) {
    Release();
    limits_ = std::exchange(other.limits_, nullptr);
    host_ = std::move(other.host_);
    viewer_ = other.viewer_;
  }
  return *this;
}

void WatcherPlace::Release() {
  if (limits_ != nullptr) std::exchange(limits_, nullptr)->ReleaseWatcher(host_, viewer_);
}

absl::StatusOr<CallLimits::MapReservation> CallLimits::ReserveAnotherMap(storage::MapStore& store) {
  // Held across the count, so that two reservations see each other.
  MutexLock lock(&maps_mu_);
  RATSLAM_ASSIGN_OR_RETURN(const std::vector<storage::MapInfo> maps, store.ListMaps());
  if (maps.size() + maps_being_made_ >= limits_.max_maps()) {
    return absl::ResourceExhaustedError(absl::StrCat("the server has its limit of ", limits_.max_maps(), " maps"));
  }
  ++maps_being_made_;
  return MapReservation(this);
}

CallLimits::MapReservation::~MapReservation() {
  if (limits_ == nullptr) return;
  MutexLock lock(&limits_->maps_mu_);
  --limits_->maps_being_made_;
}

}  // namespace ratslam::server
