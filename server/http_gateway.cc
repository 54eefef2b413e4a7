#include "server/http_gateway.h"

#include <arpa/inet.h>
#include <sys/resource.h>
#include <sys/socket.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

#include <boost/asio/dispatch.hpp>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/thread_pool.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>

#include "absl/algorithm/container.h"
#include "absl/container/flat_hash_map.h"
#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "absl/time/time.h"
#include "common/field_error.h"
#include "common/mutex.h"
#include "google/protobuf/struct.pb.h"
#include "google/protobuf/util/json_util.h"
#include "google/rpc/status.pb.h"
#include "ratslam/v1/slam.grpc.pb.h"
#include "server/auth.h"
#include "server/status.h"
#include "server/viewer_assets.h"
#include "spdlog/spdlog.h"

namespace ratslam::server {

namespace beast = boost::beast;
namespace http = boost::beast::http;
namespace net = boost::asio;
using tcp = net::ip::tcp;

namespace {

constexpr char kJson[] = "application/json; charset=utf-8";
constexpr char kUnavailable[] = "the server is restarting its listener; try again";
// An event stream with nothing to send writes a comment this often, so that a proxy keeps
// it open.
constexpr auto kKeepAlive = std::chrono::seconds(15);
// A gRPC call made for a request: the longest a worker thread waits for it.
constexpr auto kCallDeadline = std::chrono::seconds(60);
// Threads for the gRPC calls of requests in progress (an event stream holds none: its
// watch is read on a thread of its own, bounded by the watcher limits).
constexpr int kCallThreads = 8;
// Bytes of the read buffer: headers may fill kMaxHeaderBytes, and a read takes what has
// come.
constexpr size_t kReadBufferBytes = 64 << 10;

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

using Response = http::response<http::string_body>;

// Headers every answer carries: nothing is framed, sniffed, cached or fetched from
// elsewhere.
template <class Message>
void Harden(Message& res) {
  res.set("X-Content-Type-Options", "nosniff");
  res.set("X-Frame-Options", "DENY");
  res.set(http::field::cache_control, "no-store");
  res.set("Content-Security-Policy",
          "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob:; connect-src 'self'; "
          "frame-ancestors 'none'");
}

std::shared_ptr<Response> MakeResponse(int status, absl::string_view content_type, std::string body) {
  auto res = std::make_shared<Response>();
  res->version(11);
  res->result(static_cast<unsigned>(status));
  Harden(*res);
  res->set(http::field::content_type, beast::string_view(content_type.data(), content_type.size()));
  res->body() = std::move(body);
  res->prepare_payload();
  return res;
}

std::shared_ptr<Response> ErrorResponse(const grpc::Status& status) {
  return MakeResponse(HttpStatus(status.error_code()), kJson, ErrorJson(status));
}

std::shared_ptr<Response> ErrorResponse(grpc::StatusCode code, const std::string& message) {
  return ErrorResponse(grpc::Status(code, message));
}

// A query parameter or path part the request's `field` comes from is wrong.
std::shared_ptr<Response> FieldErrorResponse(const std::string& field, const std::string& message) {
  return ErrorResponse(ToGrpcStatus(FieldError(field, message)));
}

std::shared_ptr<Response> Reply(const grpc::Status& status, const google::protobuf::Message& message) {
  if (!status.ok()) return ErrorResponse(status);
  return MakeResponse(200, kJson, ToJson(message));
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
bool PrintableAscii(absl::string_view s) {
  return std::all_of(s.begin(), s.end(), [](char c) { return c >= 0x20 && c <= 0x7e; });
}

// %XX decoded (and '+' as a space in a query); nullopt for a malformed escape.
std::optional<std::string> PercentDecode(absl::string_view s, bool query) {
  std::string out;
  out.reserve(s.size());
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%') {
      if (i + 2 >= s.size()) return std::nullopt;
      int value = 0;
      for (int k = 1; k <= 2; ++k) {
        const char c = s[i + k];
        const int digit = absl::ascii_isdigit(static_cast<unsigned char>(c)) ? c - '0'
                          : (c >= 'a' && c <= 'f')                           ? c - 'a' + 10
                          : (c >= 'A' && c <= 'F')                           ? c - 'A' + 10
                                                                             : -1;
        if (digit < 0) return std::nullopt;
        value = value * 16 + digit;
      }
      out.push_back(static_cast<char>(value));
      i += 2;
    } else {
      out.push_back(query && s[i] == '+' ? ' ' : s[i]);
    }
  }
  return out;
}

// A request's target taken apart: its decoded path segments and query parameters (the
// first of each name).
struct Target {
  std::vector<std::string> path;
  absl::flat_hash_map<std::string, std::string> params;
};

std::optional<Target> ParseTarget(absl::string_view target) {
  if (target.empty() || target.front() != '/') return std::nullopt;
  Target parsed;
  const size_t question = target.find('?');
  const absl::string_view path = target.substr(0, question);
  for (absl::string_view segment : absl::StrSplit(path.substr(1), '/')) {
    std::optional<std::string> decoded = PercentDecode(segment, false);
    if (!decoded) return std::nullopt;
    parsed.path.push_back(*std::move(decoded));
  }
  if (question != absl::string_view::npos) {
    for (absl::string_view pair : absl::StrSplit(target.substr(question + 1), '&', absl::SkipEmpty())) {
      const size_t equals = pair.find('=');
      std::optional<std::string> key = PercentDecode(pair.substr(0, equals), true);
      std::optional<std::string> value =
          PercentDecode(equals == absl::string_view::npos ? "" : pair.substr(equals + 1), true);
      if (!key || !value) return std::nullopt;
      parsed.params.try_emplace(*std::move(key), *std::move(value));
    }
  }
  return parsed;
}

// A WatchMap call on gRPC's callback API (no thread of its own). It reads one event at a
// time: the next only once the connection took the last (Take), so that gRPC's flow
// control holds the server back while the browser is slow, and the server coalesces what
// comes meanwhile or drops it for a resync, as for any slow watcher. `wake` is called (on a
// gRPC thread) whenever Take has something new. A hold keeps gRPC from finishing the call
// while Take may still start a read; it goes with the last read (a failed one, or any
// after Cancel). The stream keeps itself alive until gRPC is done with the call.
class EventStream final : public grpc::ClientReadReactor<v1::MapEvent> {
 public:
  struct Item {
    enum Kind { kNone, kEvent, kEnd } kind = kNone;
    std::string json;     // kEvent
    grpc::Status status;  // kEnd
  };

  static std::shared_ptr<EventStream> Start(std::unique_ptr<v1::MapService::Stub> stub,
                                            std::unique_ptr<grpc::ClientContext> context, const std::string& map,
                                            std::function<void()> wake) {
    std::shared_ptr<EventStream> stream(new EventStream(std::move(stub), std::move(context), std::move(wake)));
    stream->self_ = stream;
    stream->request_.set_map(map);
    stream->stub_->async()->WatchMap(stream->context_.get(), &stream->request_, stream.get());
    stream->AddHold();
    {
      MutexLock lock(&stream->mu_);
      stream->reading_ = true;
    }
    stream->StartRead(&stream->event_);
    stream->StartCall();
    return stream;
  }

  // Ends the call; Take starts no read after it.
  void Cancel() {
    bool release = false;
    {
      MutexLock lock(&mu_);
      cancelled_ = true;
      release = !reading_ && !released_;
      released_ = released_ || release;
    }
    context_->TryCancel();
    if (release) RemoveHold();
  }

  Item Take() {
    Item item;
    bool read = false;
    {
      MutexLock lock(&mu_);
      if (pending_) {
        // Converted here, on the connection's thread, not in OnReadDone on gRPC's: the
        // buffer is handed between them through gRPC, which ThreadSanitizer cannot see
        // into, and through mu_, which it can.
        item = Item{Item::kEvent, ToJson(event_), {}};
        pending_ = false;
        read = !cancelled_;
        reading_ = read;
      } else if (ended_ && !end_taken_) {
        end_taken_ = true;
        return Item{Item::kEnd, {}, status_};
      } else {
        return {};
      }
    }
    if (read) StartRead(&event_);  // the next, now that this one is taken
    return item;
  }

  void OnReadDone(bool ok) override {
    bool release = false;
    {
      MutexLock lock(&mu_);
      reading_ = false;
      pending_ = ok;
      release = (!ok || cancelled_) && !released_;
      released_ = released_ || release;
    }
    if (release) RemoveHold();  // OnDone may follow at once
    if (ok) wake_();
  }
  void OnDone(const grpc::Status& status) override {
    {
      MutexLock lock(&mu_);
      status_ = status;
      ended_ = true;
    }
    wake_();
    std::shared_ptr<EventStream> self = std::move(self_);  // may be the last reference: nothing after
  }

 private:
  EventStream(std::unique_ptr<v1::MapService::Stub> stub, std::unique_ptr<grpc::ClientContext> context,
              std::function<void()> wake)
      : stub_(std::move(stub)), context_(std::move(context)), wake_(std::move(wake)) {}

  std::unique_ptr<v1::MapService::Stub> stub_;
  std::unique_ptr<grpc::ClientContext> context_;
  v1::WatchMapRequest request_;
  v1::MapEvent event_;  // gRPC's while a read is in flight, then (pending_) the connection's
  const std::function<void()> wake_;
  std::shared_ptr<EventStream> self_;  // until OnDone
  Mutex mu_;
  bool pending_ ABSL_GUARDED_BY(mu_) = false;  // event_ holds one, for the connection
  bool reading_ ABSL_GUARDED_BY(mu_) = false;
  bool cancelled_ ABSL_GUARDED_BY(mu_) = false;
  bool released_ ABSL_GUARDED_BY(mu_) = false;  // the hold
  bool ended_ ABSL_GUARDED_BY(mu_) = false;
  bool end_taken_ ABSL_GUARDED_BY(mu_) = false;
  grpc::Status status_ ABSL_GUARDED_BY(mu_);
};

class ConnectionBase {
 public:
  virtual ~ConnectionBase() = default;
  // Closes the socket on the connection's strand; what is pending ends.
  virtual void Close() = 0;
};

}  // namespace

class HttpGateway::Impl : public std::enable_shared_from_this<HttpGateway::Impl> {
 public:
  Impl(const v1::ServerConfig& config, std::function<std::shared_ptr<grpc::Channel>()> channel)
      : limits_(config.limits()),
        channel_(std::move(channel)),
        acceptor_(net::make_strand(io_)),
        retry_(acceptor_.get_executor()) {}

  absl::Status Listen(const v1::ServerConfig& config);
  void Run();
  void Stop();

  const std::string& url() const { return url_; }
  size_t connections() {
    MutexLock lock(&mu_);
    return live_.size();
  }

  // A connection's place among those allowed (limits.max_http_connections, overall and
  // per host); given back when the connection goes.
  class Ticket {
   public:
    Ticket(std::shared_ptr<Impl> gateway, std::string host) : gateway_(std::move(gateway)), host_(std::move(host)) {}
    Ticket(Ticket&&) = default;
    Ticket& operator=(Ticket&&) = default;
    ~Ticket() {
      if (gateway_ != nullptr) gateway_->Leave(host_);
    }
    const std::string& host() const { return host_; }

   private:
    std::shared_ptr<Impl> gateway_;
    std::string host_;
  };

  // What the connections share.
  const v1::ServerConfig::Limits& limits() const { return limits_; }
  bool loopback_only() const { return loopback_only_; }
  net::thread_pool& calls() { return calls_; }
  std::shared_ptr<grpc::Channel> channel() const { return channel_(); }
  // False once Stop has begun: the connection is to close at once.
  bool Register(const std::shared_ptr<ConnectionBase>& connection) {
    MutexLock lock(&mu_);
    if (stopping_) return false;
    live_[connection.get()] = connection;
    return true;
  }
  void Unregister(ConnectionBase* connection) {
    MutexLock lock(&mu_);
    live_.erase(connection);
    if (live_.empty()) all_closed_.SignalAll();
  }

 private:
  void Accept();
  void OnAccept(const beast::error_code& ec, tcp::socket socket);
  // Why a connection from `host` cannot be taken now, or empty (then it is counted).
  std::string Admit(const std::string& host);
  void Leave(const std::string& host);

  const v1::ServerConfig::Limits limits_;
  const std::function<std::shared_ptr<grpc::Channel>()> channel_;
  net::io_context io_;
  std::optional<net::ssl::context> tls_;
  tcp::acceptor acceptor_;   // on a strand of its own, with retry_
  net::steady_timer retry_;  // accept again after the system refused one
  std::chrono::steady_clock::time_point refusal_logged_{};
  std::optional<net::executor_work_guard<net::io_context::executor_type>> work_;
  net::thread_pool calls_{kCallThreads};
  std::vector<std::thread> threads_;
  std::string url_;
  bool loopback_only_ = false;
  uint32_t max_connections_ = 0;  // limits.max_http_connections, within the descriptors
  std::atomic<bool> stopping_{false};

  Mutex mu_;
  CondVar all_closed_;
  uint32_t open_ ABSL_GUARDED_BY(mu_) = 0;
  absl::flat_hash_map<std::string, uint32_t> per_host_ ABSL_GUARDED_BY(mu_);
  absl::flat_hash_map<ConnectionBase*, std::weak_ptr<ConnectionBase>> live_ ABSL_GUARDED_BY(mu_);
};

namespace {

// One client connection: requests read one at a time, each answered before the next is
// read; or, once a watch is answered, an event stream until either side ends it.
// `Stream` is beast::tcp_stream or beast::ssl_stream<beast::tcp_stream>; every handler
// runs on the socket's strand.
template <class Stream>
class Connection final : public ConnectionBase, public std::enable_shared_from_this<Connection<Stream>> {
 public:
  static constexpr bool kTls = !std::is_same_v<Stream, beast::tcp_stream>;
  // Header fields of a request at most: parsed fields cost many times their bytes.
  static constexpr size_t kMaxFields = 100;

  Connection(HttpGateway::Impl& gateway, HttpGateway::Impl::Ticket ticket, Stream stream)
      : gateway_(gateway),
        ticket_(std::move(ticket)),
        stream_(std::move(stream)),
        buffer_(kReadBufferBytes),
        keepalive_(stream_.get_executor()),
        write_timer_(stream_.get_executor()) {}
  ~Connection() override { gateway_.Unregister(this); }

  void Run() {
    const bool registered = gateway_.Register(this->shared_from_this());
    net::dispatch(stream_.get_executor(), [self = this->shared_from_this(), registered] {
      if (!registered) return self->CloseNow();  // the gateway is stopping
      self->Begin();
    });
  }

  void Close() override {
    net::post(stream_.get_executor(), [self = this->shared_from_this()] { self->CloseNow(); });
  }

 private:
  using Self = Connection<Stream>;

  // What is kept of a request once its header is read: the parser and its fields go at
  // once, whatever the call or the stream that follows holds on to.
  struct Request {
    std::string target, host, authorization;
  };

  void Begin() {
    // The first request's time includes the TLS handshake.
    deadline_ = std::chrono::steady_clock::now() + RequestTimeout();
    if constexpr (kTls) {
      Lowest().expires_at(deadline_);
      stream_.async_handshake(net::ssl::stream_base::server,
                              [self = this->shared_from_this()](const beast::error_code& ec) {
                                if (ec || self->closed_) return self->CloseNow();
                                self->ReadRequest();
                              });
    } else {
      ReadRequest();
    }
  }

  beast::tcp_stream& Lowest() { return beast::get_lowest_layer(stream_); }
  std::chrono::seconds RequestTimeout() const {
    return std::chrono::seconds(gateway_.limits().http_request_timeout_s());
  }
  std::chrono::seconds WriteTimeout() const { return std::chrono::seconds(gateway_.limits().http_write_timeout_s()); }

  // The next request: whole, headers included, by the deadline, be it sent at once or a
  // byte at a time (a deadline per read would let a client that sends a byte now and then
  // hold the connection for good). For the first, the deadline Begin set; for the next,
  // the request timeout from the last answer.
  void ReadRequest() {
    parser_.emplace();
    parser_->header_limit(HttpGateway::kMaxHeaderBytes);
    parser_->body_limit(0);
    Lowest().expires_at(deadline_);
    http::async_read_header(
        stream_, buffer_, *parser_,
        [self = this->shared_from_this()](const beast::error_code& ec, size_t) { self->OnHeader(ec); });
  }

  void OnHeader(const beast::error_code& ec) {
    if (closed_) return;
    if (ec == http::error::header_limit || ec == http::error::buffer_overflow) return RefuseHeaders();
    if (ec == http::error::body_limit) return RefuseBody();
    if (ec) {
      parser_.reset();
      // A request the parser refuses gets an answer; a client gone, or too slow, none.
      if (ec.category() == beast::error_code(http::error::end_of_stream).category() &&
          ec != http::error::end_of_stream && ec != http::error::partial_message) {
        return WriteAndClose(ErrorResponse(grpc::StatusCode::INVALID_ARGUMENT,
                                           absl::StrCat("a malformed HTTP request (", ec.message(), ")")));
      }
      return CloseNow();
    }
    const http::request<http::empty_body>& req = parser_->get();
    keep_alive_ = req.keep_alive();
    if (static_cast<size_t>(std::distance(req.begin(), req.end())) > kMaxFields) return RefuseHeaders();
    if (req.method() != http::verb::get) {
      parser_.reset();
      auto res = ErrorResponse(grpc::StatusCode::UNIMPLEMENTED, "the viewer's API takes GET requests only");
      res->result(http::status::method_not_allowed);
      res->set(http::field::allow, "GET");
      return WriteAndClose(std::move(res));
    }
    // Nothing is read of a body: a GET has none, and a client that sends one is stopped
    // here, not read to the end. (One with a length is stopped by the parser's limit.)
    if (parser_->chunked()) return RefuseBody();
    Request request;
    request.target.assign(req.target().data(), req.target().size());
    const auto host = req[http::field::host];
    request.host.assign(host.data(), host.size());
    const auto authorization = req[http::field::authorization];
    request.authorization.assign(authorization.data(), authorization.size());
    parser_.reset();
    Route(request);
  }
  void RefuseHeaders() {
    parser_.reset();
    WriteAndClose(ErrorResponse(grpc::StatusCode::RESOURCE_EXHAUSTED,
                                absl::StrCat("the request's headers pass ", HttpGateway::kMaxHeaderBytes, " bytes or ",
                                             kMaxFields, " fields")),
                  http::status::request_header_fields_too_large);
  }
  void RefuseBody() {
    parser_.reset();
    auto res = ErrorResponse(grpc::StatusCode::INVALID_ARGUMENT, "the viewer's API takes GET requests without a body");
    res->result(http::status::payload_too_large);
    WriteAndClose(std::move(res));
  }

  void Route(const Request& req) {
    // DNS rebinding: a web page the operator opens elsewhere may point a name of its own at
    // 127.0.0.1 and read a local viewer with the browser's help; only the Host header
    // tells. So a viewer that listens on this machine alone answers only requests
    // addressed to a loopback name. (One on the network has a token for that.)
    if (gateway_.loopback_only() && !IsLoopbackHost(HostOf(req.host))) {
      return Write(ErrorResponse(grpc::StatusCode::PERMISSION_DENIED,
                                 "this viewer listens on this machine only: open it as localhost or 127.0.0.1 (a "
                                 "request for another host name is how DNS rebinding reaches a local server)"));
    }
    std::optional<Target> target = ParseTarget(req.target);
    if (!target) return Write(ErrorResponse(grpc::StatusCode::INVALID_ARGUMENT, "a malformed request target"));
    const std::string path = req.target.substr(0, req.target.find('?'));
    for (const ViewerAsset& asset : ViewerAssets()) {
      if (path == asset.path) return Write(MakeResponse(200, asset.content_type, std::string(asset.body)));
    }
    const std::vector<std::string>& p = target->path;
    const bool metrics = p.size() == 1 && p[0] == "metrics";
    if (!metrics && (p.size() < 2 || p[0] != "api" || p[1] != "maps")) {
      return Write(ErrorResponse(grpc::StatusCode::NOT_FOUND, "no such page: the API is under /api/maps"));
    }

    Call call;
    call.authorization = req.authorization;
    call.host = ticket_.host();
    call.params = std::move(target->params);
    if (!PrintableAscii(call.authorization)) {
      return Write(
          ErrorResponse(grpc::StatusCode::UNAUTHENTICATED, "the Authorization header holds bytes no token has"));
    }
    for (const char* param : {"page_token", "page_size"}) {
      if (!PrintableAscii(call.Param(param))) {
        return Write(FieldErrorResponse(param, absl::StrCat(param, " holds bytes it never has")));
      }
    }
    if (metrics) {
      call.kind = Call::kMetrics;
    } else if (p.size() == 2) {
      call.kind = Call::kListMaps;
    } else {
      call.map = p[2];
      // The name as it came: the service says what is wrong with it (INVALID_ARGUMENT),
      // unless gRPC could not even carry it.
      if (!PrintableAscii(call.map)) return Write(FieldErrorResponse("map", "the map name holds bytes it never has"));
      if (p.size() == 4 && p[3] == "stats") {
        call.kind = Call::kStats;
      } else if (p.size() == 4 && p[3] == "graph") {
        call.kind = Call::kGraph;
      } else if (p.size() == 4 && p[3] == "watch") {
        return Watch(std::move(call));
      } else if (p.size() == 5 && p[3] == "landmarks") {
        absl::string_view id = p[4];
        call.png = absl::ConsumeSuffix(&id, ".png");
        if (id.empty() || id.size() > 20 || !absl::c_all_of(id, absl::ascii_isdigit) ||
            !absl::SimpleAtoi(id, &call.id)) {
          return Write(FieldErrorResponse("id", "the landmark id must be a number"));
        }
        call.kind = Call::kLandmark;
      } else {
        return Write(ErrorResponse(grpc::StatusCode::NOT_FOUND, "no such page: the API is under /api/maps"));
      }
    }
    // The call blocks: it runs on the gateway's call threads, and its answer is written
    // back here.
    net::post(gateway_.calls(), [self = this->shared_from_this(), call = std::move(call)] {
      std::shared_ptr<Response> res = self->Answer(call);
      net::post(self->stream_.get_executor(), [self, res = std::move(res)] { self->Write(res); });
    });
  }

  // What a request asks of the services.
  struct Call {
    enum Kind { kListMaps, kStats, kGraph, kLandmark, kMetrics } kind = kListMaps;
    std::string authorization, host, map;
    absl::flat_hash_map<std::string, std::string> params;
    uint64_t id = 0;
    bool png = false;

    std::string Param(const std::string& name) const {
      auto it = params.find(name);
      return it == params.end() ? std::string() : it->second;
    }
    // A stub for the call, with its caller's token passed on and its context in
    // `*context`; null while the gRPC server is down.
    std::unique_ptr<v1::MapService::Stub> Stub(const std::shared_ptr<grpc::Channel>& channel,
                                               std::unique_ptr<grpc::ClientContext>* context, bool deadline) const {
      if (channel == nullptr) return nullptr;
      *context = std::make_unique<grpc::ClientContext>();
      if (!authorization.empty()) (*context)->AddMetadata("authorization", authorization);
      (*context)->AddMetadata(kHttpPeerMetadata, host);
      (*context)->AddMetadata(kInProcessMetadata, InProcessSecret());
      if (deadline) (*context)->set_deadline(std::chrono::system_clock::now() + kCallDeadline);
      return v1::MapService::NewStub(channel);
    }
  };

  // Runs on a call thread.
  std::shared_ptr<Response> Answer(const Call& call) {
    std::unique_ptr<grpc::ClientContext> context;
    std::unique_ptr<v1::MapService::Stub> stub = call.Stub(gateway_.channel(), &context, true);
    if (stub == nullptr) return ErrorResponse(grpc::StatusCode::UNAVAILABLE, kUnavailable);
    uint32_t page_size = 0;
    if ((call.kind == Call::kListMaps || call.kind == Call::kGraph) && call.params.contains("page_size") &&
        !absl::SimpleAtoi(call.Param("page_size"), &page_size)) {
      return FieldErrorResponse("page_size", "page_size must be a number");
    }
    switch (call.kind) {
      case Call::kListMaps: {
        v1::ListMapsRequest request;
        request.set_page_token(call.Param("page_token"));
        request.set_page_size(page_size);
        v1::ListMapsResponse response;
        return Reply(stub->ListMaps(context.get(), request, &response), response);
      }
      case Call::kStats: {
        v1::GetMapStatsRequest request;
        request.set_map(call.map);
        v1::MapStats response;
        return Reply(stub->GetMapStats(context.get(), request, &response), response);
      }
      case Call::kGraph: {
        v1::GetMapGraphRequest request;
        request.set_map(call.map);
        request.set_page_token(call.Param("page_token"));
        request.set_page_size(page_size);
        v1::MapGraph response;
        return Reply(stub->GetMapGraph(context.get(), request, &response), response);
      }
      case Call::kLandmark: {
        v1::GetLandmarkRequest request;
        request.set_map(call.map);
        request.set_id(call.id);
        v1::Landmark response;
        const grpc::Status status = stub->GetLandmark(context.get(), request, &response);
        if (status.ok() && call.png) return MakeResponse(200, "image/png", response.png());
        return Reply(status, response);
      }
      case Call::kMetrics: {
        v1::Metrics response;
        const grpc::Status status = stub->GetMetrics(context.get(), v1::GetMetricsRequest(), &response);
        if (status.ok()) return MakeResponse(200, "text/plain; version=0.0.4; charset=utf-8", response.text());
        return Reply(status, response);
      }
    }
    return ErrorResponse(grpc::StatusCode::INTERNAL, "unknown call");
  }

  void Write(std::shared_ptr<Response> res) {
    if (closed_) return;
    res->keep_alive(keep_alive_);
    response_ = std::move(res);
    Lowest().expires_after(WriteTimeout());
    http::async_write(stream_, *response_, [self = this->shared_from_this()](const beast::error_code& ec, size_t) {
      self->response_.reset();
      if (ec || self->closed_) return self->CloseNow();
      if (!self->keep_alive_) return self->Linger();
      self->deadline_ = std::chrono::steady_clock::now() + self->RequestTimeout();
      self->ReadRequest();
    });
  }
  void WriteAndClose(std::shared_ptr<Response> res, std::optional<http::status> status = std::nullopt) {
    if (status) res->result(*status);
    keep_alive_ = false;
    Write(std::move(res));
  }

  // After a last answer the sending side is shut, and what the client still sends is read
  // and dropped for at most a second and a MiB: closing with unread bytes would send a
  // reset, which can discard the answer before the client reads it.
  void Linger() {
    beast::error_code ignored;
    Lowest().socket().shutdown(tcp::socket::shutdown_send, ignored);
    Lowest().expires_after(std::chrono::seconds(1));
    LingerRead(0);
  }
  void LingerRead(size_t dropped) {
    Lowest().async_read_some(net::buffer(discard_),
                             [self = this->shared_from_this(), dropped](const beast::error_code& ec, size_t n) {
                               if (ec || self->closed_ || dropped + n > (1u << 20)) return self->CloseNow();
                               self->LingerRead(dropped + n);
                             });
  }

  // ---------------------------------------------------------------- the event stream
  // The watch's first item decides the answer: a refusal (no such map, a bad token, every
  // watcher place taken) is an HTTP error, an event opens the stream.
  void Watch(Call call) {
    std::unique_ptr<grpc::ClientContext> context;
    std::unique_ptr<v1::MapService::Stub> stub = call.Stub(gateway_.channel(), &context, false);
    if (stub == nullptr) return Write(ErrorResponse(grpc::StatusCode::UNAVAILABLE, kUnavailable));
    std::weak_ptr<Self> weak = this->shared_from_this();
    events_ = EventStream::Start(std::move(stub), std::move(context), call.map, [weak] {
      if (std::shared_ptr<Self> connection = weak.lock()) {
        net::post(connection->stream_.get_executor(), [connection] { connection->Pump(); });
      }
    });
    ArmKeepAlive();
  }

  // Sends what the watch has, one write at a time.
  void Pump() {
    if (closed_ || events_ == nullptr || writing_) return;
    EventStream::Item item = events_->Take();
    switch (item.kind) {
      case EventStream::Item::kNone:
        return;
      case EventStream::Item::kEvent:
        return Send(absl::StrCat("data: ", item.json, "\n\n"), false);
      case EventStream::Item::kEnd:
        if (!streaming_) {
          // Refused before any event: an answer like any other, and the connection goes on.
          EndWatch();
          return Write(ErrorResponse(item.status));
        }
        return Send(absl::StrCat("event: end\ndata: ", ErrorJson(item.status), "\n\n"), true);
    }
  }

  // The timer holds the connection while it waits for the watch's first item (nothing
  // else does then). A timer already due when the watch ended, or another began, is told
  // by its generation.
  void ArmKeepAlive() {
    const uint64_t generation = ++keepalive_generation_;
    keepalive_.expires_after(kKeepAlive);
    keepalive_.async_wait([self = this->shared_from_this(), generation](const beast::error_code& ec) {
      if (ec || self->closed_ || generation != self->keepalive_generation_ || self->events_ == nullptr) return;
      if (!self->writing_) self->Send(": keep-alive\n\n", false);
      self->ArmKeepAlive();
    });
  }

  // The watch is over: its call cancelled, its keep-alive stopped.
  void EndWatch() {
    ++keepalive_generation_;
    keepalive_.cancel();
    if (events_ != nullptr) events_->Cancel();
    events_.reset();
  }

  // Writes `chunk` as the stream's next, the response's header first; then the last
  // chunk and the close when `last`. While the stream runs, the socket's own timers are
  // off (a read stays pending, WatchPeer) and each write has write_timer_.
  void Send(std::string chunk, bool last) {
    writing_ = true;
    chunk_ = std::move(chunk);
    if (!streaming_) {
      streaming_ = true;
      head_.emplace(http::status::ok, 11);
      Harden(*head_);
      head_->set(http::field::content_type, "text/event-stream");
      head_->chunked(true);
      head_->keep_alive(false);
      serializer_.emplace(*head_);
      Lowest().expires_never();
      ArmWriteTimer();
      http::async_write_header(stream_, *serializer_,
                               [self = this->shared_from_this(), last](const beast::error_code& ec, size_t) {
                                 if (ec || self->closed_) return self->CloseNow();
                                 self->WatchPeer();
                                 self->SendChunk(last);
                               });
      return;
    }
    SendChunk(last);
  }
  void SendChunk(bool last) {
    ArmWriteTimer();
    net::async_write(stream_, http::make_chunk(net::buffer(chunk_)),
                     [self = this->shared_from_this(), last](const beast::error_code& ec, size_t) {
                       if (ec || self->closed_) return self->CloseNow();
                       if (last) {
                         net::async_write(self->stream_, http::make_chunk_last(),
                                          [self](const beast::error_code&, size_t) { self->CloseNow(); });
                         return;
                       }
                       ++self->write_generation_;  // this write is done: its timer is void
                       self->writing_ = false;
                       self->Pump();
                     });
  }
  void ArmWriteTimer() {
    const uint64_t generation = ++write_generation_;
    write_timer_.expires_after(WriteTimeout());
    write_timer_.async_wait(
        [weak = std::weak_ptr<Self>(this->shared_from_this()), generation](const beast::error_code& ec) {
          std::shared_ptr<Self> self = weak.lock();
          if (ec || self == nullptr || generation != self->write_generation_) return;
          self->CloseNow();  // the client took no event for http_write_timeout_s
        });
  }

  // While the stream runs, a read stays pending, so that a browser that closes is seen at
  // once, not at the next write: its watch ends and its places are free again. What a
  // client sends meanwhile is dropped.
  void WatchPeer() {
    stream_.async_read_some(net::buffer(discard_),
                            [self = this->shared_from_this()](const beast::error_code& ec, size_t) {
                              if (ec || self->closed_) return self->CloseNow();
                              self->WatchPeer();
                            });
  }

  void CloseNow() {
    if (closed_) return;
    closed_ = true;
    write_timer_.cancel();
    EndWatch();  // gives the watch's places back now
    beast::error_code ignored;
    Lowest().socket().shutdown(tcp::socket::shutdown_both, ignored);
    Lowest().close();
  }

  HttpGateway::Impl& gateway_;
  HttpGateway::Impl::Ticket ticket_;
  Stream stream_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::empty_body>> parser_;
  std::chrono::steady_clock::time_point deadline_;  // for the request being read
  std::shared_ptr<Response> response_;              // being written
  bool keep_alive_ = true;
  bool closed_ = false;
  // The event stream.
  bool streaming_ = false, writing_ = false;
  std::shared_ptr<EventStream> events_;
  std::optional<http::response<http::empty_body>> head_;
  std::optional<http::response_serializer<http::empty_body>> serializer_;
  std::string chunk_;
  net::steady_timer keepalive_;
  uint64_t keepalive_generation_ = 0;
  net::steady_timer write_timer_;
  uint64_t write_generation_ = 0;
  std::array<char, 4096> discard_{};  // what a client sends that is not read
};

// The client's address, an IPv4 one as such when it came mapped into IPv6.
std::string RemoteHost(const tcp::socket& socket) {
  beast::error_code ec;
  net::ip::address address = socket.remote_endpoint(ec).address();
  if (ec) return "unknown";
  if (address.is_v6() && address.to_v6().is_v4_mapped()) {
    address = net::ip::make_address_v4(net::ip::v4_mapped, address.to_v6());
  }
  return address.to_string();
}

}  // namespace

absl::Status HttpGateway::Impl::Listen(const v1::ServerConfig& config) {
  const std::string& listen = config.http_listen();
  const size_t colon = listen.rfind(':');
  int port = -1;
  if (colon == std::string::npos || colon == 0 || !absl::SimpleAtoi(listen.substr(colon + 1), &port) || port < 0 ||
      port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat("http_listen must be HOST:PORT, not '", listen, "'"));
  }
  std::string host = listen.substr(0, colon);
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  beast::error_code ec;
  const net::ip::address address = net::ip::make_address(host == "localhost" ? "127.0.0.1" : host, ec);
  if (ec) {
    return absl::InvalidArgumentError(
        absl::StrCat("http_listen must name an IP address (or localhost) and a port, not '", listen, "'"));
  }
  loopback_only_ = IsLoopbackHost(host);

  const bool tls = config.tls().has_cert_file() && config.tls().has_key_file();
  if (tls) {
    tls_.emplace(net::ssl::context::tls_server);
    tls_->set_options(net::ssl::context::default_workarounds | net::ssl::context::no_sslv2 |
                      net::ssl::context::no_sslv3 | net::ssl::context::no_tlsv1 | net::ssl::context::no_tlsv1_1);
    tls_->use_certificate_chain_file(config.tls().cert_file(), ec);
    if (!ec) tls_->use_private_key_file(config.tls().key_file(), net::ssl::context::pem, ec);
    if (ec) {
      return absl::FailedPreconditionError(
          absl::StrCat("the viewer's HTTPS server could not load tls.cert_file and tls.key_file: ", ec.message()));
    }
  }

  // SO_REUSEADDR lets a restarted server bind past connections left in TIME_WAIT, and no
  // more: unlike SO_REUSEPORT, it never lets a second listener share the port, so another
  // server (or anyone) already on it is an error here, not a listener that gets half the
  // browsers and their tokens.
  const tcp::endpoint endpoint(address, static_cast<uint16_t>(port));
  acceptor_.open(endpoint.protocol(), ec);
  if (!ec) acceptor_.set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) acceptor_.bind(endpoint, ec);
  if (!ec) acceptor_.listen(net::socket_base::max_listen_connections, ec);
  if (ec) {
    return absl::FailedPreconditionError(absl::StrCat("the viewer cannot listen on ", listen, ": ", ec.message()));
  }
  const int bound = acceptor_.local_endpoint(ec).port();
  // "localhost" is bound as 127.0.0.1 and shown so: a browser that tries ::1 first would
  // reach whoever else listens there on the same port.
  const std::string bound_host = host == "localhost" ? "127.0.0.1" : host;
  const std::string shown_host =
      bound_host.find(':') != std::string::npos ? absl::StrCat("[", bound_host, "]") : bound_host;
  url_ = absl::StrCat(tls ? "https" : "http", "://", shown_host, ":", bound, "/");

  // Connections hold descriptors, which gRPC needs too: the viewer never takes more than a
  // quarter of those the process may open.
  max_connections_ = limits_.max_http_connections();
  rlimit nofile{};
  if (getrlimit(RLIMIT_NOFILE, &nofile) == 0 && nofile.rlim_cur != RLIM_INFINITY) {
    const auto quarter = static_cast<uint32_t>(std::min<rlim_t>(nofile.rlim_cur / 4, UINT32_MAX));
    if (quarter < max_connections_) {
      spdlog::warn(
          "the viewer takes at most {} connections, a quarter of the {} descriptors allowed "
          "(limits.max_http_connections is {})",
          quarter, nofile.rlim_cur, max_connections_);
      max_connections_ = std::max<uint32_t>(quarter, 1);
    }
  }
  return absl::OkStatus();
}

void HttpGateway::Impl::Run() {
  work_.emplace(io_.get_executor());
  Accept();
  // One thread waits on every connection; a second keeps TLS handshakes from holding up the
  // rest.
  for (int i = 0; i < 2; ++i) threads_.emplace_back([this] { io_.run(); });
  spdlog::debug("HTTP gateway listening at {}", url_);  // the program prints "viewer on URL"
}

void HttpGateway::Impl::Accept() {
  acceptor_.async_accept(net::make_strand(io_),
                         [self = shared_from_this()](const beast::error_code& ec, tcp::socket socket) {
                           self->OnAccept(ec, std::move(socket));
                         });
}

void HttpGateway::Impl::OnAccept(const beast::error_code& ec, tcp::socket socket) {
  if (stopping_ || ec == net::error::operation_aborted) {
    beast::error_code ignored;
    socket.close(ignored);
    return;
  }
  if (ec) {
    // Out of descriptors (or memory): what waits in the backlog costs none of ours. Try
    // again shortly rather than spinning, and say so now and then.
    const auto now = std::chrono::steady_clock::now();
    if (now - refusal_logged_ > std::chrono::seconds(10)) {
      refusal_logged_ = now;
      spdlog::warn("the viewer cannot accept a connection ({}); trying again", ec.message());
    }
    retry_.expires_after(std::chrono::milliseconds(100));
    retry_.async_wait([self = shared_from_this()](const beast::error_code& wait) {
      if (!wait && !self->stopping_) self->Accept();
    });
    return;
  }
  const std::string host = RemoteHost(socket);
  if (std::string refused = Admit(host); !refused.empty()) {
    // Answered without waiting and closed: a refused connection holds nothing. (Over TLS
    // there is no plain answer to give.)
    if (!tls_) {
      const std::string body = ErrorJson(grpc::Status(grpc::StatusCode::UNAVAILABLE, refused));
      const std::string reply =
          absl::StrCat("HTTP/1.1 503 Service Unavailable\r\nContent-Type: ", kJson,
                       "\r\nRetry-After: 1\r\nConnection: close\r\nContent-Length: ", body.size(), "\r\n\r\n", body);
      (void)::send(socket.native_handle(), reply.data(), reply.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
    }
    beast::error_code ignored;
    socket.close(ignored);
    return Accept();
  }
  Ticket ticket(shared_from_this(), host);
  beast::error_code ignored;
  socket.set_option(tcp::no_delay(true), ignored);
  if (tls_) {
    std::make_shared<Connection<beast::ssl_stream<beast::tcp_stream>>>(
        *this, std::move(ticket), beast::ssl_stream<beast::tcp_stream>(beast::tcp_stream(std::move(socket)), *tls_))
        ->Run();
  } else {
    std::make_shared<Connection<beast::tcp_stream>>(*this, std::move(ticket), beast::tcp_stream(std::move(socket)))
        ->Run();
  }
  Accept();
}

std::string HttpGateway::Impl::Admit(const std::string& host) {
  MutexLock lock(&mu_);
  if (open_ >= max_connections_) {
    return absl::StrCat("the viewer has its limit of ", max_connections_,
                        " connections open (limits.max_http_connections); try again");
  }
  uint32_t& from_host = per_host_[host];
  if (from_host >= limits_.max_http_connections_per_host()) {
    if (from_host == 0) per_host_.erase(host);
    return absl::StrCat("this host has its limit of ", limits_.max_http_connections_per_host(),
                        " connections to the viewer open (limits.max_http_connections_per_host)");
  }
  ++from_host;
  ++open_;
  return "";
}

void HttpGateway::Impl::Leave(const std::string& host) {
  MutexLock lock(&mu_);
  --open_;
  if (auto it = per_host_.find(host); it != per_host_.end() && --it->second == 0) per_host_.erase(it);
}

void HttpGateway::Impl::Stop() {
  {
    MutexLock lock(&mu_);
    if (stopping_) return;
    stopping_ = true;  // under the lock: a connection registering after this closes itself
  }
  net::post(acceptor_.get_executor(), [self = shared_from_this()] {
    beast::error_code ignored;
    self->acceptor_.close(ignored);
    self->retry_.cancel();
  });
  std::vector<std::shared_ptr<ConnectionBase>> open;
  {
    MutexLock lock(&mu_);
    for (const auto& [raw, weak] : live_) {
      if (std::shared_ptr<ConnectionBase> connection = weak.lock()) open.push_back(std::move(connection));
    }
  }
  for (const auto& connection : open) connection->Close();
  open.clear();
  {
    // Every connection goes once what it has pending ends (a call in flight, at most its
    // deadline); then none can post another call.
    MutexLock lock(&mu_);
    const absl::Time give_up = absl::Now() + absl::FromChrono(kCallDeadline + std::chrono::seconds(5));
    while (!live_.empty() && absl::Now() < give_up) all_closed_.WaitWithTimeout(&mu_, give_up - absl::Now());
    if (!live_.empty()) spdlog::warn("the viewer stopped with {} connections still open", live_.size());
  }
  calls_.join();
  work_.reset();
  for (std::thread& thread : threads_) thread.join();
  threads_.clear();
}

absl::StatusOr<std::unique_ptr<HttpGateway>> HttpGateway::Start(
    const v1::ServerConfig& config, std::function<std::shared_ptr<grpc::Channel>()> channel) {
  auto impl = std::make_shared<Impl>(config, std::move(channel));
  if (absl::Status s = impl->Listen(config); !s.ok()) return s;
  impl->Run();
  return std::unique_ptr<HttpGateway>(new HttpGateway(std::move(impl)));
}

HttpGateway::~HttpGateway() { Stop(); }

const std::string& HttpGateway::url() const { return impl_->url(); }
size_t HttpGateway::connections() const { return impl_->connections(); }
void HttpGateway::Stop() { impl_->Stop(); }

}  // namespace ratslam::server
