// Who may call: the bearer tokens a call carries, checked against the server's.
#ifndef RATSLAM_SERVER_AUTH_H_
#define RATSLAM_SERVER_AUTH_H_

#include <string>

#include <grpcpp/grpcpp.h>

#include "server/config.h"

namespace ratslam::server {

// What a call may do.
enum class Access { kRead, kWrite };

// UNAUTHENTICATED unless the call carries a token (when tokens are configured);
// PERMISSION_DENIED when it carries the read-only token and `needed` is kWrite. What the
// token allows goes to `granted` (kWrite when no token is configured).
grpc::Status Authorize(const AccessTokens& tokens, const grpc::CallbackServerContext& call, Access needed,
                       Access* granted = nullptr);

// The viewer's gateway calls the services in process and names the browser's host in
// kHttpPeerMetadata; a network client could send the same metadata. So the gateway marks
// its calls with kInProcessMetadata holding this process's secret (random, made at first
// use, never sent beyond the process), and only a call carrying it is taken as the
// viewer's.
inline constexpr char kInProcessMetadata[] = "x-ratslam-in-process";
const std::string& InProcessSecret();
bool IsInProcessCall(const grpc::CallbackServerContext& call);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_AUTH_H_
