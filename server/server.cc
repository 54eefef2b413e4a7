#include "server/server.h"

#include <fstream>
#include <sstream>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>

#include "absl/strings/str_cat.h"
#include "server/frame_memory.h"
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

}  // namespace

absl::StatusOr<std::unique_ptr<Server>> Server::Start(const ServerConfig& config) {
  if (absl::Status s = ValidateServerConfig(config); !s.ok()) return s;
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
  builder.AddListeningPort(config.listen(), credentials, &server->port_);
  builder.SetMaxReceiveMessageSize(static_cast<int>(config.limits().max_message_bytes()));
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
