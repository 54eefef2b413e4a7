#include "client/map_client.h"

#include <algorithm>

#include <grpcpp/security/tls_certificate_verifier.h>
#include <grpcpp/security/tls_credentials_options.h>

#include "absl/strings/str_cat.h"
#include "common/file_digest.h"
#include "common/file_util.h"
#include "google/rpc/status.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"

namespace ratslam::client {

absl::Status FromGrpc(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  absl::Status out(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
  // The details (google.rpc.BadRequest on INVALID_ARGUMENT) become payloads again, keyed
  // by their type URLs, as the server's FieldError made them.
  google::rpc::Status rich;
  if (!status.error_details().empty() && rich.ParseFromString(status.error_details())) {
    for (const google::protobuf::Any& detail : rich.details())
      out.SetPayload(detail.type_url(), absl::Cord(detail.value()));
  }
  return out;
}

std::string StatusText(const absl::Status& status) {
  return absl::StrCat(absl::StatusCodeToString(status.code()), ": ", status.message());
}

Session::~Session() {
  if (!finished_ && context_) context_->TryCancel();
}

bool Session::Send(const v1::Frame& frame) {
  if (send_closed_) return false;
  *request_.mutable_frame() = frame;
  return stream_->Write(request_);
}

bool Session::Send(v1::Frame* frame) {
  if (send_closed_) return false;
  request_.mutable_frame()->Swap(frame);
  const bool sent = stream_->Write(request_);
  request_.mutable_frame()->Swap(frame);
  return sent;
}

bool Session::Receive(v1::PoseUpdate* update) {
  while (stream_->Read(&response_)) {
    if (response_.has_pose()) {
      *update = std::move(*response_.mutable_pose());
      return true;
    }
  }
  return false;
}

bool Session::CloseSend() {
  if (send_closed_) return true;
  send_closed_ = true;
  return stream_->WritesDone();
}

absl::Status Session::Finish() {
  if (!finished_) {
    finished_ = true;
    finish_status_ = FromGrpc(stream_->Finish());
  }
  return finish_status_;
}

absl::StatusOr<std::unique_ptr<MapClient>> MapClient::Connect(const std::string& address,
                                                              const ClientOptions& options) {
  std::shared_ptr<grpc::ChannelCredentials> credentials = grpc::InsecureChannelCredentials();
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(options.max_message_bytes);
  args.SetMaxSendMessageSize(options.max_message_bytes);
  if (options.max_reconnect_backoff_ms > 0) {
    args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, std::min(1000, options.max_reconnect_backoff_ms));
    args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, options.max_reconnect_backoff_ms);
    // gRPC also takes this as the time one connection attempt is given. Set as low as the
    // backoff (200 ms), a server slow to shake hands (one just started, on a busy machine)
    // was not reached for seconds: every attempt was cut off ("tcp handshaker shutdown").
    // Left at gRPC's 20 s, a restarted server was found seconds late.
    args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 1000);
    // Subchannels are shared between channels by default, and with them another
    // channel's backoff.
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
  }
  if (options.tls_without_verification) {
    grpc::experimental::TlsChannelCredentialsOptions tls;
    tls.set_verify_server_certs(false);
    tls.set_check_call_host(false);
    tls.set_certificate_verifier(std::make_shared<grpc::experimental::NoOpCertificateVerifier>());
    credentials = grpc::experimental::TlsCredentials(tls);
  } else if (!options.tls_ca_file.empty()) {
    absl::StatusOr<std::string> pem = ReadFileToString(options.tls_ca_file);
    if (!pem.ok()) return absl::InvalidArgumentError(absl::StrCat("the CA file: ", pem.status().message()));
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = std::move(*pem);
    credentials = grpc::SslCredentials(ssl);
    if (!options.tls_server_name.empty()) args.SetSslTargetNameOverride(options.tls_server_name);
  }
  std::unique_ptr<MapClient> client(new MapClient());
  client->options_ = options;
  client->channel_ = grpc::CreateCustomChannel(address, credentials, args);
  client->slam_ = v1::SlamService::NewStub(client->channel_);
  client->maps_ = v1::MapService::NewStub(client->channel_);
  return client;
}

std::unique_ptr<grpc::ClientContext> MapClient::NewContext() const {
  auto context = std::make_unique<grpc::ClientContext>();
  if (!options_.access_token.empty()) context->AddMetadata("authorization", "Bearer " + options_.access_token);
  return context;
}

absl::StatusOr<std::unique_ptr<Session>> MapClient::OpenSession(const v1::OpenSession& open) {
  std::unique_ptr<Session> session(new Session());
  session->context_ = NewContext();
  session->stream_ = slam_->Stream(session->context_.get());
  v1::StreamRequest request;
  *request.mutable_open() = open;
  v1::StreamResponse response;
  if (!session->stream_->Write(request) || !session->stream_->Read(&response)) {
    session->stream_->WritesDone();
    session->finished_ = true;
    absl::Status status = FromGrpc(session->stream_->Finish());
    return status.ok() ? absl::UnavailableError("the server ended the stream before opening the session") : status;
  }
  if (!response.has_opened()) return absl::InternalError("the server's first reply is not SessionOpened");
  session->opened_ = response.opened();
  return session;
}

absl::StatusOr<v1::MapInfo> MapClient::CreateMap(const std::string& name, const v1::RatSlamOptions& options) {
  v1::CreateMapRequest request;
  request.set_map(name);
  *request.mutable_options() = options;
  v1::MapInfo info;
  auto context = NewContext();
  if (grpc::Status s = maps_->CreateMap(context.get(), request, &info); !s.ok()) return FromGrpc(s);
  return info;
}

absl::StatusOr<std::vector<v1::MapInfo>> MapClient::ListMaps() {
  v1::ListMapsResponse response;
  auto context = NewContext();
  if (grpc::Status s = maps_->ListMaps(context.get(), v1::ListMapsRequest(), &response); !s.ok()) return FromGrpc(s);
  return std::vector<v1::MapInfo>(response.maps().begin(), response.maps().end());
}

absl::StatusOr<v1::MapInfo> MapClient::GetMap(const std::string& name) {
  v1::GetMapRequest request;
  request.set_map(name);
  v1::MapInfo info;
  auto context = NewContext();
  if (grpc::Status s = maps_->GetMap(context.get(), request, &info); !s.ok()) return FromGrpc(s);
  return info;
}

absl::Status MapClient::DeleteMap(const std::string& name) {
  v1::DeleteMapRequest request;
  request.set_map(name);
  v1::DeleteMapResponse response;
  auto context = NewContext();
  return FromGrpc(maps_->DeleteMap(context.get(), request, &response));
}

absl::StatusOr<v1::MapStats> MapClient::GetMapStats(const std::string& name) {
  v1::GetMapStatsRequest request;
  request.set_map(name);
  v1::MapStats stats;
  auto context = NewContext();
  if (grpc::Status s = maps_->GetMapStats(context.get(), request, &stats); !s.ok()) return FromGrpc(s);
  return stats;
}

absl::StatusOr<std::string> MapClient::GetMetrics() {
  v1::Metrics metrics;
  auto context = NewContext();
  if (grpc::Status s = maps_->GetMetrics(context.get(), v1::GetMetricsRequest(), &metrics); !s.ok()) {
    return FromGrpc(s);
  }
  return std::move(*metrics.mutable_text());
}

absl::StatusOr<std::string> MapClient::ExportMap(const std::string& name, std::string* sha256) {
  v1::ExportMapRequest request;
  request.set_map(name);
  auto context = NewContext();
  auto reader = maps_->ExportMap(context.get(), request);
  std::string bytes, digest;
  v1::MapChunk chunk;
  while (reader->Read(&chunk)) {
    bytes += chunk.data();
    if (!chunk.sha256().empty()) digest = chunk.sha256();
  }
  if (grpc::Status s = reader->Finish(); !s.ok()) return FromGrpc(s);
  // A server older than digests sends none: nothing to check.
  if (!digest.empty() && Sha256Of(bytes) != digest) {
    return absl::DataLossError("the exported map arrived damaged: its SHA-256 is not the server's");
  }
  if (sha256 != nullptr) *sha256 = digest;
  return bytes;
}

absl::StatusOr<v1::MapInfo> MapClient::ImportMap(const std::string& bytes, const std::string& name, bool replace,
                                                 const std::string& sha256) {
  auto context = NewContext();
  v1::MapInfo info;
  auto writer = maps_->ImportMap(context.get(), &info);
  v1::ImportMapRequest request;
  request.mutable_header()->set_map(name);
  request.mutable_header()->set_replace(replace);
  request.mutable_header()->set_sha256(sha256);
  bool ok = writer->Write(request);
  static constexpr size_t kChunk = 1 << 20;
  for (size_t at = 0; ok && at < bytes.size(); at += kChunk) {
    request.set_chunk(bytes.substr(at, kChunk));
    ok = writer->Write(request);
  }
  writer->WritesDone();
  if (grpc::Status s = writer->Finish(); !s.ok()) return FromGrpc(s);
  return info;
}

absl::StatusOr<v1::LocalizeResponse> MapClient::Localize(const std::string& map, const v1::Image& image,
                                                         double rival_ratio) {
  v1::LocalizeRequest request;
  request.set_map(map);
  *request.mutable_image() = image;
  request.set_rival_ratio(rival_ratio);
  v1::LocalizeResponse response;
  auto context = NewContext();
  if (grpc::Status s = maps_->Localize(context.get(), request, &response); !s.ok()) return FromGrpc(s);
  return response;
}

absl::StatusOr<v1::LocalizeResponse> MapClient::Localize(const std::string& map, const v1::Image& image,
                                                         const std::vector<v1::SequenceFrame>& previous,
                                                         uint32_t max_candidates) {
  v1::LocalizeRequest request;
  request.set_map(map);
  *request.mutable_image() = image;
  for (const v1::SequenceFrame& frame : previous) *request.add_previous() = frame;
  request.set_max_candidates(max_candidates);
  v1::LocalizeResponse response;
  auto context = NewContext();
  if (grpc::Status s = maps_->Localize(context.get(), request, &response); !s.ok()) return FromGrpc(s);
  return response;
}

absl::StatusOr<v1::MapGraph> MapClient::GetMapGraphPage(const std::string& map, const std::string& page_token,
                                                        uint32_t page_size) {
  v1::GetMapGraphRequest request;
  request.set_map(map);
  request.set_page_token(page_token);
  request.set_page_size(page_size);
  v1::MapGraph page;
  auto context = NewContext();
  if (grpc::Status s = maps_->GetMapGraph(context.get(), request, &page); !s.ok()) return FromGrpc(s);
  return page;
}

absl::StatusOr<v1::MapGraph> MapClient::GetMapGraph(const std::string& map, uint32_t page_size) {
  absl::StatusOr<v1::MapGraph> graph = GetMapGraphPage(map, "", page_size);
  if (!graph.ok()) return graph.status();
  std::string token = graph->next_page_token();
  graph->clear_next_page_token();
  while (!token.empty()) {
    absl::StatusOr<v1::MapGraph> page = GetMapGraphPage(map, token, page_size);
    if (!page.ok()) return page.status();
    token = page->next_page_token();
    page->clear_next_page_token();
    graph->MergeFrom(*page);  // appends the repeated fields; the totals are the same
  }
  return graph;
}

Watch::~Watch() {
  if (!finished_ && context_ != nullptr) {
    context_->TryCancel();
    Finish().IgnoreError();
  }
}

bool Watch::Next(v1::MapEvent* event) {
  if (first_) {
    *event = *std::move(first_);
    first_.reset();
    return true;
  }
  return !finished_ && reader_->Read(event);
}

void Watch::Cancel() { context_->TryCancel(); }

absl::Status Watch::Finish() {
  if (!finished_) {
    // Read what is left, so that Finish has the status.
    v1::MapEvent ignored;
    while (reader_->Read(&ignored)) {
    }
    finish_status_ = FromGrpc(reader_->Finish());
    finished_ = true;
  }
  return finish_status_;
}

absl::StatusOr<std::unique_ptr<Watch>> MapClient::WatchMap(const std::string& map) {
  v1::WatchMapRequest request;
  request.set_map(map);
  std::unique_ptr<Watch> watch(new Watch());
  watch->context_ = NewContext();
  watch->reader_ = maps_->WatchMap(watch->context_.get(), request);
  v1::MapEvent first;
  if (!watch->reader_->Read(&first)) {
    absl::Status s = watch->Finish();
    return s.ok() ? absl::InternalError("the server ended the watch before its first event") : s;
  }
  watch->first_ = std::move(first);
  return watch;
}

absl::StatusOr<v1::Landmark> MapClient::GetLandmark(const std::string& map, uint64_t id, uint32_t scale) {
  v1::GetLandmarkRequest request;
  request.set_map(map);
  request.set_id(id);
  request.set_scale(scale);
  v1::Landmark landmark;
  auto context = NewContext();
  if (grpc::Status s = maps_->GetLandmark(context.get(), request, &landmark); !s.ok()) return FromGrpc(s);
  return landmark;
}

absl::StatusOr<bool> MapClient::Healthy() {
  auto stub = grpc::health::v1::Health::NewStub(channel_);
  grpc::health::v1::HealthCheckRequest request;
  grpc::health::v1::HealthCheckResponse response;
  auto context = NewContext();
  if (grpc::Status s = stub->Check(context.get(), request, &response); !s.ok()) return FromGrpc(s);
  return response.status() == grpc::health::v1::HealthCheckResponse::SERVING;
}

}  // namespace ratslam::client
