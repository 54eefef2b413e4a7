#include "server/server.h"

#include <sys/resource.h>

#include <algorithm>
#include <fstream>
#include <memory>
#include <sstream>
#include <vector>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/impl/server_builder_option.h>
#include <grpcpp/impl/server_builder_plugin.h>
#include <grpcpp/resource_quota.h>

#include "absl/strings/str_cat.h"
#include "server/frame_memory.h"
#include "spdlog/spdlog.h"
#include "storage/sqlite_map_store.h"

namespace ratslam::server {
namespace {

absl::StatusOr<std::string> ReadPem(const std::string& path, const char* what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::FailedPreconditionError(absl::StrCat("cannot read the TLS ", what, " ", path));
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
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
  if (absl::Status s = ValidateServerConfig(config); !s.ok()) return s;
  RaiseDescriptorLimit();
  KeepFrameMemory();
  absl::StatusOr<AccessTokens> tokens = ReadAccessTokens(config);
  if (!tokens.ok()) return tokens.status();
  storage::OpenOptions store_options;
  store_options.store = config.store();
  absl::StatusOr<std::unique_ptr<storage::MapStore>> store = storage::OpenSqliteMapStore(config.db(), store_options);
  if (!store.ok()) return store.status();
  // Their processes are gone: a session still open in the database did not end cleanly.
  if (absl::StatusOr<int> abandoned = (*store)->EndAbandonedSessions(); !abandoned.ok()) return abandoned.status();

  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::InsecureServerCredentials();
  if (config.tls().has_cert_file()) {
    absl::StatusOr<std::string> cert = ReadPem(config.tls().cert_file(), "certificate");
    if (!cert.ok()) return cert.status();
    absl::StatusOr<std::string> key = ReadPem(config.tls().key_file(), "key");
    if (!key.ok()) return key.status();
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({*key, *cert});
    credentials = grpc::SslServerCredentials(ssl);
  }

  absl::StatusOr<ScratchDir> scratch = ScratchDir::Prepare(config.db());
  if (!scratch.ok()) return scratch.status();

  std::unique_ptr<Server> server(new Server());
  server->context_ =
      std::make_unique<ServiceContext>(config, std::move(*store), std::move(*tokens), std::move(*scratch));
  server->slam_ = std::make_unique<SlamServiceImpl>(*server->context_);
  server->maps_ = std::make_unique<MapServiceImpl>(*server->context_);

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  // Reflection takes no token (gRPC's service checks none), and it describes the whole
  // API to whoever asks: with a token, it is not served. Health stays open, as load
  // balancers and orchestrators expect of it.
  if (!server->context_->tokens.read_write.empty()) builder.SetOption(std::make_unique<WithoutReflection>());
  builder.AddListeningPort(config.listen(), credentials, &server->port_);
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
  builder.RegisterService(server->slam_.get());
  builder.RegisterService(server->maps_.get());
  server->server_ = builder.BuildAndStart();
  if (!server->server_ || server->port_ == 0) {
    return absl::FailedPreconditionError(absl::StrCat("cannot listen on ", config.listen(),
                                                      " (in use, or not an address of this machine?)"));
  }
  const std::string host = config.listen().substr(0, config.listen().rfind(':'));
  server->address_ = absl::StrCat(host, ":", server->port_);
  return server;
}

void Server::Shutdown() {
  if (shut_down_) return;
  shut_down_ = true;
  if (auto* health = server_->GetHealthCheckService()) health->SetServingStatus(false);
  context_->BeginDrain();
  context_->WaitForStreams(std::chrono::steady_clock::now() +
                           std::chrono::seconds(context_->config.limits().drain_timeout_s()));
  server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
  server_->Wait();
  context_.reset();  // the control executor finishes, then every map worker checkpoints and stops
}

Server::~Server() { Shutdown(); }

}  // namespace ratslam::server
