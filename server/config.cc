#include "server/config.h"

#include <algorithm>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "core/options.h"
#include "storage/open_map_store.h"

namespace ratslam::server {
namespace {}  // namespace

absl::StatusOr<ServerConfig> LoadServerConfig(const std::string& path) {
  RATSLAM_ASSIGN_OR_RETURN(const std::string text, ReadFileToString(path));
  ServerConfig config;
  RATSLAM_RETURN_IF_ERROR(ParseTextStrict(text, path, &config));
  return config;
}

absl::Status ValidateServerConfig(const ServerConfig& config) {
  const std::string& listen = config.listen();
  const size_t colon = listen.rfind(':');
  uint32_t port = 0;
  if (colon == std::string::npos || colon == 0 || !absl::SimpleAtoi(listen.substr(colon + 1), &port) || port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat("listen must be HOST:PORT (port 0 to 65535), not '", listen, "'"));
  }
  if (config.db().empty()) return absl::InvalidArgumentError("db must name the map database file");
  if (absl::Status s = ValidateOptions(config.default_options()); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("default_options.", s.message()));
  }
  RATSLAM_RETURN_IF_ERROR(storage::ValidateStoreOptions(config.store()));
  if (config.store().has_postgresql() && !config.has_advertise_address()) {
    const std::string host = listen.substr(0, colon);
    if (host == "0.0.0.0" || host == "[::]" || host == "::") {
      return absl::InvalidArgumentError(
          absl::StrCat("listening on ", listen,
                       " with maps in PostgreSQL: set advertise_address to the HOST:PORT where the other "
                       "servers reach this one"));
    }
  }
  const ServerConfig::Limits& l = config.limits();
  if (l.max_message_bytes() < 1024) return absl::InvalidArgumentError("limits.max_message_bytes must be at least 1024");
  if (l.max_sessions() == 0) return absl::InvalidArgumentError("limits.max_sessions must be at least 1");
  if (l.max_sessions_per_host() == 0) {
    return absl::InvalidArgumentError("limits.max_sessions_per_host must be at least 1");
  }
  if (l.max_maps() == 0) return absl::InvalidArgumentError("limits.max_maps must be at least 1");
  if (l.import_timeout_s() == 0) return absl::InvalidArgumentError("limits.import_timeout_s must be at least 1");
  if (l.max_map_threads() == 0) return absl::InvalidArgumentError("limits.max_map_threads must be at least 1");
  for (const auto& [value, key] : {std::pair{l.keepalive_s(), "keepalive_s"},
                                   {l.max_connection_idle_s(), "max_connection_idle_s"},
                                   {l.max_streams_per_connection(), "max_streams_per_connection"},
                                   {l.grpc_memory_mib(), "grpc_memory_mib"},
                                   {l.max_concurrent_imports(), "max_concurrent_imports"},
                                   {l.max_concurrent_exports(), "max_concurrent_exports"},
                                   {l.max_concurrent_localize(), "max_concurrent_localize"},
                                   {l.max_concurrent_map_reads(), "max_concurrent_map_reads"},
                                   {l.max_watchers(), "max_watchers"},
                                   {l.max_watchers_per_host(), "max_watchers_per_host"},
                                   {l.max_http_connections(), "max_http_connections"},
                                   {l.max_http_connections_per_host(), "max_http_connections_per_host"},
                                   {l.http_request_timeout_s(), "http_request_timeout_s"},
                                   {l.http_write_timeout_s(), "http_write_timeout_s"},
                                   {l.forwarded_call_timeout_s(), "forwarded_call_timeout_s"}}) {
    if (value == 0) return absl::InvalidArgumentError(absl::StrCat("limits.", key, " must be at least 1"));
  }
  if (l.grpc_memory_mib() < 64) return absl::InvalidArgumentError("limits.grpc_memory_mib must be at least 64");
  if (l.max_watch_event_bytes() < 4096) {
    return absl::InvalidArgumentError("limits.max_watch_event_bytes must be at least 4096");
  }
  for (const auto& [value, key] : {std::pair{l.keepalive_s(), "keepalive_s"},
                                   {l.max_connection_idle_s(), "max_connection_idle_s"},
                                   {l.session_idle_timeout_s(), "session_idle_timeout_s"},
                                   {l.http_request_timeout_s(), "http_request_timeout_s"},
                                   {l.http_write_timeout_s(), "http_write_timeout_s"},
                                   {l.forwarded_call_timeout_s(), "forwarded_call_timeout_s"}}) {
    if (value > 86400)
      return absl::InvalidArgumentError(absl::StrCat("limits.", key, " must be at most 86400 (a day)"));
  }
  if (l.grpc_memory_mib() > (1u << 20))
    return absl::InvalidArgumentError("limits.grpc_memory_mib must be at most 1048576");
  if (absl::Status s = CheckOptionsWithinLimits(config.default_options(), l); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("default_options: ", s.message()));
  }
  if (l.queue_depth() == 0 || l.queue_depth() > 4096) {
    return absl::InvalidArgumentError("limits.queue_depth must be in [1, 4096]");
  }
  if (l.max_image_pixels() == 0) return absl::InvalidArgumentError("limits.max_image_pixels must be at least 1");
  if (l.max_frames_per_commit() == 0)
    return absl::InvalidArgumentError("limits.max_frames_per_commit must be at least 1");
  if (config.tls().has_cert_file() != config.tls().has_key_file()) {
    return absl::InvalidArgumentError("tls.cert_file and tls.key_file go together");
  }
  return absl::OkStatus();
}

uint32_t MapThreads(const RatSlamOptions& options) {
  return 1 + static_cast<uint32_t>(std::max(options.local_view().vt_scan_threads(), 1) - 1);
}

absl::Status CheckOptionsWithinLimits(const RatSlamOptions& options, const ServerConfig::Limits& limits) {
  const PoseCellOptions& pc = options.pose_cells();
  const int64_t cells = int64_t{pc.pc_dim_xy()} * pc.pc_dim_xy() * pc.pc_dim_th();  // each at most 512
  if (cells > int64_t{limits.max_pose_cells()}) {
    return absl::ResourceExhaustedError(absl::StrCat("pose_cells of ", pc.pc_dim_xy(), "x", pc.pc_dim_xy(), "x",
                                                     pc.pc_dim_th(), " = ", cells, " cells; this server allows ",
                                                     limits.max_pose_cells(), " (limits.max_pose_cells)"));
  }
  if (int64_t{options.experience_map().exp_loops()} > int64_t{limits.max_exp_loops()}) {
    return absl::ResourceExhaustedError(absl::StrCat("experience_map.exp_loops is ",
                                                     options.experience_map().exp_loops(), "; this server allows ",
                                                     limits.max_exp_loops(), " (limits.max_exp_loops)"));
  }
  if (MapThreads(options) > limits.max_map_threads()) {
    return absl::ResourceExhaustedError(
        absl::StrCat("local_view.vt_scan_threads is ", options.local_view().vt_scan_threads(), "; this server runs ",
                     limits.max_map_threads(), " map threads in all (limits.max_map_threads)"));
  }
  return absl::OkStatus();
}

namespace {

absl::StatusOr<std::string> ReadToken(absl::string_view key, const std::string& path) {
  absl::StatusOr<std::string> text = ReadFileToString(path);
  if (!text.ok()) return absl::FailedPreconditionError(absl::StrCat(key, ": ", text.status().message()));
  std::string token(absl::StripTrailingAsciiWhitespace(*text));
  if (token.empty()) return absl::FailedPreconditionError(absl::StrCat(key, " ", path, " is empty"));
  return token;
}

}  // namespace

absl::StatusOr<AccessTokens> ReadAccessTokens(const ServerConfig& config) {
  AccessTokens tokens;
  if (config.has_access_token_file()) {
    RATSLAM_ASSIGN_OR_RETURN(tokens.read_write, ReadToken("access_token_file", config.access_token_file()));
  }
  if (config.has_read_only_token_file()) {
    if (tokens.read_write.empty()) {
      return absl::FailedPreconditionError(
          "read_only_token_file needs access_token_file: without it every call may write");
    }
    RATSLAM_ASSIGN_OR_RETURN(tokens.read_only, ReadToken("read_only_token_file", config.read_only_token_file()));
    if (tokens.read_only == tokens.read_write) {
      return absl::FailedPreconditionError("read_only_token_file holds the same token as access_token_file");
    }
  }
  return tokens;
}

}  // namespace ratslam::server
