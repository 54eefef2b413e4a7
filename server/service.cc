#include "server/service.h"

#include <algorithm>
#include <deque>
#include <future>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_replace.h"
#include "core/options.h"
#include "server/frames.h"
#include "server/reactor.h"
#include "server/status.h"
#include "storage/file_digest.h"
#include "spdlog/spdlog.h"

namespace ratslam::server {
namespace {

namespace fs = std::filesystem;

// Compares without stopping at the first difference, so that the time taken says nothing
// about how much of a guess was right.
bool ConstantTimeEquals(const std::string& a, const std::string& b) {
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  const size_t n = std::max(a.size(), b.size());
  for (size_t i = 0; i < n; ++i) {
    const unsigned char x = i < a.size() ? static_cast<unsigned char>(a[i]) : 0;
    const unsigned char y = i < b.size() ? static_cast<unsigned char>(b[i]) : 0;
    diff |= static_cast<unsigned char>(x ^ y);
  }
  return diff == 0;
}

void FillMapInfo(const storage::MapInfo& info, int open_sessions, v1::MapInfo* out) {
  out->set_name(info.name);
  out->set_created_at(info.created_at);
  out->set_updated_at(info.updated_at);
  *out->mutable_options() = info.options;
  out->set_open_sessions(static_cast<uint32_t>(open_sessions));
}

}  // namespace

// ---------------------------------------------------------------------------------------
// The context

ServiceContext::ServiceContext(const v1::ServerConfig& server_config, std::unique_ptr<storage::MapStore> map_store,
                               AccessTokens access_tokens, ScratchDir scratch_dir)
    : config(server_config),
      store(std::move(map_store)),
      tokens(std::move(access_tokens)),
      registry(*store,
               WorkerOptions{config.limits().max_frames_per_commit(), config.store().checkpoint_every_frames(),
                             config.limits().max_image_pixels()},
               std::chrono::seconds(config.limits().idle_unload_s()), config.limits()),
      scratch(std::move(scratch_dir)),
      control([this] {
        registry.UnloadIdle();
        EndIdleStreams();
        EndIdleTransfers();
      }) {}

void ServiceContext::AddTransfer(grpc::CallbackServerContext* call) {
  std::lock_guard lock(transfers_mu_);
  transfers_[call] = std::chrono::steady_clock::now();
}

void ServiceContext::TouchTransfer(grpc::CallbackServerContext* call) {
  std::lock_guard lock(transfers_mu_);
  if (auto it = transfers_.find(call); it != transfers_.end()) it->second = std::chrono::steady_clock::now();
}

void ServiceContext::RemoveTransfer(grpc::CallbackServerContext* call) {
  std::lock_guard lock(transfers_mu_);
  transfers_.erase(call);
}

void ServiceContext::EndIdleTransfers() {
  const uint32_t timeout_s = config.limits().session_idle_timeout_s();
  if (timeout_s == 0) return;
  const auto deadline = std::chrono::steady_clock::now() - std::chrono::seconds(timeout_s);
  std::lock_guard lock(transfers_mu_);
  std::vector<grpc::CallbackServerContext*> idle;
  for (const auto& [call, last] : transfers_) {
    if (last < deadline) idle.push_back(call);
  }
  for (grpc::CallbackServerContext* call : idle) {
    if (transfers_.erase(call) == 0) continue;  // done meanwhile
    spdlog::info("cancelled a map transfer idle for {} s", timeout_s);
    call->TryCancel();
  }
}

grpc::Status ServiceContext::Reply(const absl::Status& status) const {
  if (status.ok()) return grpc::Status::OK;
  std::string message(status.message());
  std::error_code ec;
  const std::string db = config.db(), absolute_db = fs::absolute(db, ec).string();
  // Longest first, so that a path inside another is replaced as part of it.
  for (const auto& [path, name] : {std::pair<std::string, const char*>{scratch.path(), "the server's scratch folder"},
                                   {absolute_db, "the map database"}, {db, "the map database"}}) {
    if (!path.empty() && path != ":memory:") message = absl::StrReplaceAll(message, {{path, name}});
  }
  static constexpr size_t kMaxMessage = 1024;
  if (message.size() > kMaxMessage) message = absl::StrCat(message.substr(0, kMaxMessage), "...");
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), message);
}

ServiceContext::~ServiceContext() = default;

grpc::Status ServiceContext::Authorize(const grpc::CallbackServerContext& call, Access needed,
                                       Access* granted) const {
  if (granted != nullptr) *granted = Access::kWrite;
  if (tokens.read_write.empty()) return grpc::Status::OK;
  const auto& metadata = call.client_metadata();
  auto it = metadata.find("authorization");
  static const std::string kBearer = "Bearer ";
  if (it == metadata.end()) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "this server needs an access token (authorization: Bearer ...)");
  }
  const std::string value(it->second.data(), it->second.size());
  const std::string presented = value.compare(0, kBearer.size(), kBearer) == 0 ? value.substr(kBearer.size()) : "";
  // Both comparisons always run, so the time taken says nothing about which token it was.
  const bool read_write = ConstantTimeEquals(presented, tokens.read_write);
  const bool read_only = !tokens.read_only.empty() && ConstantTimeEquals(presented, tokens.read_only);
  if (presented.empty() || (!read_write && !read_only)) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "the access token is not valid");
  }
  if (!read_write && needed == Access::kWrite) {
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                        "this token may only read (stats, localisation, export); this call needs the read-write token");
  }
  if (granted != nullptr) *granted = read_write ? Access::kWrite : Access::kRead;
  return grpc::Status::OK;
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

// ---------------------------------------------------------------------------------------
// Streams

class StreamReactor;

// The stream as its map worker and the server see it: outlives the reactor, and forwards
// to it only while it exists.
class StreamLink final : public SessionSink {
 public:
  explicit StreamLink(StreamReactor* reactor) : reactor_(reactor) {}
  void OnResponse(v1::StreamResponse response) override;
  void OnEnded(const absl::Status& status) override;
  // Ends the stream after its queued frames (server shutdown).
  void Drain();
  // Ends the stream when nothing came from its client since `deadline`.
  void EndIfIdleSince(std::chrono::steady_clock::time_point deadline, uint32_t timeout_s);
  void Detach() {
    std::lock_guard lock(mu);
    reactor_ = nullptr;
  }

  // Guards the reactor's state; recursive because gRPC may run a reaction inline.
  std::recursive_mutex mu;

 private:
  StreamReactor* reactor_;
};

class StreamReactor final : public HandingOff<grpc::ServerBidiReactor<v1::StreamRequest, v1::StreamResponse>> {
 public:
  StreamReactor(ServiceContext& context, grpc::CallbackServerContext* call)
      : context_(context),
        call_(call),
        link_(std::make_shared<StreamLink>(this)),
        depth_(context.config.limits().queue_depth()),
        host_(PeerHost(call->peer())) {
    std::lock_guard lock(link_->mu);
    if (grpc::Status auth = context_.Authorize(*call, Access::kRead, &access_); !auth.ok()) {
      finished_ = true;
      Finish(auth);
      return;
    }
    context_.AddStream(link_);
    StartReadLocked();
  }

  void OnReadDone(bool ok) override {
    ReadTookOver();
    std::lock_guard lock(link_->mu);
    reading_ = false;
    last_heard_ = std::chrono::steady_clock::now();
    if (!ok) {
      // The client has sent everything, or is gone (then the call is cancelled, now or
      // soon: OnCancel marks the session abandoned if it comes later).
      half_closed_ = true;
      const bool gone = call_->IsCancelled();
      if (session_) {
        if (gone) session_->abandoned = true;
        CloseSessionLocked(gone ? absl::CancelledError("the client went away") : absl::OkStatus(), !gone);
      } else if (!opening_) {
        EndLocked(gone ? absl::CancelledError("the client went away") : absl::OkStatus());
      }
      return;
    }
    if (!session_) {
      if (!request_.has_open()) {
        EndLocked(absl::InvalidArgumentError("the first message of a stream must be `open`"));
        return;
      }
      Open(request_.open());
      return;
    }
    if (closing_) return;
    if (!request_.has_frame()) {
      CloseSessionLocked(absl::InvalidArgumentError(request_.has_open() ? "the session is already open"
                                                                        : "a request must carry `open` or `frame`"),
                         false);
      return;
    }
    const v1::Frame& frame = request_.frame();
    if (last_seq_ && frame.seq() <= *last_seq_) {
      CloseSessionLocked(absl::InvalidArgumentError(absl::StrCat("frame seq ", frame.seq(), " is not after ", *last_seq_,
                                                                 "; seq must increase")),
                         false);
      return;
    }
    if (absl::Status s = CheckFrame(frame, context_.config.limits().max_image_pixels()); !s.ok()) {
      CloseSessionLocked(s, false);
      return;
    }
    last_seq_ = frame.seq();
    ++in_flight_;
    worker_->Submit(session_, std::move(*request_.mutable_frame()));
    MaybeReadLocked();  // or not: flow control until replies drain
  }

  void OnWriteDone(bool ok) override {
    WriteTookOver();
    std::lock_guard lock(link_->mu);
    writing_ = false;
    if (!outbox_.empty()) outbox_.pop_front();
    if (!ok) {
      // The client is gone: nothing more can be delivered.
      outbox_.clear();
      client_gone_ = true;
      if (session_) session_->abandoned = true;
      if (session_ && !closing_) CloseSessionLocked(absl::CancelledError("the client went away"), false);
    }
    WriteNextLocked();
    MaybeReadLocked();
  }

  void OnCancel() override {
    std::lock_guard lock(link_->mu);
    client_gone_ = true;
    outbox_.clear();
    if (session_) session_->abandoned = true;
    if (session_ && !closing_) CloseSessionLocked(absl::CancelledError("the client went away"), false);
    if (!session_ && !opening_) EndLocked(absl::CancelledError("cancelled"));
  }

  void OnDone() override {
    DoneTookOver();
    link_->Detach();
    context_.RemoveStream(link_);
    delete this;
  }

  // From the map worker (through the link), with link_->mu held.
  void Deliver(v1::StreamResponse response) {
    if (response.has_pose()) --in_flight_;
    const bool opened = response.has_opened();
    if (!client_gone_) outbox_.push_back(std::move(response));
    WriteNextLocked();
    if (opened) {
      StartReadLocked();
    } else {
      MaybeReadLocked();
    }
  }

  void Ended(const absl::Status& status) {
    const std::string name = worker_ ? worker_->name() : std::string();
    session_.reset();
    worker_.reset();  // before Release: unloading must find the registry's reference the last
    if (!name.empty()) context_.registry.Release(name);
    context_.ReleaseSession(host_);
    EndLocked(status);
  }

  void EndIfIdleSince(std::chrono::steady_clock::time_point deadline, uint32_t timeout_s) {
    if (last_heard_ > deadline || in_flight_ > 0 || opening_) return;
    const absl::Status idle = absl::DeadlineExceededError(
        absl::StrCat("no frame for ", timeout_s, " s (limits.session_idle_timeout_s); the session is closed with its "
                     "state saved: open it again with resume"));
    if (session_ && !closing_) {
      CloseSessionLocked(idle, true);
    } else if (!session_ && !final_status_) {
      EndLocked(idle);
    }
    // A client that does not read leaves a write outstanding, and the call could not
    // finish behind it.
    if (writing_) call_->TryCancel();
  }

  void Drain() {
    if (session_ && !closing_) {
      CloseSessionLocked(absl::UnavailableError("the server is shutting down; reconnect to another or later"), true);
    } else if (!session_ && !opening_) {
      EndLocked(absl::UnavailableError("the server is shutting down"));
    }
  }

 private:
  void StartReadLocked() {
    if (reading_ || half_closed_ || closing_ || final_status_ || client_gone_ || opening_) return;
    reading_ = true;
    StartRead(&request_);
  }

  // Reads the next frame unless `depth_` frames are queued or answered but not yet written:
  // a client that does not read its replies stops being read, instead of having them
  // pile up here.
  void MaybeReadLocked() {
    if (session_ && in_flight_ + outbox_.size() < depth_) StartReadLocked();
  }

  void WriteNextLocked() {
    if (writing_ || finished_) return;
    if (!outbox_.empty()) {
      writing_ = true;
      StartWrite(&outbox_.front());
      return;
    }
    if (final_status_) {
      finished_ = true;
      Finish(context_.Reply(*final_status_));
    }
  }

  // The stream ends with `status` once every queued reply is written.
  void EndLocked(const absl::Status& status) {
    if (!final_status_) final_status_ = status;
    WriteNextLocked();
  }

  void CloseSessionLocked(const absl::Status& status, bool cleanly) {
    closing_ = true;
    worker_->Close(session_, status, cleanly);
  }

  void Open(const v1::OpenSession& open) {
    if (context_.draining) {
      EndLocked(absl::UnavailableError("the server is shutting down"));
      return;
    }
    if (open.mode() != v1::OpenSession::MODE_MAPPING && open.mode() != v1::OpenSession::MODE_LOCALIZATION) {
      EndLocked(absl::InvalidArgumentError("open.mode must be MODE_MAPPING or MODE_LOCALIZATION"));
      return;
    }
    if (open.mode() == v1::OpenSession::MODE_MAPPING && access_ != Access::kWrite) {
      EndLocked(absl::PermissionDeniedError(
          "this token may only read: open a MODE_LOCALIZATION session, or use the read-write token to map"));
      return;
    }
    if (absl::Status s = context_.AcquireSession(host_); !s.ok()) {
      EndLocked(s);
      return;
    }
    opening_ = true;
    std::shared_ptr<StreamLink> link = link_;
    context_.control.Post([this, link, open] {
      // On the control thread: may load the map from disk.
      auto result = OpenOnControl(open);
      std::lock_guard lock(link->mu);
      // (The reactor cannot be done before the stream ends, which needs opening_ cleared.)
      opening_ = false;
      if (!result.ok()) {
        spdlog::info("refused a session on map '{}' for '{}': {}", ForLog(open.map()), ForLog(open.client_name()),
                     ForLog(result.status()));
        context_.ReleaseSession(host_);
        EndLocked(result.status());
        return;
      }
      const std::optional<uint32_t> resumed_from = result->first->opened.session.resumed_from;
      spdlog::info("map '{}': session {} opened by '{}' ({}{})", open.map(), result->first->id(), ForLog(open.client_name()),
                   storage::SessionModeName(result->first->mode()),
                   resumed_from ? absl::StrCat(", resuming session ", *resumed_from) : "");
      session_ = std::move(result->first);
      worker_ = std::move(result->second);
      v1::StreamResponse opened;
      opened.mutable_opened()->set_session_id(session_->id());
      if (resumed_from) opened.mutable_opened()->set_resumed_from(*resumed_from);
      worker_->Attach(session_, std::move(opened));
      if (client_gone_ || half_closed_) {
        if (client_gone_ || call_->IsCancelled()) session_->abandoned = true;
        CloseSessionLocked(absl::CancelledError("the client went away"), !session_->abandoned);
      } else if (context_.draining) {
        Drain();
      }
    });
  }

  absl::StatusOr<std::pair<std::shared_ptr<WorkerSession>, std::shared_ptr<MapWorker>>> OpenOnControl(
      const v1::OpenSession& open) {
    const bool mapping = open.mode() == v1::OpenSession::MODE_MAPPING;
    if (absl::Status s = storage::ValidateMapName(open.map()); !s.ok()) return s;
    absl::StatusOr<storage::MapInfo> info = context_.store->GetMap(open.map());
    if (absl::IsNotFound(info.status()) && open.create_if_missing() && mapping) {
      absl::StatusOr<std::vector<storage::MapInfo>> maps = context_.store->ListMaps();
      if (!maps.ok()) return maps.status();
      if (maps->size() >= context_.config.limits().max_maps()) {
        return absl::ResourceExhaustedError(absl::StrCat("the server has its limit of ",
                                                         context_.config.limits().max_maps(), " maps"));
      }
      info = context_.store->CreateMap(open.map(), context_.config.default_options());
    }
    if (!info.ok()) return info.status();
    absl::StatusOr<std::shared_ptr<MapWorker>> worker = context_.registry.Acquire(open.map());
    if (!worker.ok()) return worker.status();
    absl::StatusOr<storage::OpenedSession> opened = context_.store->OpenSession(
        open.map(), open.client_name(), mapping ? storage::SessionMode::kMapping : storage::SessionMode::kLocalization,
        open.resume(), access_ == Access::kWrite);
    if (!opened.ok()) {
      worker->reset();
      context_.registry.Release(open.map());
      return opened.status();
    }
    auto session = std::make_shared<WorkerSession>();
    session->opened = std::move(*opened);
    session->sink = link_;
    return std::make_pair(std::move(session), std::move(*worker));
  }

  ServiceContext& context_;
  grpc::CallbackServerContext* const call_;
  const std::shared_ptr<StreamLink> link_;
  const uint32_t depth_;
  Access access_ = Access::kRead;  // what the stream's token allows
  const std::string host_;         // the client's, for limits.max_sessions_per_host

  // Guarded by link_->mu.
  v1::StreamRequest request_;
  std::deque<v1::StreamResponse> outbox_;
  std::shared_ptr<WorkerSession> session_;
  std::shared_ptr<MapWorker> worker_;
  std::optional<uint64_t> last_seq_;
  std::optional<absl::Status> final_status_;
  uint32_t in_flight_ = 0;
  std::chrono::steady_clock::time_point last_heard_ = std::chrono::steady_clock::now();
  bool reading_ = false, writing_ = false, finished_ = false;
  bool opening_ = false, half_closed_ = false, closing_ = false, client_gone_ = false;
};

void StreamLink::OnResponse(v1::StreamResponse response) {
  std::lock_guard lock(mu);
  if (reactor_ != nullptr) reactor_->Deliver(std::move(response));
}

void StreamLink::OnEnded(const absl::Status& status) {
  std::lock_guard lock(mu);
  if (reactor_ != nullptr) reactor_->Ended(status);
}

void StreamLink::Drain() {
  std::lock_guard lock(mu);
  if (reactor_ != nullptr) reactor_->Drain();
}

void StreamLink::EndIfIdleSince(std::chrono::steady_clock::time_point deadline, uint32_t timeout_s) {
  std::lock_guard lock(mu);
  if (reactor_ != nullptr) reactor_->EndIfIdleSince(deadline, timeout_s);
}

void ServiceContext::EndIdleStreams() {
  const uint32_t timeout_s = config.limits().session_idle_timeout_s();
  if (timeout_s == 0) return;
  std::vector<std::shared_ptr<StreamLink>> links;
  {
    // Copied out: a reactor takes its link's lock before this one.
    MutexLock lock(&streams_mu_);
    links.assign(streams_.begin(), streams_.end());
  }
  const auto deadline = std::chrono::steady_clock::now() - std::chrono::seconds(timeout_s);
  for (const auto& link : links) link->EndIfIdleSince(deadline, timeout_s);
}

void ServiceContext::AddStream(const std::shared_ptr<StreamLink>& link) {
  MutexLock lock(&streams_mu_);
  streams_.insert(link);
}

void ServiceContext::RemoveStream(const std::shared_ptr<StreamLink>& link) {
  MutexLock lock(&streams_mu_);
  streams_.erase(link);
  streams_cv_.SignalAll();
}

void ServiceContext::BeginDrain() {
  draining = true;
  std::vector<std::shared_ptr<StreamLink>> links;
  {
    MutexLock lock(&streams_mu_);
    links.assign(streams_.begin(), streams_.end());
  }
  for (const auto& link : links) link->Drain();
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

grpc::ServerBidiReactor<v1::StreamRequest, v1::StreamResponse>* SlamServiceImpl::Stream(
    grpc::CallbackServerContext* call) {
  return new StreamReactor(context_, call);
}

// ---------------------------------------------------------------------------------------
// Maps

namespace {

// Runs `work` on the control executor and finishes the call with its status.
grpc::ServerUnaryReactor* OnControl(ServiceContext& context, grpc::CallbackServerContext* call, Access needed,
                                    std::function<absl::Status()> work) {
  auto* reactor = new UnaryReactor();
  if (grpc::Status auth = context.Authorize(*call, needed); !auth.ok()) {
    reactor->Finish(auth);
    return reactor;
  }
  context.control.Post([&context, reactor, work = std::move(work)] { reactor->Finish(context.Reply(work())); });
  return reactor;
}

}  // namespace

grpc::ServerUnaryReactor* MapServiceImpl::CreateMap(grpc::CallbackServerContext* call,
                                                    const v1::CreateMapRequest* request, v1::MapInfo* response) {
  return OnControl(context_, call, Access::kWrite, [this, request, response]() -> absl::Status {
    const RatSlamOptions options = MergeOptions(context_.config.default_options(), request->options());
    if (absl::Status s = ValidateOptions(options); !s.ok()) return s;
    if (absl::Status s = CheckOptionsWithinLimits(options, context_.config.limits()); !s.ok()) return s;
    absl::StatusOr<std::vector<storage::MapInfo>> maps = context_.store->ListMaps();
    if (!maps.ok()) return maps.status();
    if (maps->size() >= context_.config.limits().max_maps()) {
      return absl::ResourceExhaustedError(absl::StrCat("the server has its limit of ",
                                                       context_.config.limits().max_maps(), " maps"));
    }
    absl::StatusOr<storage::MapInfo> info = context_.store->CreateMap(request->name(), options);
    if (!info.ok()) return info.status();
    // Every field set: the snapshot says exactly what the map runs with.
    FillMapInfo(*info, 0, response);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapServiceImpl::ListMaps(grpc::CallbackServerContext* call, const v1::ListMapsRequest*,
                                                   v1::ListMapsResponse* response) {
  return OnControl(context_, call, Access::kRead, [this, response]() -> absl::Status {
    absl::StatusOr<std::vector<storage::MapInfo>> maps = context_.store->ListMaps();
    if (!maps.ok()) return maps.status();
    for (const storage::MapInfo& info : *maps) {
      const std::shared_ptr<MapWorker> worker = context_.registry.Find(info.name);
      FillMapInfo(info, worker ? worker->sessions() : 0, response->add_maps());
    }
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapServiceImpl::GetMap(grpc::CallbackServerContext* call, const v1::GetMapRequest* request,
                                                 v1::MapInfo* response) {
  return OnControl(context_, call, Access::kRead, [this, request, response]() -> absl::Status {
    absl::StatusOr<storage::MapInfo> info = context_.store->GetMap(request->name());
    if (!info.ok()) return info.status();
    auto worker = context_.registry.Find(info->name);
    FillMapInfo(*info, worker ? worker->sessions() : 0, response);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapServiceImpl::DeleteMap(grpc::CallbackServerContext* call,
                                                    const v1::DeleteMapRequest* request, v1::DeleteMapResponse*) {
  return OnControl(context_, call, Access::kWrite, [this, request]() -> absl::Status {
    if (absl::Status s = context_.store->GetMap(request->name()).status(); !s.ok()) return s;
    if (absl::Status s = context_.registry.Unload(request->name()); !s.ok()) return s;
    return context_.store->DeleteMap(request->name());
  });
}

grpc::ServerUnaryReactor* MapServiceImpl::GetMapStats(grpc::CallbackServerContext* call,
                                                      const v1::GetMapStatsRequest* request, v1::MapStats* response) {
  return OnControl(context_, call, Access::kRead, [this, request, response]() -> absl::Status {
    absl::StatusOr<storage::MapStats> stats = context_.store->GetStats(request->map());
    if (!stats.ok()) return stats.status();
    response->set_landmarks(stats->templates);
    response->set_experiences(stats->experiences);
    response->set_links(stats->links);
    response->set_sessions(stats->sessions);
    response->set_open_sessions(stats->open_sessions);
    response->set_template_bytes(stats->template_bytes);
    response->set_graph_bytes(stats->graph_bytes);
    response->set_bytes_on_disk(stats->map_bytes);
    response->set_database_bytes(stats->database_bytes);
    response->set_last_update(stats->last_update);
    MapWorker::ThresholdsNow now{stats->thresholds, stats->threshold_samples};
    if (const std::shared_ptr<MapWorker> worker = context_.registry.Find(request->map())) now = worker->thresholds();
    response->set_create_threshold(now.thresholds.create);
    response->set_recognize_threshold(now.thresholds.recognize);
    response->set_adaptive_thresholds(stats->adaptive_thresholds);
    response->set_threshold_samples(now.samples);
    return absl::OkStatus();
  });
}

namespace {

// The answer to a call of a kind whose `max` slots are all taken (limits.`key`).
grpc::Status AllSlotsTaken(uint32_t max, absl::string_view calls, absl::string_view key) {
  return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                      absl::StrCat("the server is busy with ", max, " ", calls, " (limits.", key,
                                   "); try again later"));
}

class ExportReactor final : public HandingOff<grpc::ServerWriteReactor<v1::MapChunk>> {
 public:
  // Every end of the call gives its place back first (see Slot::Release).
  void Finish(grpc::Status status) {
    slot_.Release();
    HandingOff::Finish(std::move(status));
  }

  ExportReactor(ServiceContext& context, grpc::CallbackServerContext* call, const v1::ExportMapRequest& request)
      : context_(context), call_(call) {
    context_.AddTransfer(call_);
    if (grpc::Status auth = context_.Authorize(*call, Access::kRead); !auth.ok()) {
      Finish(auth);
      return;
    }
    slot_ = Slot(context.exports, context.config.limits().max_concurrent_exports());
    if (!slot_.ok()) {
      Finish(AllSlotsTaken(context_.config.limits().max_concurrent_exports(), "exports", "max_concurrent_exports"));
      return;
    }
    context_.transfers.Post([this, name = request.name()] {
      absl::Status s = Export(name);
      if (!s.ok()) {
        Finish(context_.Reply(s));
        return;
      }
      WriteNext();
    });
  }
  void OnWriteDone(bool ok) override {
    WriteTookOver();
    if (!ok) {
      Finish(grpc::Status(grpc::StatusCode::CANCELLED, "the client went away"));
      return;
    }
    context_.TouchTransfer(call_);
    WriteNext();
  }
  void OnDone() override {
    DoneTookOver();
    context_.RemoveTransfer(call_);
    delete this;
  }

 private:
  absl::Status Export(const std::string& name) {
    // A loaded map solves its kept poses and writes them and its moved poses first, so
    // that the file has them.
    if (std::shared_ptr<MapWorker> worker = context_.registry.Find(name)) {
      std::promise<absl::Status> checkpointed;
      worker->Post([&checkpointed](MapWorker& w) { checkpointed.set_value(w.live().SolveAndCheckpoint()); });
      worker.reset();
      if (absl::Status s = checkpointed.get_future().get(); !s.ok()) return s;
    }
    absl::StatusOr<std::string> folder = context_.scratch.CreateFolder("export-");
    if (!folder.ok()) return folder.status();
    const std::string path = *folder + "/map.db";
    absl::Status s = context_.store->ExportMap(name, path);
    // Sent from the file, a chunk at a time, not from a copy in memory; it is unlinked
    // at once, so that nothing is left behind whatever happens to the call.
    if (s.ok()) {
      file_.open(path, std::ios::binary);
      if (!file_) s = absl::InternalError("reading the exported map back failed");
    }
    RemoveDatabaseFiles(path);
    std::error_code ec;
    fs::remove(*folder, ec);
    return s;
  }

  void WriteNext() {
    static constexpr size_t kChunk = 1 << 20;
    if (sent_digest_) {
      Finish(grpc::Status::OK);
      return;
    }
    buffer_.resize(kChunk);
    file_.read(buffer_.data(), static_cast<std::streamsize>(kChunk));
    const auto n = static_cast<size_t>(file_.gcount());
    chunk_.Clear();
    if (n == 0) {
      if (!file_.eof()) {
        Finish(grpc::Status(grpc::StatusCode::INTERNAL, "reading the exported map back failed"));
        return;
      }
      chunk_.set_sha256(digest_.Finish());
      sent_digest_ = true;
    } else {
      chunk_.set_data(buffer_.data(), n);
      digest_.Update(chunk_.data());
    }
    StartWrite(&chunk_);
  }

  ServiceContext& context_;
  grpc::CallbackServerContext* call_;
  Slot slot_;
  std::ifstream file_;
  std::string buffer_;
  storage::Sha256 digest_;
  bool sent_digest_ = false;
  v1::MapChunk chunk_;
};

class ImportReactor final : public HandingOff<grpc::ServerReadReactor<v1::ImportMapRequest>> {
 public:
  // Every end of the call gives its place back first (see Slot::Release).
  void Finish(grpc::Status status) {
    slot_.Release();
    HandingOff::Finish(std::move(status));
  }

  ImportReactor(ServiceContext& context, grpc::CallbackServerContext* call, v1::MapInfo* response)
      : context_(context), call_(call), response_(response) {
    context_.AddTransfer(call_);
    if (grpc::Status auth = context_.Authorize(*call, Access::kWrite); !auth.ok()) {
      Finish(auth);
      return;
    }
    slot_ = Slot(context.imports, context.config.limits().max_concurrent_imports());
    if (!slot_.ok()) {
      Finish(AllSlotsTaken(context_.config.limits().max_concurrent_imports(), "imports", "max_concurrent_imports"));
      return;
    }
    StartRead(&request_);
  }
  void OnReadDone(bool ok) override {
    ReadTookOver();
    context_.TouchTransfer(call_);
    if (!ok) {
      // The client half-closed, or cancelled (which must import nothing).
      if (Cancelled()) {
        Finish(grpc::Status(grpc::StatusCode::CANCELLED, "the import was cancelled; nothing was imported"));
        return;
      }
      if (!header_) {
        Finish(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "ImportMap needs a header message first"));
        return;
      }
      context_.transfers.Post([this] { Finish(context_.Reply(Import())); });
      return;
    }
    if (!header_) {
      if (!request_.has_header()) {
        Finish(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "the first ImportMap message must be the header"));
        return;
      }
      header_ = request_.header();
      absl::StatusOr<ScratchFile> file = context_.scratch.CreateFile("import-");
      if (!file.ok()) {
        Finish(context_.Reply(file.status()));
        return;
      }
      file_ = std::move(*file);
    } else {
      if (!request_.has_chunk()) {
        Finish(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "after the header, ImportMap takes chunks only"));
        return;
      }
      if (bytes_ + request_.chunk().size() > context_.config.limits().max_import_bytes()) {
        Finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                            absl::StrCat("the map is larger than the server's limit of ",
                                         context_.config.limits().max_import_bytes(), " bytes")));
        return;
      }
      // Each chunk goes to the file as it comes, so that an upload holds one message in
      // memory, whatever its size. (A write to the page cache; the disk is met later.)
      if (absl::Status s = file_.Append(request_.chunk()); !s.ok()) {
        Finish(context_.Reply(s));
        return;
      }
      digest_.Update(request_.chunk());
      bytes_ += request_.chunk().size();
      request_.clear_chunk();
    }
    StartRead(&request_);
  }
  void OnCancel() override { cancelled_ = true; }
  void OnDone() override {
    DoneTookOver();
    context_.RemoveTransfer(call_);
    delete this;
  }

 private:
  bool Cancelled() const { return cancelled_ || call_->IsCancelled(); }

  absl::Status Import() {
    const std::string& name = header_->name();
    if (!name.empty()) {
      if (absl::Status s = storage::ValidateMapName(name); !s.ok()) return s;
    }
    // A new map counts against limits.max_maps; one that replaces another does not (when
    // the header names it, that is: the name in the file is known only to the store).
    absl::StatusOr<std::vector<storage::MapInfo>> maps = context_.store->ListMaps();
    if (!maps.ok()) return maps.status();
    const bool replaces = header_->replace() && !name.empty() &&
                          std::any_of(maps->begin(), maps->end(), [&](const auto& m) { return m.name == name; });
    if (!replaces && maps->size() >= context_.config.limits().max_maps()) {
      return absl::ResourceExhaustedError(
          absl::StrCat("the server has its limit of ", context_.config.limits().max_maps(), " maps"));
    }
    if (absl::Status s = file_.Close(); !s.ok()) return s;
    if (!header_->sha256().empty() && header_->sha256().size() != storage::Sha256::kBytes) {
      return absl::InvalidArgumentError(absl::StrCat("header.sha256 has ", header_->sha256().size(),
                                                     " bytes; a SHA-256 has 32"));
    }
    if (!header_->sha256().empty()) {
      if (const std::string got = digest_.Finish(); got != header_->sha256()) {
        return absl::DataLossError(absl::StrCat("the upload's SHA-256 is ", storage::Hex(got), ", not the ",
                                                storage::Hex(header_->sha256()),
                                                " its export gave: the file was damaged on its way or where it was "
                                                "kept; nothing was imported"));
      }
    }
    storage::ImportOptions options;
    options.as_name = name;
    options.replace = header_->replace();
    options.timeout = absl::Seconds(context_.config.limits().import_timeout_s());
    options.cancelled = [this] { return Cancelled(); };
    options.check_options = [this](const RatSlamOptions& o) {
      return CheckOptionsWithinLimits(o, context_.config.limits());
    };
    absl::StatusOr<storage::MapInfo> info = [&]() -> absl::StatusOr<storage::MapInfo> {
      // The map it replaces must not be in use, nor loaded while it is replaced.
      if (options.replace && !options.as_name.empty()) {
        if (absl::Status s = context_.registry.BeginReplace(options.as_name); !s.ok()) return s;
        absl::StatusOr<storage::MapInfo> imported = context_.store->ImportMap(file_.path(), options);
        context_.registry.EndReplace(options.as_name);
        return imported;
      }
      return context_.store->ImportMap(file_.path(), options);
    }();
    file_ = ScratchFile();  // removed
    if (!info.ok()) return info.status();
    FillMapInfo(*info, 0, response_);
    return absl::OkStatus();
  }

  ServiceContext& context_;
  grpc::CallbackServerContext* call_;
  v1::MapInfo* response_;
  v1::ImportMapRequest request_;
  std::optional<v1::ImportMapRequest::Header> header_;
  ScratchFile file_;  // the upload so far; removed with the reactor
  uint64_t bytes_ = 0;
  storage::Sha256 digest_;
  std::atomic<bool> cancelled_{false};
  Slot slot_;
};

}  // namespace

grpc::ServerWriteReactor<v1::MapChunk>* MapServiceImpl::ExportMap(grpc::CallbackServerContext* call,
                                                                  const v1::ExportMapRequest* request) {
  return new ExportReactor(context_, call, *request);
}

grpc::ServerReadReactor<v1::ImportMapRequest>* MapServiceImpl::ImportMap(grpc::CallbackServerContext* call,
                                                                         v1::MapInfo* response) {
  return new ImportReactor(context_, call, response);
}

grpc::ServerUnaryReactor* MapServiceImpl::Localize(grpc::CallbackServerContext* call,
                                                   const v1::LocalizeRequest* request,
                                                   v1::LocalizeResponse* response) {
  auto* reactor = new UnaryReactor();
  if (grpc::Status auth = context_.Authorize(*call, Access::kRead); !auth.ok()) {
    reactor->Finish(auth);
    return reactor;
  }
  // The request (up to max_message_bytes) is held until answered: a flood is refused.
  auto slot = std::make_shared<Slot>(context_.localizes, context_.config.limits().max_concurrent_localize());
  if (!slot->ok()) {
    reactor->Finish(
        AllSlotsTaken(context_.config.limits().max_concurrent_localize(), "Localize calls", "max_concurrent_localize"));
    return reactor;
  }
  if (absl::Status s = CheckImage(request->image(), context_.config.limits().max_image_pixels()); !s.ok()) {
    slot->Release();
    reactor->Finish(context_.Reply(absl::Status(s.code(), absl::StrCat("image: ", s.message()))));
    return reactor;
  }
  RecognitionOptions recognition_options;
  if (request->rival_ratio() != 0) {
    if (!(request->rival_ratio() > 0 && request->rival_ratio() <= 1)) {
      slot->Release();
      reactor->Finish(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                                   absl::StrCat("rival_ratio must be in (0, 1] (or 0 for 0.8), got ",
                                                request->rival_ratio())));
      return reactor;
    }
    recognition_options.rival_ratio = request->rival_ratio();
  }
  context_.control.Post([this, reactor, request, response, recognition_options, slot] {
    absl::StatusOr<std::shared_ptr<MapWorker>> worker = context_.registry.Acquire(request->map());
    if (!worker.ok()) {
      slot->Release();
      reactor->Finish(context_.Reply(worker.status()));
      return;
    }
    (*worker)->Post([this, reactor, request, response, recognition_options, slot](MapWorker& w) {
      cv::Mat decoded;
      Recognition recognition;
      absl::StatusOr<ImageView> image = DecodeImage(request->image(), context_.config.limits().max_image_pixels(), decoded);
      absl::Status s = image.status();
      if (s.ok()) s = w.live().engine().Recognize(w.live().map(), *image, recognition_options, &recognition);
      if (s.ok()) {
        const LandmarkEvent& event = recognition.landmark;
        const v1::LandmarkEvent landmark = ToLandmarkEvent(event);
        response->set_distance(landmark.distance());
        switch (recognition.status) {
          case RecognitionStatus::kFound:
            response->set_status(v1::LocalizeResponse::STATUS_FOUND);
            break;
          case RecognitionStatus::kAmbiguous:
            response->set_status(v1::LocalizeResponse::STATUS_AMBIGUOUS);
            break;
          case RecognitionStatus::kNotFound:
            response->set_status(v1::LocalizeResponse::STATUS_NOT_FOUND);
            break;
        }
        const bool rival = recognition.rival != kNoId;
        response->set_rival_landmark_id(rival ? int64_t{recognition.rival} : -1);
        response->set_rival_distance(rival ? recognition.rival_distance : -1.0);
        if (event.id != kNoId) {
          response->set_landmark_id(event.id);
          for (uint32_t id : w.live().map().template_info(event.id).experiences) {
            const Experience& e = w.live().map().graph().experience(id);
            v1::LocalizedExperience* out = response->add_experiences();
            out->set_experience_id(id);
            out->mutable_pose()->set_x(e.x);
            out->mutable_pose()->set_y(e.y);
            out->mutable_pose()->set_theta(e.th);
          }
        }
      }
      const std::string name = w.name();
      slot->Release();
      reactor->Finish(context_.Reply(s));
      context_.registry.Release(name);
    });
  });
  return reactor;
}

}  // namespace ratslam::server
