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

ServiceContext::ServiceContext(const v1::ServerConfig& server_config, std::unique_ptr<storage::MapStore> map_store,
                               AccessTokens access_tokens, ScratchDir scratch_dir)
    : config(server_config),
      store(std::move(map_store)),
      tokens(std::move(access_tokens)),
      registry(*store,
               WorkerOptions{config.limits().max_frames_per_commit(), config.store().checkpoint_every_frames(),
                             std::chrono::milliseconds(config.store().state_save_interval_ms()),
                             config.limits().max_image_pixels(), &metrics},
               std::chrono::seconds(config.limits().idle_unload_s()), config.limits(), &watch_hub),
      scratch(std::move(scratch_dir)),
      limits(config.limits()),
      streams(config.limits().session_idle_timeout_s()),
      transfers(config.limits().session_idle_timeout_s()),
      forwarder(config.limits().forwarded_call_timeout_s()),
      shared_store_(config.store().has_postgresql() || storage::IsPostgresUri(config.db())),
      control([this] {
        registry.UnloadIdle();
        streams.EndIdle();
        transfers.EndIdle();
        EndWatchesOfMapsWrittenElsewhere();
      }) {
  metrics.AddGauge("ratslam_open_sessions", "Sessions opening or open on this server.",
                   [this] { return static_cast<double>(limits.sessions()); });
  metrics.AddGauge("ratslam_loaded_maps", "Maps loaded (a worker each).",
                   [this] { return static_cast<double>(registry.loaded()); });
  metrics.AddGauge("ratslam_watchers", "WatchMap streams and the viewer's event streams open.",
                   [this] { return static_cast<double>(limits.watchers()); });
}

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
  metrics.CountRefusal(grpc::Status(static_cast<grpc::StatusCode>(status.code()), ""));
  // The details (a FieldError's BadRequest) hold no server paths: their descriptions are
  // written from the request alone.
  status.ForEachPayload(
      [&scrubbed](absl::string_view type_url, const absl::Cord& payload) { scrubbed.SetPayload(type_url, payload); });
  return ToGrpcStatus(scrubbed);
}

absl::StatusOr<OpenedMapSession> ServiceContext::OpenSession(const v1::OpenSession& open, Access access,
                                                             std::shared_ptr<SessionSink> sink, bool forwarded) {
  const bool mapping = open.mode() == v1::OpenSession::MODE_MAPPING;
  RATSLAM_RETURN_IF_ERROR(storage::ValidateMapName(open.map()));
  absl::StatusOr<storage::MapInfo> info = store->GetMap(open.map());
  if (absl::IsNotFound(info.status()) && open.create_if_missing() && mapping) {
    RATSLAM_ASSIGN_OR_RETURN(const CallLimits::MapReservation room, limits.ReserveAnotherMap(*store));
    info = store->CreateMap(open.map(), config.default_options());
  }
  RATSLAM_RETURN_IF_ERROR(info.status());
  // A new map goes to a less busy server only when this one can forward to it.
  absl::StatusOr<std::shared_ptr<MapWorker>> acquired =
      registry.Acquire(open.map(), /*place=*/!forwarded && forwarder.has_cluster_key());
  if (!acquired.ok()) {
    const std::optional<std::string> owner = storage::OwnerAddress(acquired.status());
    if (!owner) return acquired.status();
    if (forwarded) {
      return absl::UnavailableError(absl::StrCat("map '", open.map(),
                                                 "' is written by another server than the one that forwarded this "
                                                 "stream (it moved meanwhile); reconnect and resume"));
    }
    RATSLAM_RETURN_IF_ERROR(forwarder.CanForward(open.map(), *owner));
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
        registry.Acquire(map, /*place=*/!forwarded && forwarder.has_cluster_key());
    if (!worker.ok()) {
      if (const std::optional<std::string> owner = storage::OwnerAddress(worker.status())) {
        if (elsewhere && !forwarded) {
          if (absl::Status s = forwarder.CanForward(map, *owner); !s.ok()) return done(s);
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
  forwarder.Advertise(address);
  store->Advertise(address);
}

std::string ServiceContext::WriterElsewhere(const std::string& map) {
  if (!shared_store_) return "";
  if (std::shared_ptr<MapWorker> worker = registry.Find(map); worker != nullptr && !worker->lost()) return "";
  absl::StatusOr<storage::MapInfo> info = store->GetMap(map);
  if (!info.ok()) return "";  // the call that follows says why
  return info->writer_address == forwarder.advertised() ? "" : info->writer_address;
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
  const std::string advertised = forwarder.advertised();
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

grpc::Status ServiceContext::Authorize(grpc::CallbackServerContext* call, Access needed, Access* granted,
                                       std::optional<PeerCall>* peer) const {
  grpc::Status status = AuthorizeUncounted(call, needed, granted, peer);
  metrics.CountRefusal(status);
  return status;
}

grpc::Status ServiceContext::AuthorizeUncounted(grpc::CallbackServerContext* call, Access needed, Access* granted,
                                                std::optional<PeerCall>* peer_out) const {
  if (peer_out != nullptr) peer_out->reset();
  auto signed_call = call->client_metadata().find(kPeerCallMetadata);
  std::optional<absl::Status> not_peer;  // why a signed call is not taken as a peer's
  if (signed_call != call->client_metadata().end()) {
    absl::StatusOr<PeerCall> peer =
        forwarder.Verify(absl::string_view(signed_call->second.data(), signed_call->second.size()));
    if (peer.ok()) {
      if (absl::Status accepted = forwarder.Accept(call, *peer); !accepted.ok()) return ToGrpcStatus(accepted);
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

void ServiceContext::BeginDrain() {
  draining = true;
  // The maps' leases pass to the other servers as their sessions end, not at exit.
  registry.BeginDrain();
  streams.DrainAll();
  // After the streams were told: with the database unreachable this waits for its timeout.
  if (absl::Status s = store->Withdraw(); !s.ok()) {
    spdlog::warn(
        "could not withdraw from the shared store, so other servers may still place maps here until this "
        "one is gone: {}",
        ForLog(s));
  }
}

}  // namespace ratslam::server
