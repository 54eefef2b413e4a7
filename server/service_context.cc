#include "server/service_context.h"

#include <algorithm>
#include <filesystem>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_replace.h"
#include "common/check.h"
#include "common/status_macros.h"
#include "server/forwarded_session.h"
#include "server/http_gateway.h"
#include "server/status.h"
#include "spdlog/spdlog.h"
#include "storage/open_map_store.h"

namespace ratslam::server {

namespace fs = std::filesystem;

grpc::Status AllSlotsTaken(uint32_t max, absl::string_view calls, absl::string_view key) {
  return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, absl::StrCat("the server is busy with ", max, " ", calls,
                                                                         " (limits.", key, "); try again later"));
}

ServiceContext::ServiceContext(const v1::ServerConfig& server_config, std::unique_ptr<storage::MapStore> map_store,
                               AccessTokens access_tokens, ScratchDir scratch_dir)
    : config(server_config),
      store(std::move(map_store)),
      tokens(std::move(access_tokens)),
      registry(*store,
               WorkerOptions{config.limits().max_frames_per_commit(), config.store().checkpoint_every_frames(),
                             std::chrono::milliseconds(config.store().state_save_interval_ms()),
                             config.limits().max_image_pixels()},
               std::chrono::seconds(config.limits().idle_unload_s()), config.limits(), &watch_hub),
      scratch(std::move(scratch_dir)),
      shared_store_(config.store().has_postgresql() || storage::IsPostgresUri(config.db())),
      control([this] {
        registry.UnloadIdle();
        EndIdleStreams();
        EndIdleTransfers();
        EndWatchesOfMapsWrittenElsewhere();
      }) {}

ServiceContext::~ServiceContext() = default;

grpc::Status ServiceContext::Reply(const absl::Status& status) const {
  if (status.ok()) return grpc::Status::OK;
  std::string message(status.message());
  std::error_code ec;
  const std::string db = config.db(), absolute_db = fs::absolute(db, ec).string();
  // Longest first, so that a path inside another is replaced as part of it.
  for (const auto& [path, name] : {std::pair<std::string, const char*>{scratch.path(), "the server's scratch folder"},
                                   {absolute_db, "the map database"},
                                   {db, "the map database"}}) {
    if (!path.empty() && path != ":memory:") message = absl::StrReplaceAll(message, {{path, name}});
  }
  static constexpr size_t kMaxMessage = 1024;
  if (message.size() > kMaxMessage) message = absl::StrCat(message.substr(0, kMaxMessage), "...");
  absl::Status scrubbed(status.code(), message);
  // The details (a FieldError's BadRequest) hold no server paths: their descriptions are
  // written from the request alone.
  status.ForEachPayload(
      [&scrubbed](absl::string_view type_url, const absl::Cord& payload) { scrubbed.SetPayload(type_url, payload); });
  return ToGrpcStatus(scrubbed);
}

absl::StatusOr<ServiceContext::MapReservation> ServiceContext::ReserveAnotherMap() {
  // Held across the count, so that two reservations see each other.
  MutexLock lock(&maps_mu_);
  RATSLAM_ASSIGN_OR_RETURN(const std::vector<storage::MapInfo> maps, store->ListMaps());
  if (maps.size() + maps_being_made_ >= config.limits().max_maps()) {
    return absl::ResourceExhaustedError(
        absl::StrCat("the server has its limit of ", config.limits().max_maps(), " maps"));
  }
  ++maps_being_made_;
  return MapReservation(this);
}

ServiceContext::MapReservation::~MapReservation() {
  if (context_ == nullptr) return;
  MutexLock lock(&context_->maps_mu_);
  --context_->maps_being_made_;
}

absl::StatusOr<OpenedMapSession> ServiceContext::OpenSession(const v1::OpenSession& open, Access access,
                                                             std::shared_ptr<SessionSink> sink, bool forwarded) {
  const bool mapping = open.mode() == v1::OpenSession::MODE_MAPPING;
  RATSLAM_RETURN_IF_ERROR(storage::ValidateMapName(open.map()));
  absl::StatusOr<storage::MapInfo> info = store->GetMap(open.map());
  if (absl::IsNotFound(info.status()) && open.create_if_missing() && mapping) {
    RATSLAM_ASSIGN_OR_RETURN(const MapReservation room, ReserveAnotherMap());
    info = store->CreateMap(open.map(), config.default_options());
  }
  RATSLAM_RETURN_IF_ERROR(info.status());
  // A new map goes to a less busy server only when this one can forward to it.
  absl::StatusOr<std::shared_ptr<MapWorker>> acquired =
      registry.Acquire(open.map(), /*place=*/!forwarded && cluster_key_ != nullptr);
  if (!acquired.ok()) {
    const std::optional<std::string> owner = storage::OwnerAddress(acquired.status());
    if (!owner) return acquired.status();
    if (forwarded) {
      return absl::UnavailableError(absl::StrCat("map '", open.map(),
                                                 "' is written by another server than the one that forwarded this "
                                                 "stream (it moved meanwhile); reconnect and resume"));
    }
    RATSLAM_RETURN_IF_ERROR(CanForward(open.map(), *owner));
    return OpenedMapSession{nullptr, nullptr, *owner};
  }
  std::shared_ptr<MapWorker> worker = std::move(*acquired);
  absl::StatusOr<storage::OpenedSession> opened = store->OpenSession(
      open.map(), open.client_name(), mapping ? storage::SessionMode::kMapping : storage::SessionMode::kLocalization,
      open.resume(), access == Access::kWrite);
  if (!opened.ok()) {
    worker.reset();  // before Release (see MapRegistry::Release)
    registry.Release(open.map());
    return opened.status();
  }
  auto session = std::make_shared<WorkerSession>();
  session->opened = std::move(*opened);
  session->sink = std::move(sink);
  return OpenedMapSession{std::move(session), std::move(worker), {}};
}

void ServiceContext::OnMap(std::string map, std::function<absl::Status(MapWorker&)> work,
                           std::function<void(const absl::Status&)> done,
                           std::function<void(const std::string& owner)> elsewhere, bool forwarded) {
  if (absl::Status s = storage::ValidateMapName(map); !s.ok()) return done(s);
  control.Post([this, map = std::move(map), work = std::move(work), done = std::move(done),
                elsewhere = std::move(elsewhere), forwarded] {
    absl::StatusOr<std::shared_ptr<MapWorker>> worker =
        registry.Acquire(map, /*place=*/!forwarded && cluster_key_ != nullptr);
    if (!worker.ok()) {
      if (const std::optional<std::string> owner = storage::OwnerAddress(worker.status())) {
        if (elsewhere && !forwarded) {
          if (absl::Status s = CanForward(map, *owner); !s.ok()) return done(s);
          elsewhere(*owner);
        } else {
          done(absl::UnavailableError(absl::StrCat("map '", map, "' is written by the server at ", *owner,
                                                   forwarded ? " (it moved while this call was forwarded)" : "",
                                                   "; try again, or call that server")));
        }
        return;
      }
      done(worker.status());
      return;
    }
    (*worker)->Post([this, work, done](MapWorker& w) {
      const absl::Status status = work(w);
      // Released before the reply: a client told the read is done may delete or replace
      // the map at once.
      registry.Release(w.name());
      done(status);
    });
  });
}

void ServiceContext::Advertise(const std::string& address) {
  {
    MutexLock lock(&advertised_mu_);
    advertised_ = address;
  }
  store->Advertise(address);
}

void ServiceContext::ListenerStarted() {
  MutexLock lock(&advertised_mu_);
  listening_since_ = std::chrono::system_clock::now();
}

void ServiceContext::SetClusterKey(std::shared_ptr<const ClusterKey> key) {
  cluster_key_ = std::move(key);
  if (cluster_key_ != nullptr) token_policy_ = cluster_key_->TokenPolicy(tokens);
}

std::string ServiceContext::WriterElsewhere(const std::string& map) {
  if (!shared_store_) return "";
  if (std::shared_ptr<MapWorker> worker = registry.Find(map); worker != nullptr && !worker->lost()) return "";
  absl::StatusOr<storage::MapInfo> info = store->GetMap(map);
  if (!info.ok()) return "";  // the call that follows says why
  MutexLock lock(&advertised_mu_);
  return info->writer_address == advertised_ ? "" : info->writer_address;
}

void ServiceContext::EndWatchesOfMapsWrittenElsewhere() {
  if (!shared_store_) return;
  std::vector<std::pair<std::string, std::shared_ptr<MapWatchers>>> watched = watch_hub.Watched();
  std::erase_if(watched, [this](const auto& entry) {
    const std::shared_ptr<MapWorker> worker = registry.Find(entry.first);
    return worker != nullptr && !worker->lost();  // written here: its worker publishes
  });
  if (watched.empty()) return;
  absl::StatusOr<std::vector<storage::MapInfo>> maps = store->ListMaps();  // one query for all of them
  if (!maps.ok()) return;                                                  // the next tick tries again
  std::string advertised;
  {
    MutexLock lock(&advertised_mu_);
    advertised = advertised_;
  }
  for (const auto& [map, map_watchers] : watched) {
    const std::string& name = map;  // clang before 16 cannot capture a structured binding
    auto it = std::find_if(maps->begin(), maps->end(), [&name](const storage::MapInfo& m) { return m.name == name; });
    if (it == maps->end() || it->writer_address.empty() || it->writer_address == advertised) continue;
    spdlog::info("map '{}' is written by the server at {} now: its watches here end, to follow it there", ForLog(map),
                 it->writer_address);
    map_watchers->EndAll(absl::UnavailableError(absl::StrCat("map '", map, "' is written by the server at ",
                                                             it->writer_address, " now; watch it again to follow it")));
  }
}

std::shared_ptr<grpc::Channel> ServiceContext::ChannelTo(const std::string& owner) {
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
    channel = grpc::CreateCustomChannel(owner, forward_credentials, args);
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

absl::Status ServiceContext::CanForward(const std::string& map, const std::string& owner) const {
  if (cluster_key_ == nullptr) {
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

ServiceContext::ForwardedCall ServiceContext::ForwardedContext(const std::string& owner, Access access,
                                                               const std::string& host,
                                                               std::chrono::system_clock::time_point deadline,
                                                               bool streaming) const {
  RATSLAM_CHECK(cluster_key_ != nullptr);  // CanForward first
  ForwardedCall forwarded;
  forwarded.context = std::make_shared<grpc::ClientContext>();
  SignedCall signed_call = cluster_key_->SignCall(owner, access, host, token_policy_);
  forwarded.context->AddMetadata(kPeerCallMetadata, signed_call.value);
  forwarded.nonce = std::move(signed_call.nonce);
  if (!streaming) {
    deadline = std::min(
        deadline, std::chrono::system_clock::now() + std::chrono::seconds(config.limits().forwarded_call_timeout_s()));
  }
  forwarded.context->set_deadline(deadline);
  return forwarded;
}

ServiceContext::Proven ServiceContext::AnsweredBy(const std::string& owner, const std::string& nonce) const {
  return [key = cluster_key_, owner, nonce](const grpc::ClientContext& client) {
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

grpc::Status ServiceContext::ProvenAnswer(const grpc::ClientContext& client, const Proven& proven,
                                          const std::string& owner, const grpc::Status& status) {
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

grpc::Status ServiceContext::Authorize(grpc::CallbackServerContext* call, Access needed, Access* granted,
                                       std::optional<PeerCall>* peer_out) const {
  if (peer_out != nullptr) peer_out->reset();
  auto signed_call = call->client_metadata().find(kPeerCallMetadata);
  std::optional<absl::Status> not_peer;  // why a signed call is not taken as a peer's
  if (signed_call != call->client_metadata().end()) {
    if (cluster_key_ == nullptr) {
      not_peer = absl::UnauthenticatedError("this server has no cluster_key_file");
    } else {
      std::string self;
      std::chrono::system_clock::time_point since;
      {
        MutexLock lock(&advertised_mu_);
        self = advertised_;
        since = listening_since_;
      }
      absl::StatusOr<PeerCall> peer =
          cluster_key_->VerifyCall(absl::string_view(signed_call->second.data(), signed_call->second.size()), self,
                                   token_policy_, std::chrono::system_clock::now(), since);
      if (peer.ok()) {
        if (absl::Status first = cluster_key_->FirstUse(peer->nonce); !first.ok()) return ToGrpcStatus(first);
        call->AddInitialMetadata(kPeerProofMetadata, cluster_key_->Prove(peer->nonce, self));
        if (granted != nullptr) *granted = peer->access;
        if (needed == Access::kWrite && peer->access != Access::kWrite) {
          return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                              "this token may only read; this call needs the read-write token");
        }
        if (peer_out != nullptr) *peer_out = *std::move(peer);
        return grpc::Status::OK;
      }
      not_peer = peer.status();
    }
  }
  grpc::Status status = server::Authorize(tokens, *call, needed, granted);
  if (!status.ok() && not_peer) {
    return grpc::Status(
        status.error_code(),
        absl::StrCat(status.error_message(),
                     " (the call came signed as forwarded by another server, and the signature does not "
                     "hold here: ",
                     not_peer->message(), ")"));
  }
  return status;
}

absl::Status ServiceContext::AcquireSession(const std::string& host) {
  MutexLock lock(&sessions_mu_);
  const uint32_t max = config.limits().max_sessions();
  const uint32_t per_host = config.limits().max_sessions_per_host();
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

void ServiceContext::ReleaseSession(const std::string& host) {
  MutexLock lock(&sessions_mu_);
  RATSLAM_CHECK(sessions_ > 0);  // a ReleaseSession without its AcquireSession
  --sessions_;
  if (auto it = host_sessions_.find(host); it != host_sessions_.end() && --it->second <= 0) host_sessions_.erase(it);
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

std::string ServiceContext::ClientHost(const grpc::CallbackServerContext& call, const std::optional<PeerCall>& peer) {
  if (peer) return peer->host;
  if (IsInProcessCall(call)) {
    auto it = call.client_metadata().find(kHttpPeerMetadata);
    if (it != call.client_metadata().end()) {
      return absl::StrCat("http:", absl::string_view(it->second.data(), it->second.size()));
    }
  }
  return PeerHost(call.peer());
}

absl::StatusOr<WatcherPlace> ServiceContext::AcquireWatcher(const grpc::CallbackServerContext& call,
                                                            const std::string& host) {
  const ServerConfig::Limits& limits = config.limits();
  const bool viewer = IsInProcessCall(call);
  MutexLock lock(&watchers_mu_);
  if (watchers_ >= limits.max_watchers()) {
    return absl::ResourceExhaustedError(absl::StrCat("the server is busy with ", limits.max_watchers(),
                                                     " watchers (limits.max_watchers); try again later"));
  }
  if (viewer && viewer_watchers_ >= limits.max_watchers() / 2) {
    return absl::ResourceExhaustedError(absl::StrCat("the viewer has ", viewer_watchers_,
                                                     " maps watched, half of limits.max_watchers (the rest are "
                                                     "kept for gRPC clients); try again later"));
  }
  auto it = host_watchers_.find(host);
  if (it != host_watchers_.end() && it->second >= limits.max_watchers_per_host()) {
    return absl::ResourceExhaustedError(absl::StrCat("this host has its limit of ", limits.max_watchers_per_host(),
                                                     " watches open (limits.max_watchers_per_host)"));
  }
  ++host_watchers_[host];
  ++watchers_;
  if (viewer) ++viewer_watchers_;
  WatcherPlace place;
  place.context_ = this;
  place.host_ = host;
  place.viewer_ = viewer;
  return place;
}

void ServiceContext::ReleaseWatcher(const std::string& host, bool viewer) {
  MutexLock lock(&watchers_mu_);
  RATSLAM_CHECK(watchers_ > 0);  // a place given back twice
  --watchers_;
  if (viewer) --viewer_watchers_;
  if (auto it = host_watchers_.find(host); it != host_watchers_.end() && --it->second == 0) host_watchers_.erase(it);
}

WatcherPlace& WatcherPlace::operator=(WatcherPlace&& other) noexcept {
  if (this != &other) {
    Release();
    context_ = std::exchange(other.context_, nullptr);
    host_ = std::move(other.host_);
    viewer_ = other.viewer_;
  }
  return *this;
}

void WatcherPlace::Release() {
  if (context_ != nullptr) std::exchange(context_, nullptr)->ReleaseWatcher(host_, viewer_);
}

void ServiceContext::AddStream(const std::shared_ptr<OpenStream>& stream) {
  MutexLock lock(&streams_mu_);
  streams_.insert(stream);
}

void ServiceContext::RemoveStream(const std::shared_ptr<OpenStream>& stream) {
  MutexLock lock(&streams_mu_);
  streams_.erase(stream);
  streams_cv_.SignalAll();
}

void ServiceContext::EndIdleStreams() {
  const uint32_t timeout_s = config.limits().session_idle_timeout_s();
  if (timeout_s == 0) return;
  std::vector<std::shared_ptr<OpenStream>> streams;
  {
    // Copied out: ending a stream must not hold this lock (its reactor may remove it).
    MutexLock lock(&streams_mu_);
    streams.assign(streams_.begin(), streams_.end());
  }
  const auto deadline = std::chrono::steady_clock::now() - std::chrono::seconds(timeout_s);
  for (const auto& stream : streams) stream->EndIfIdleSince(deadline, timeout_s);
}

void ServiceContext::BeginDrain() {
  draining = true;
  // The maps' leases pass to the other servers as their sessions end, not at exit.
  registry.BeginDrain();
  std::vector<std::shared_ptr<OpenStream>> streams;
  {
    MutexLock lock(&streams_mu_);
    streams.assign(streams_.begin(), streams_.end());
  }
  for (const auto& stream : streams) stream->Drain();
  // After the streams were told: with the database unreachable this waits for its timeout.
  if (absl::Status s = store->Withdraw(); !s.ok()) {
    spdlog::warn(
        "could not withdraw from the shared store, so other servers may still place maps here until this "
        "one is gone: {}",
        ForLog(s));
  }
}

bool ServiceContext::WaitForStreams(std::chrono::steady_clock::time_point deadline) {
  MutexLock lock(&streams_mu_);
  while (!streams_.empty()) {
    const auto now = std::chrono::steady_clock::now();
    if (now >= deadline) return false;
    streams_cv_.WaitWithTimeout(&streams_mu_, absl::FromChrono(deadline - now));
  }
  return true;
}

void ServiceContext::AddTransfer(grpc::CallbackServerContext* call) {
  MutexLock lock(&transfers_mu_);
  transfers_[call] = Transfer{.last = std::chrono::steady_clock::now(), .cancelling = std::nullopt};
}

void ServiceContext::TouchTransfer(grpc::CallbackServerContext* call) {
  MutexLock lock(&transfers_mu_);
  if (auto it = transfers_.find(call); it != transfers_.end()) it->second.last = std::chrono::steady_clock::now();
}

void ServiceContext::RemoveTransfer(grpc::CallbackServerContext* call) {
  MutexLock lock(&transfers_mu_);
  for (;;) {
    auto it = transfers_.find(call);
    if (it == transfers_.end()) return;
    // The reactor goes after this returns: not while another thread's TryCancel uses it.
    if (!it->second.cancelling || *it->second.cancelling == std::this_thread::get_id()) {
      transfers_.erase(it);
      transfers_cv_.SignalAll();  // for WaitForTransfers
      return;
    }
    transfers_cv_.Wait(&transfers_mu_);
  }
}

bool ServiceContext::WaitForTransfers(std::chrono::steady_clock::time_point deadline) {
  MutexLock lock(&transfers_mu_);
  while (!transfers_.empty()) {
    const auto now = std::chrono::steady_clock::now();
    if (now >= deadline) return false;
    transfers_cv_.WaitWithTimeout(&transfers_mu_, absl::FromChrono(deadline - now));
  }
  return true;
}

void ServiceContext::EndIdleTransfers() {
  const uint32_t timeout_s = config.limits().session_idle_timeout_s();
  if (timeout_s == 0) return;
  const auto deadline = std::chrono::steady_clock::now() - std::chrono::seconds(timeout_s);
  std::vector<grpc::CallbackServerContext*> idle;
  {
    MutexLock lock(&transfers_mu_);
    for (auto& [call, transfer] : transfers_) {
      if (transfer.last < deadline && !transfer.cancelling) {
        transfer.cancelling = std::this_thread::get_id();
        idle.push_back(call);
      }
    }
  }
  for (grpc::CallbackServerContext* call : idle) {
    {
      // An earlier cancel's reactions, run inline here, may have removed this one (and its
      // address may be a new call's now, which nobody marked).
      MutexLock lock(&transfers_mu_);
      auto it = transfers_.find(call);
      if (it == transfers_.end() || it->second.cancelling != std::this_thread::get_id()) continue;
    }
    spdlog::info("cancelled a map transfer idle for {} s", timeout_s);
    call->TryCancel();  // no lock held: its reactions may run here, RemoveTransfer among them
  }
  MutexLock lock(&transfers_mu_);
  for (grpc::CallbackServerContext* call : idle) {
    // Still there unless removed inline; a new call at the same address was never marked.
    if (auto it = transfers_.find(call); it != transfers_.end()) it->second.cancelling.reset();
  }
  transfers_cv_.SignalAll();
}

}  // namespace ratslam::server
