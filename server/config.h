// The server's configuration: loading, validation, and the access token.
#ifndef RATSLAM_SERVER_CONFIG_H_
#define RATSLAM_SERVER_CONFIG_H_

#include <string>

#include "absl/status/statusor.h"
#include "core/options.h"
#include "ratslam/v1/server.pb.h"

namespace ratslam::server {

using ::ratslam::v1::ServerConfig;

// Reads a config file (protobuf text format), strictly; NotFound when unreadable,
// InvalidArgument naming the line and key otherwise. Not yet validated (flags may still
// override it): call ValidateServerConfig.
absl::StatusOr<ServerConfig> LoadServerConfig(const std::string& path);

// InvalidArgument naming the key: a listen address that is not HOST:PORT, an empty db
// path, invalid default options or store options, zero limits, a TLS certificate without
// its key (or the reverse).
absl::Status ValidateServerConfig(const ServerConfig& config);

// ResourceExhausted when valid `options` cost more than this server allows (`limits`:
// max_pose_cells, max_exp_loops, and scan threads within max_map_threads).
absl::Status CheckOptionsWithinLimits(const RatSlamOptions& options, const ServerConfig::Limits& limits);

// The threads a loaded map with `options` runs: its worker and its scan helpers.
uint32_t MapThreads(const RatSlamOptions& options);

// The tokens of access_token_file and read_only_token_file (trailing whitespace dropped);
// empty when not configured.
struct AccessTokens {
  std::string read_write;
  std::string read_only;
};

// FailedPrecondition for an unreadable or empty file, a read-only token without a
// read-write one, or two equal tokens.
absl::StatusOr<AccessTokens> ReadAccessTokens(const ServerConfig& config);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_CONFIG_H_
