#include "server/server.h"

#include <sys/resource.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <memory>
#include <vector>

#include <grpc/support/log.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/impl/server_builder_option.h>
#include <grpcpp/impl/server_builder_plugin.h>
#include <grpcpp/resource_quota.h>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "common/file_util.h"
#include "common/frame_memory.h"
#include "common/status_macros.h"
#include "server/peer_auth.h"
#include "server/status.h"
#include "spdlog/spdlog.h"
#include "storage/open_map_store.h"

namespace ratslam::server {
namespace {

absl::StatusOr<std::string> ReadPem(const std::string& path, const char* what) {
  absl::StatusOr<std::string> pem = ReadFileToString(path);
  if (!pem.ok()) return absl::FailedPreconditionError(absl::StrCat("the TLS ", what, ": ", pem.status().message()));
  return pem;
}

// Drops gRPC's reflection plugin, which InitProtoReflectionServerBuilderPlugin adds to
// every builder of the process.
class WithoutReflection final : public grpc::ServerBuilderOption {
 public:
  void UpdateArguments(grpc::ChannelArguments*) override {}
  void UpdatePlugins(std::vector<std::unique_ptr<grpc::ServerBuilderPlugin>>* plugins) override {
    plugins->erase(std::remove_if(plugins->begin(), plugins->end(),
                                  [](const auto& p) { return p->name() == "proto_server_reflection"; }),
                   plugins->end());
  }
};

// gRPC 1.51 says its listener gave up only in its log ("Failed accept4: Too many open
// files"); the log function sees that line (and sends every line to our log). One
// flag for the process: every server in it checks its listener when it is set.
std::atomic<bool> g_listener_lost{false};

void OnGrpcLog(gpr_log_func_args* args) {
  const char* message = args->message != nullptr ? args->message : "";
  const char* file = args->file != nullptr ? args->file : "?";
  // Only the TCP server's own line, which carries no peer's text.
  if (std::strstr(file, "tcp_server_posix") != nullptr && std::strstr(message, "Failed accept4") != nullptr &&
      (std::strstr(message, "Too many open files") != nullptr || std::strstr(message, "ENFILE") != nullptr)) {
    g_listener_lost = true;
  }
  const spdlog::level::level_enum level = args->severity == GPR_LOG_SEVERITY_ERROR  ? spdlog::level::err
                                          : args->severity == GPR_LOG_SEVERITY_INFO ? spdlog::level::info
                                                                                    : spdlog::level::debug;
  spdlog::log(level, "grpc {}:{}: {}", file, args->line, ForLog(message, 1000));
}

void WatchGrpcLog() {
  static std::once_flag once;
  std::call_once(once, [] { gpr_set_log_function(&OnGrpcLog); });
}

struct DescriptorUse {
  uint64_t open = 0, limit = 0;
};

DescriptorUse Descriptors() {
  DescriptorUse use;
  std::error_code ec;
  for (auto it = std::filesystem::directory_iterator("/proc/self/fd", ec);
       !ec && it != std::filesystem::directory_iterator(); it.increment(ec)) {
    ++use.open;
  }
  rlimit limit{};
  use.limit = getrlimit(RLIMIT_NOFILE, &limit) == 0 ? static_cast<uint64_t>(limit.rlim_cur) : 1024;
  return use;
}

// Descriptors: each connection takes one, and gRPC's listener stopped for good when
// accept() ran out. The soft limit goes up to the hard one, which an operator sets.
void RaiseDescriptorLimit() {
  rlimit limit{};
  if (getrlimit(RLIMIT_NOFILE, &limit) != 0 || limit.rlim_cur >= limit.rlim_max) return;
  const rlim_t before = limit.rlim_cur;
  limit.rlim_cur = limit.rlim_max;
  if (setrlimit(RLIMIT_NOFILE, &limit) == 0) {
    spdlog::info("descriptor limit raised from {} to {}", static_cast<uint64_t>(before),
                 static_cast<uint64_t>(limit.rlim_cur));
  }
}

}  // namespace

absl::StatusOr<std::unique_ptr<Server>> Server::Start(const ServerConfig& config) {
  RATSLAM_RETURN_IF_ERROR(ValidateServerConfig(config));
  RaiseDescriptorLimit();
  KeepFrameMemory();
  RATSLAM_ASSIGN_OR_RETURN(AccessTokens tokens, ReadAccessTokens(config));
  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::InsecureServerCredentials();
  if (config.tls().has_cert_file()) {
    RATSLAM_ASSIGN_OR_RETURN(std::string cert, ReadPem(config.tls().cert_file(), "certificate"));
    RATSLAM_ASSIGN_OR_RETURN(std::string key, ReadPem(config.tls().key_file(), "key"));
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({std::move(key), std::move(cert)});
    credentials = grpc::SslServerCredentials(ssl);
  }

  std::shared_ptr<const ClusterKey> cluster_key;
  if (config.has_cluster_key_file()) {
    RATSLAM_ASSIGN_OR_RETURN(cluster_key, ClusterKey::Read(config.cluster_key_file()));
  } else if (config.store().has_postgresql() || storage::IsPostgresUri(config.db())) {
    spdlog::warn(
        "maps in PostgreSQL without cluster_key_file: this server forwards no call to the others sharing the store, "
        "and takes none as forwarded (docs/scale-out.md)");
  }

  // Before the store is touched: it refuses a second server on the same database.
  RATSLAM_ASSIGN_OR_RETURN(ScratchDir scratch, ScratchDir::Prepare(config.db()));
  storage::OpenOptions store_options;
  store_options.store = config.store();
  RATSLAM_ASSIGN_OR_RETURN(std::unique_ptr<storage::MapStore> store, storage::OpenMapStore(config.db(), store_options));
  // Their processes are gone: a session still open in the database did not end cleanly.
  RATSLAM_RETURN_IF_ERROR(store->EndAbandonedSessions().status());

  std::unique_ptr<Server> server(new Server());
  server->context_ = std::make_unique<ServiceContext>(config, std::move(store), std::move(tokens), std::move(scratch));
  server->context_->forwarder.SetClusterKey(std::move(cluster_key), server->context_->tokens);
  if (config.tls().has_cert_file()) {
    // The servers sharing a store share a certificate, which each trusts.
    grpc::SslCredentialsOptions ssl;
    RATSLAM_ASSIGN_OR_RETURN(ssl.pem_root_certs, ReadPem(config.tls().cert_file(), "certificate"));
    server->context_->forwarder.SetCredentials(grpc::SslCredentials(ssl));
  }
  server->slam_ = std::make_unique<SlamServiceImpl>(*server->context_);
  server->maps_ = std::make_unique<MapServiceImpl>(*server->context_);
  server->credentials_ = std::move(credentials);
  WatchGrpcLog();
  RATSLAM_RETURN_IF_ERROR(server->Listen(config.listen()));
  const std::string host = config.listen().substr(0, config.listen().rfind(':'));
  server->address_ = absl::StrCat(host, ":", server->port());
  // Servers sharing the store forward the streams of the maps this one writes to here.
  server->context_->Advertise(config.has_advertise_address() ? config.advertise_address() : server->address_);
  server->watchdog_ = std::thread([s = server.get()] { s->Watch(); });
  if (config.has_http_listen()) {
    RATSLAM_ASSIGN_OR_RETURN(server->http_,
                             HttpGateway::Start(config, [s = server.get()] { return s->InProcessChannel(); }));
    server->viewer_url_ = server->http_->url();
  }
  return server;
}

std::shared_ptr<grpc::Channel> Server::InProcessChannel() {
  MutexLock lock(&mu_);
  if (server_ == nullptr) return nullptr;
  if (in_process_ == nullptr) {
    grpc::ChannelArguments args;
    args.SetMaxReceiveMessageSize(64 << 20);
    in_process_ = server_->InProcessChannel(args);
  }
  return in_process_;
}

absl::Status Server::Listen(const std::string& address) {
  const ServerConfig& config = context_->config;
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  // Reflection takes no token (gRPC's service checks none), and it describes the whole
  // API to whoever asks: with a token, it is not served. Health stays open, as load
  // balancers and orchestrators expect of it.
  if (!context_->tokens.read_write.empty()) builder.SetOption(std::make_unique<WithoutReflection>());
  int port = 0;
  builder.AddListeningPort(address, credentials_, &port);
  const ServerConfig::Limits& limits = config.limits();
  builder.SetMaxReceiveMessageSize(static_cast<int>(limits.max_message_bytes()));
  // What a client that opens connections and never finishes a message may cost: gRPC's
  // memory is bounded by its quota, streams per connection are capped, idle connections
  // close and dead peers are found by keepalive pings.
  grpc::ResourceQuota quota("ratslam-server");
  quota.Resize(size_t{limits.grpc_memory_mib()} << 20);
  builder.SetResourceQuota(quota);
  builder.AddChannelArgument(GRPC_ARG_MAX_CONCURRENT_STREAMS, static_cast<int>(limits.max_streams_per_connection()));
  builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_IDLE_MS, static_cast<int>(limits.max_connection_idle_s() * 1000));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, static_cast<int>(limits.keepalive_s() * 1000));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 20000);
  // A client may ping as often as every 10 s (its own keepalive) without being dropped
  // for it.
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS, 10000);
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  // One listening socket per port: with SO_REUSEPORT a listener restarted by Watch could
  // share its port with the dead one, which would take half the connections.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.RegisterService(slam_.get());
  builder.RegisterService(maps_.get());
  // Calls signed before now may have gone to whoever held the address until now.
  context_->forwarder.ListenerStarted();
  std::unique_ptr<grpc::Server> started = builder.BuildAndStart();
  if (!started || port == 0) {
    return absl::FailedPreconditionError(
        absl::StrCat("cannot listen on ", address, " (in use, or not an address of this machine?)"));
  }
  MutexLock lock(&mu_);
  server_ = std::move(started);
  in_process_.reset();
  port_ = port;
  return absl::OkStatus();
}

void Server::Watch() {
  mu_.Lock();
  while (!stopping_) {
    wake_.WaitWithTimeout(&mu_, absl::Seconds(1));
    if (stopping_ || !g_listener_lost.load()) continue;
    // Wait until most descriptors are free again, or the new listener would fail alike.
    const DescriptorUse use = Descriptors();
    if (use.open == 0 || use.open * 4 > use.limit * 3) continue;  // 0: not even /proc could be read
    spdlog::warn(
        "gRPC stopped accepting connections when descriptors ran out ({} of {} in use now); "
        "starting it again on {} (open calls end; sessions can resume)",
        use.open, use.limit, address_);
    std::unique_ptr<grpc::Server> old = std::move(server_);  // null when the last restart failed
    in_process_.reset();
    mu_.Unlock();
    if (old != nullptr) {
      old->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(1));
      old->Wait();
      old.reset();  // its listening socket closes, so that the port can be bound again
    }
    g_listener_lost = false;
    const absl::Status s = Listen(address_);
    mu_.Lock();
    if (!s.ok()) {
      spdlog::error("the listener could not be started again: {}; trying again in a second", s.ToString());
      g_listener_lost = true;
    } else {
      ++restarts_;
    }
  }
  mu_.Unlock();
}

int Server::listener_restarts() const {
  MutexLock lock(&mu_);
  return restarts_;
}

void Server::Shutdown() {
  if (shut_down_) return;
  shut_down_ = true;
  {
    MutexLock lock(&mu_);
    stopping_ = true;
    wake_.SignalAll();
  }
  if (watchdog_.joinable()) watchdog_.join();
  // The watchdog has stopped: the gRPC server is this thread's now (none only when a
  // restart of the listener failed).
  std::unique_ptr<grpc::Server> server;
  {
    MutexLock lock(&mu_);
    server = std::move(server_);
    in_process_.reset();
  }
  if (server != nullptr) {
    if (auto* health = server->GetHealthCheckService()) health->SetServingStatus(false);
  }
  context_->BeginDrain();  // ends the watches that the viewer's event streams read
  if (http_ != nullptr) http_->Stop();
  context_->streams.WaitUntilEmpty(std::chrono::steady_clock::now() +
                                   std::chrono::seconds(context_->config.limits().drain_timeout_s()));
  if (server != nullptr) {
    server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
    server->Wait();
  }
  // gRPC may still be running a cancelled call's OnDone when Wait returns; the streams it
  // removes from the context must be gone before the context is (ThreadSanitizer saw a
  // watch's OnDone erase from the stream set while the set was destroyed).
  // The same for transfers, which a late OnDone removes.
  const auto late = std::chrono::steady_clock::now() + std::chrono::seconds(2);
  context_->streams.WaitUntilEmpty(late);
  context_->transfers.WaitUntilEmpty(late);
  // The calls forwarded from here report their end to this context: ended, and waited for.
  context_->forwarder.calls()->CancelAll();
  if (!context_->forwarder.calls()->WaitUntilEmpty(late)) {
    spdlog::warn("{} forwarded calls did not end at shutdown", context_->forwarder.calls()->size());
  }
  context_.reset();  // the control executor finishes, then every map worker checkpoints and stops
}

Server::~Server() { Shutdown(); }

}  // namespace ratslam::server
