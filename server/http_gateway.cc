#include "server/http_gateway.h"

// Built with OpenSSL (HTTPS), as its pkg-config flags say.
#include <httplib.h>

#include <arpa/inet.h>

#include <algorithm>
#include <chrono>
#include <deque>
#include <optional>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "common/field_error.h"
#include "common/mutex.h"
#include "google/protobuf/struct.pb.h"
#include "google/protobuf/util/json_util.h"
#include "google/rpc/status.pb.h"
#include "ratslam/v1/slam.grpc.pb.h"
#include "server/status.h"
#include "server/viewer_assets.h"
#include "spdlog/spdlog.h"

namespace ratslam::server {
namespace {

// With its charset, JSON is not compressed: httplib would compress plain
// "application/json" with brotli at its slowest quality, 2 s for a 1.5 MB graph page.
constexpr char kJson[] = "application/json; charset=utf-8";

int HttpStatus(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::OK:
      return 200;
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::OUT_OF_RANGE:
      return 400;
    case grpc::StatusCode::UNAUTHENTICATED:
      return 401;
    case grpc::StatusCode::PERMISSION_DENIED:
      return 403;
    case grpc::StatusCode::NOT_FOUND:
      return 404;
    case grpc::StatusCode::ALREADY_EXISTS:
    case grpc::StatusCode::ABORTED:
      return 409;
    case grpc::StatusCode::FAILED_PRECONDITION:
      return 412;
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
      return 429;
    case grpc::StatusCode::CANCELLED:
      return 499;
    case grpc::StatusCode::UNIMPLEMENTED:
      return 501;
    case grpc::StatusCode::UNAVAILABLE:
      return 503;
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      return 504;
    default:
      return 500;
  }
}

const char* CodeName(grpc::StatusCode code) {
  static const char* const kNames[] = {
      "OK",        "CANCELLED",      "UNKNOWN",           "INVALID_ARGUMENT",   "DEADLINE_EXCEEDED",
      "NOT_FOUND", "ALREADY_EXISTS", "PERMISSION_DENIED", "RESOURCE_EXHAUSTED", "FAILED_PRECONDITION",
      "ABORTED",   "OUT_OF_RANGE",   "UNIMPLEMENTED",     "INTERNAL",           "UNAVAILABLE",
      "DATA_LOSS", "UNAUTHENTICATED"};
  const auto i = static_cast<size_t>(code);
  return i < std::size(kNames) ? kNames[i] : "UNKNOWN";
}

// {"code": "INVALID_ARGUMENT", "message": ..., "details": [...]}: the details as
// google.rpc.Status's JSON has them (a BadRequest's "fieldViolations").
std::string ErrorJson(const grpc::Status& status) {
  google::protobuf::Struct error;
  (*error.mutable_fields())["code"].set_string_value(CodeName(status.error_code()));
  (*error.mutable_fields())["message"].set_string_value(status.error_message());
  google::rpc::Status rich;
  std::string rich_json;
  google::protobuf::Struct rich_struct;
  if (!status.error_details().empty() && rich.ParseFromString(status.error_details()) &&
      google::protobuf::util::MessageToJsonString(rich, &rich_json).ok() &&
      google::protobuf::util::JsonStringToMessage(rich_json, &rich_struct).ok() &&
      rich_struct.fields().contains("details")) {
    (*error.mutable_fields())["details"] = rich_struct.fields().at("details");
  }
  std::string json;
  (void)google::protobuf::util::MessageToJsonString(error, &json);
  return json;
}

std::string ToJson(const google::protobuf::Message& message) {
  google::protobuf::util::JsonPrintOptions print;
  print.always_print_primitive_fields = true;
  std::string json;
  (void)google::protobuf::util::MessageToJsonString(message, &json, print);
  return json;
}

// Headers every answer carries: nothing is framed, sniffed, cached or fetched from
// elsewhere.
void Harden(httplib::Response& res) {
  res.set_header("X-Content-Type-Options", "nosniff");
  res.set_header("X-Frame-Options", "DENY");
  res.set_header("Cache-Control", "no-store");
  res.set_header("Content-Security-Policy",
                 "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob:; connect-src 'self'; "
                 "frame-ancestors 'none'");
}

void Reply(httplib::Response& res, const grpc::Status& status, const google::protobuf::Message& message) {
  Harden(res);
  if (!status.ok()) {
    res.status = HttpStatus(status.error_code());
    res.set_content(ErrorJson(status), kJson);
    return;
  }
  res.status = 200;
  res.set_content(ToJson(message), kJson);
}

void ReplyError(httplib::Response& res, grpc::StatusCode code, const std::string& message) {
  Harden(res);
  res.status = HttpStatus(code);
  res.set_content(ErrorJson(grpc::Status(code, message)), kJson);
}

// A query parameter or path part the request's `field` comes from is wrong.
void ReplyFieldError(httplib::Response& res, const std::string& field, const std::string& message) {
  Harden(res);
  res.status = HttpStatus(grpc::StatusCode::INVALID_ARGUMENT);
  res.set_content(ErrorJson(ToGrpcStatus(FieldError(field, message))), kJson);
}

// A host that can only be this machine: "localhost" (and its subdomains, RFC 6761),
// 127.0.0.0/8, ::1.
bool IsLoopbackHost(absl::string_view host) {
  const std::string lower = absl::AsciiStrToLower(host);
  if (lower == "localhost" || absl::EndsWith(lower, ".localhost") || lower == "::1" || lower == "[::1]") return true;
  // An IPv4 literal in 127.0.0.0/8: four numbers, nothing else ("127.0.0.1.example.com"
  // is a name anyone can point at 127.0.0.1).
  in_addr address{};
  return inet_pton(AF_INET, lower.c_str(), &address) == 1 && (ntohl(address.s_addr) >> 24) == 127;
}

// The host part of a Host header ("[::1]:8080" -> "[::1]", "localhost:80" -> "localhost").
absl::string_view HostOf(absl::string_view header) {
  if (absl::StartsWith(header, "[")) {
    const size_t end = header.find(']');
    // "[::1]" or "[::1]:PORT" only: anything else after the bracket is no host.
    if (end == absl::string_view::npos || (end + 1 < header.size() && header[end + 1] != ':')) return header;
    return header.substr(0, end + 1);
  }
  return header.substr(0, header.find(':'));
}

// What gRPC takes as a metadata value: printable ASCII. Anything else it treats as a
// programming error and aborts on, so it must never reach AddMetadata from a request.
bool PrintableAscii(const std::string& s) {
  return std::all_of(s.begin(), s.end(), [](char c) { return c >= 0x20 && c <= 0x7e; });
}

// A WatchMap call read on a thread of its own, so that the HTTP side can wait with a
// timeout and send keep-alives (a vanished browser is found by the next write).
class EventStream {
 public:
  EventStream(std::unique_ptr<v1::MapService::Stub> stub, std::unique_ptr<grpc::ClientContext> context,
              const std::string& map)
      : stub_(std::move(stub)), context_(std::move(context)) {
    v1::WatchMapRequest request;
    request.set_map(map);
    reader_ = stub_->WatchMap(context_.get(), request);
    thread_ = std::thread([this] { Read(); });
  }
  ~EventStream() {
    {
      MutexLock lock(&mu_);
      stopping_ = true;
      cv_.SignalAll();
    }
    context_->TryCancel();
    thread_.join();
  }

  // Waits up to `wait` for the first event: the watch's error when it ended before one.
  std::optional<grpc::Status> Refused(std::chrono::milliseconds wait) {
    MutexLock lock(&mu_);
    const auto deadline = std::chrono::steady_clock::now() + wait;
    while (events_.empty() && !ended_) {
      const auto now = std::chrono::steady_clock::now();
      if (now >= deadline) break;
      cv_.WaitWithTimeout(&mu_, absl::FromChrono(deadline - now));
    }
    if (events_.empty() && ended_ && !status_.ok()) return status_;
    return std::nullopt;
  }

  // The next chunk to send: an event, a keep-alive comment after `wait` without one, or
  // the end (then `*last` is set).
  std::string Next(std::chrono::milliseconds wait, bool* last) {
    MutexLock lock(&mu_);
    const auto deadline = std::chrono::steady_clock::now() + wait;
    while (events_.empty() && !ended_) {
      const auto now = std::chrono::steady_clock::now();
      if (now >= deadline) return ": keep-alive\n\n";
      cv_.WaitWithTimeout(&mu_, absl::FromChrono(deadline - now));
    }
    if (!events_.empty()) {
      std::string chunk = absl::StrCat("data: ", events_.front(), "\n\n");
      events_.pop_front();
      cv_.SignalAll();  // the reader may take the next
      return chunk;
    }
    *last = true;
    return absl::StrCat("event: end\ndata: ", ErrorJson(status_), "\n\n");
  }

 private:
  void Read() {
    v1::MapEvent event;
    for (;;) {
      {
        // One event at a time: while the browser has not taken it, nothing more is read,
        // so that gRPC's flow control holds the server back, and the server coalesces
        // what comes meanwhile or drops it for a resync, as for any slow watcher.
        MutexLock lock(&mu_);
        while (!events_.empty() && !stopping_) cv_.Wait(&mu_);
        if (stopping_) break;
      }
      if (!reader_->Read(&event)) break;
      std::string json = ToJson(event);
      MutexLock lock(&mu_);
      events_.push_back(std::move(json));
      cv_.SignalAll();
    }
    grpc::Status status = reader_->Finish();
    MutexLock lock(&mu_);
    status_ = std::move(status);
    ended_ = true;
    cv_.SignalAll();
  }

  std::unique_ptr<v1::MapService::Stub> stub_;
  std::unique_ptr<grpc::ClientContext> context_;
  std::unique_ptr<grpc::ClientReader<v1::MapEvent>> reader_;
  std::thread thread_;
  Mutex mu_;
  CondVar cv_;
  // At most one event, waiting for the browser (see Read).
  std::deque<std::string> events_ ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  bool ended_ ABSL_GUARDED_BY(mu_) = false;
  grpc::Status status_ ABSL_GUARDED_BY(mu_);
};

// The API's map segment: a map name (storage::ValidateMapName's characters).
constexpr char kMap[] = "/api/maps/([A-Za-z0-9._-]{1,128})";
constexpr char kUnavailable[] = "the server is restarting its listener; try again";

}  // namespace

absl::StatusOr<std::unique_ptr<HttpGateway>> HttpGateway::Start(
    const Options& options, std::function<std::shared_ptr<grpc::Channel>()> channel) {
  const size_t colon = options.listen.rfind(':');
  int port = -1;
  if (colon == std::string::npos || colon == 0 || !absl::SimpleAtoi(options.listen.substr(colon + 1), &port) ||
      port < 0 || port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat("http_listen must be HOST:PORT, not '", options.listen, "'"));
  }
  std::string host = options.listen.substr(0, colon);
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  const bool tls = !options.tls_cert_file.empty() && !options.tls_key_file.empty();

  std::unique_ptr<HttpGateway> gateway(new HttpGateway());
  if (tls) {
    auto https = std::make_unique<httplib::SSLServer>(options.tls_cert_file.c_str(), options.tls_key_file.c_str());
    if (!https->is_valid()) {
      return absl::FailedPreconditionError("the viewer's HTTPS server could not load tls.cert_file and tls.key_file");
    }
    gateway->http_ = std::move(https);
  } else {
    gateway->http_ = std::make_unique<httplib::Server>();
  }
  httplib::Server& http = *gateway->http_;
  // Each event stream holds a thread for as long as it is open.
  const size_t threads = options.max_watchers + 8;
  http.new_task_queue = [threads] { return new httplib::ThreadPool(threads); };
  http.set_payload_max_length(64 << 10);  // requests are GETs: nothing big comes in
  http.set_read_timeout(std::chrono::seconds(10));
  http.set_write_timeout(std::chrono::seconds(10));

  // DNS rebinding: a web page the operator opens elsewhere may point a name of its own at
  // 127.0.0.1 and read a local viewer with the browser's help; only the Host header tells.
  // So a viewer that listens on this machine alone answers only requests addressed to a
  // loopback name. (One on the network has a token for that, when it needs one.)
  if (IsLoopbackHost(host)) {
    http.set_pre_routing_handler([](const httplib::Request& req, httplib::Response& res) {
      if (IsLoopbackHost(HostOf(req.get_header_value("Host")))) return httplib::Server::HandlerResponse::Unhandled;
      ReplyError(res, grpc::StatusCode::PERMISSION_DENIED,
                 "this viewer listens on this machine only: open it as localhost or 127.0.0.1 (a request for "
                 "another host name is how DNS rebinding reaches a local server)");
      return httplib::Server::HandlerResponse::Handled;
    });
  }

  for (const ViewerAsset& asset : ViewerAssets()) {
    http.Get(asset.path, [&asset](const httplib::Request&, httplib::Response& res) {
      Harden(res);
      res.set_content(asset.body.data(), asset.body.size(), asset.content_type);
    });
  }

  // A stub for one request, with its caller's token passed on; null (and the answer
  // written) when the request cannot be passed on.
  auto call = [channel](const httplib::Request& req, httplib::Response& res,
                        std::unique_ptr<grpc::ClientContext>* context) -> std::unique_ptr<v1::MapService::Stub> {
    const std::string authorization = req.get_header_value("Authorization");
    if (!PrintableAscii(authorization)) {
      ReplyError(res, grpc::StatusCode::UNAUTHENTICATED, "the Authorization header holds bytes no token has");
      return nullptr;
    }
    for (const char* param : {"page_token", "page_size"}) {
      if (!PrintableAscii(req.get_param_value(param))) {
        ReplyFieldError(res, param, absl::StrCat(param, " holds bytes it never has"));
        return nullptr;
      }
    }
    std::shared_ptr<grpc::Channel> ch = channel();
    if (ch == nullptr) {
      ReplyError(res, grpc::StatusCode::UNAVAILABLE, kUnavailable);
      return nullptr;
    }
    *context = std::make_unique<grpc::ClientContext>();
    if (!authorization.empty()) (*context)->AddMetadata("authorization", authorization);
    return v1::MapService::NewStub(ch);
  };

  http.Get("/api/maps", [call](const httplib::Request& req, httplib::Response& res) {
    std::unique_ptr<grpc::ClientContext> context;
    auto stub = call(req, res, &context);
    if (stub == nullptr) return;
    v1::ListMapsRequest request;
    request.set_page_token(req.get_param_value("page_token"));
    uint32_t page_size = 0;
    if (req.has_param("page_size") && !absl::SimpleAtoi(req.get_param_value("page_size"), &page_size)) {
      return ReplyFieldError(res, "page_size", "page_size must be a number");
    }
    request.set_page_size(page_size);
    v1::ListMapsResponse response;
    Reply(res, stub->ListMaps(context.get(), request, &response), response);
  });
  http.Get(absl::StrCat(kMap, "/stats"), [call](const httplib::Request& req, httplib::Response& res) {
    std::unique_ptr<grpc::ClientContext> context;
    auto stub = call(req, res, &context);
    if (stub == nullptr) return;
    v1::GetMapStatsRequest request;
    request.set_map(req.matches[1]);
    v1::MapStats response;
    Reply(res, stub->GetMapStats(context.get(), request, &response), response);
  });
  http.Get(absl::StrCat(kMap, "/graph"), [call](const httplib::Request& req, httplib::Response& res) {
    std::unique_ptr<grpc::ClientContext> context;
    auto stub = call(req, res, &context);
    if (stub == nullptr) return;
    v1::GetMapGraphRequest request;
    request.set_map(req.matches[1]);
    request.set_page_token(req.get_param_value("page_token"));
    uint32_t page_size = 0;
    if (req.has_param("page_size") && !absl::SimpleAtoi(req.get_param_value("page_size"), &page_size)) {
      return ReplyFieldError(res, "page_size", "page_size must be a number");
    }
    request.set_page_size(page_size);
    v1::MapGraph response;
    Reply(res, stub->GetMapGraph(context.get(), request, &response), response);
  });
  http.Get(absl::StrCat(kMap, "/landmarks/([0-9]{1,19})(\\.png)?"),
           [call](const httplib::Request& req, httplib::Response& res) {
             std::unique_ptr<grpc::ClientContext> context;
             auto stub = call(req, res, &context);
             if (stub == nullptr) return;
             v1::GetLandmarkRequest request;
             request.set_map(req.matches[1]);
             uint64_t id = 0;
             if (!absl::SimpleAtoi(req.matches[2].str(), &id)) {
               return ReplyFieldError(res, "id", "the landmark id must be a number");
             }
             request.set_id(id);
             v1::Landmark response;
             const grpc::Status status = stub->GetLandmark(context.get(), request, &response);
             if (status.ok() && req.matches[3].matched) {
               Harden(res);
               res.set_content(response.png(), "image/png");
               return;
             }
             Reply(res, status, response);
           });
  http.Get(absl::StrCat(kMap, "/watch"), [call](const httplib::Request& req, httplib::Response& res) {
    std::unique_ptr<grpc::ClientContext> context;
    auto stub = call(req, res, &context);
    if (stub == nullptr) return;
    auto stream = std::make_shared<EventStream>(std::move(stub), std::move(context), req.matches[1]);
    // A watch refused (no such map, a bad token, every watcher taken) is an HTTP error,
    // not an event stream that ends at once.
    if (std::optional<grpc::Status> refused = stream->Refused(std::chrono::seconds(10))) {
      return Reply(res, *refused, v1::MapEvent());
    }
    Harden(res);
    res.set_chunked_content_provider(
        "text/event-stream",
        [stream](size_t, httplib::DataSink& sink) {
          bool last = false;
          const std::string chunk = stream->Next(std::chrono::seconds(15), &last);
          if (!sink.write(chunk.data(), chunk.size())) return false;  // the browser went away
          if (last) sink.done();
          return true;
        },
        [stream](bool) mutable { stream.reset(); });  // cancels the watch
  });
  http.set_error_handler([](const httplib::Request&, httplib::Response& res) {
    if (!res.body.empty()) return;
    // httplib's own refusals (no route, a request too large or malformed): their status
    // stays, with a body of the API's form.
    const int status = res.status;
    ReplyError(res, status == 404 ? grpc::StatusCode::NOT_FOUND : grpc::StatusCode::INVALID_ARGUMENT,
               status == 404 ? "no such page: the API is under /api/maps" : absl::StrCat("HTTP ", status));
    res.status = status;
  });

  const int bound = port == 0 ? http.bind_to_any_port(host) : (http.bind_to_port(host, port) ? port : -1);
  if (bound < 0) {
    return absl::FailedPreconditionError(absl::StrCat("the viewer cannot listen on ", options.listen));
  }
  const std::string shown_host = host.find(':') != std::string::npos ? absl::StrCat("[", host, "]") : host;
  gateway->url_ = absl::StrCat(tls ? "https" : "http", "://", shown_host, ":", bound, "/");
  gateway->thread_ = std::thread([&http] { http.listen_after_bind(); });
  spdlog::info("viewer on {}", gateway->url_);
  return gateway;
}

HttpGateway::~HttpGateway() { Stop(); }

void HttpGateway::Stop() {
  if (http_ != nullptr) http_->stop();
  if (thread_.joinable()) thread_.join();
}

}  // namespace ratslam::server
