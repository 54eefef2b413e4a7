// The C++ client of the map server: one MapClient per server, one Session per stream.
//
//   auto client = ratslam::client::MapClient::Connect("127.0.0.1:50051", {}).value();
//   auto session = client->OpenSession(open).value();         // v1::OpenSession
//   session->Send(frame);                                     // v1::Frame, any number
//   v1::PoseUpdate pose; while (session->Receive(&pose)) ...  // one per frame, in order
//   session->CloseSend(); absl::Status s = session->Finish();
//
// Send and Receive may run on two threads at once (pipelining); each alone is not
// thread-safe. Errors come back as absl::Status with the server's code and message.
#ifndef RATSLAM_CLIENT_MAP_CLIENT_H_
#define RATSLAM_CLIENT_MAP_CLIENT_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "ratslam/v1/slam.grpc.pb.h"

namespace ratslam::client {

struct ClientOptions {
  // Sent with every call as "authorization: Bearer TOKEN" when not empty.
  std::string access_token;
  // TLS: the PEM file of the certificate authority that signed the server's certificate.
  // Empty: plaintext (loopback and trusted networks only).
  std::string tls_ca_file;
  // The name the server's certificate is for, when it is not the address's host.
  std::string tls_server_name;
  // TLS without checking the server's certificate at all (tls_ca_file and
  // tls_server_name are then ignored). Only for a health probe of a server on the same
  // host, which sends nothing secret and only asks whether it serves (ratslam-client
  // health --server-config, the Docker image's HEALTHCHECK); never for maps or frames.
  bool tls_without_verification = false;
  // Largest message either way, bytes.
  int max_message_bytes = 64 << 20;
  // After a failed connection, gRPC waits before it tries the server again: 1 s, growing
  // to 2 minutes. A client that must be back soon after a restart (a robot) caps it here,
  // milliseconds; 0 keeps gRPC's.
  int max_reconnect_backoff_ms = 0;
};

// The same code and message, and the status's details (a google.rpc.BadRequest naming the
// field at fault, on INVALID_ARGUMENT) as payloads keyed by type URL
// (common/field_error.h reads them).
absl::Status FromGrpc(const grpc::Status& status);

// `status` for a person: "CODE: message" (absl's ToString would print the binary
// payloads too).
std::string StatusText(const absl::Status& status);

class Session {
 public:
  ~Session();  // cancels the stream if it has not finished
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;

  const v1::SessionOpened& opened() const { return opened_; }

  // Sends a frame; blocks while the server pushes back. False when the stream has ended
  // (Finish says why). The second form does not copy the frame (its image may be
  // megabytes): it lends its buffers to the request and leaves `*frame` as it was.
  bool Send(const v1::Frame& frame);
  bool Send(v1::Frame* frame);
  // The next frame's reply; false when there are no more.
  bool Receive(v1::PoseUpdate* update);
  // No more frames: the server answers the queued ones and ends the session cleanly.
  // Calling it again does nothing; Send after it returns false.
  bool CloseSend();
  // After Receive returned false: how the stream ended (the same answer every call).
  absl::Status Finish();

 private:
  friend class MapClient;
  Session() = default;
  std::unique_ptr<grpc::ClientContext> context_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::StreamRequest, v1::StreamResponse>> stream_;
  v1::SessionOpened opened_;
  v1::StreamRequest request_;
  v1::StreamResponse response_;
  bool send_closed_ = false;
  bool finished_ = false;
  absl::Status finish_status_;
};

// A WatchMap call: the map's changes, one event at a time, until cancelled.
class Watch {
 public:
  ~Watch();  // cancels the call if it has not finished
  Watch(const Watch&) = delete;
  Watch& operator=(const Watch&) = delete;

  // The next event (the first is the resync that MapClient::WatchMap waited for); false
  // when the watch has ended (Finish says why). Blocks until one comes.
  bool Next(v1::MapEvent* event);
  // Ends the watch from any thread: Next then returns false.
  void Cancel();
  // After Next returned false: how the watch ended (CANCELLED after Cancel).
  absl::Status Finish();

 private:
  friend class MapClient;
  Watch() = default;
  std::unique_ptr<grpc::ClientContext> context_;
  std::unique_ptr<grpc::ClientReader<v1::MapEvent>> reader_;
  std::optional<v1::MapEvent> first_;
  bool finished_ = false;
  absl::Status finish_status_;
};

class MapClient {
 public:
  // Makes the channel; the first call connects. InvalidArgument for an unreadable CA file.
  static absl::StatusOr<std::unique_ptr<MapClient>> Connect(const std::string& address, const ClientOptions& options);

  // Opens a stream and its session (the first reply); the server's error otherwise.
  absl::StatusOr<std::unique_ptr<Session>> OpenSession(const v1::OpenSession& open);

  absl::StatusOr<v1::MapInfo> CreateMap(const std::string& name, const v1::RatSlamOptions& options);
  absl::StatusOr<std::vector<v1::MapInfo>> ListMaps();
  absl::StatusOr<v1::MapInfo> GetMap(const std::string& name);
  absl::Status DeleteMap(const std::string& name);
  absl::StatusOr<v1::MapStats> GetMapStats(const std::string& name);
  // The server's metrics in Prometheus's text format (MapService.GetMetrics).
  absl::StatusOr<std::string> GetMetrics();
  // The map as a map database file. The server's SHA-256 of it is checked on arrival
  // (DATA_LOSS if it differs) and given in `sha256` when asked, to send with an import
  // (empty from a server too old to send one).
  absl::StatusOr<std::string> ExportMap(const std::string& name, std::string* sha256 = nullptr);
  // Uploads a map database file; with `sha256` (an export's), the server refuses a file
  // that differs from it (DATA_LOSS).
  absl::StatusOr<v1::MapInfo> ImportMap(const std::string& bytes, const std::string& name, bool replace,
                                        const std::string& sha256 = "");
  // Which place of `map` one image shows; `rival_ratio` as LocalizeRequest's (0: 0.8).
  absl::StatusOr<v1::LocalizeResponse> Localize(const std::string& map, const v1::Image& image, double rival_ratio = 0);
  // The same with the frames before it (LocalizeRequest.previous) and up to
  // `max_candidates` ranked places (0: the server's 5).
  absl::StatusOr<v1::LocalizeResponse> Localize(const std::string& map, const v1::Image& image,
                                                const std::vector<v1::SequenceFrame>& previous,
                                                uint32_t max_candidates);
  // One page of the map's content (GetMapGraph): `page_token` empty for the first.
  absl::StatusOr<v1::MapGraph> GetMapGraphPage(const std::string& map, const std::string& page_token = "",
                                               uint32_t page_size = 0);
  // Every page of one paging, joined into one MapGraph (its map_version the last page's).
  absl::StatusOr<v1::MapGraph> GetMapGraph(const std::string& map, uint32_t page_size = 0);
  // Watches `map` (WatchMap); waits for the first event, so that a map that does not exist,
  // a bad token or a server at its limit is the error here.
  absl::StatusOr<std::unique_ptr<Watch>> WatchMap(const std::string& map);
  // One landmark with its template as a PNG; `scale` 0 for the automatic one.
  absl::StatusOr<v1::Landmark> GetLandmark(const std::string& map, uint64_t id, uint32_t scale = 0);
  // The standard gRPC health check of the whole server: true when SERVING.
  absl::StatusOr<bool> Healthy();

 private:
  MapClient() = default;
  std::unique_ptr<grpc::ClientContext> NewContext() const;

  ClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::SlamService::Stub> slam_;
  std::unique_ptr<v1::MapService::Stub> maps_;
};

}  // namespace ratslam::client

#endif  // RATSLAM_CLIENT_MAP_CLIENT_H_
