#include "server/auth.h"

#include <algorithm>
#include <random>
#include <string>

#include "absl/strings/escaping.h"

namespace ratslam::server {
namespace {

// Compares without stopping at the first difference, so that the time taken says nothing
// about how much of a guess was right.
bool ConstantTimeEquals(const std::string& a, const std::string& b) {
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  const size_t n = std::max(a.size(), b.size());
  for (size_t i = 0; i < n; ++i) {
    const unsigned char x = i < a.size() ? static_cast<unsigned char>(a[i]) : 0;
    const unsigned char y = i < b.size() ? static_cast<unsigned char>(b[i]) : 0;
    diff |= static_cast<unsigned char>(x ^ y);
  }
  return diff == 0;
}

}  // namespace

grpc::Status Authorize(const AccessTokens& tokens, const grpc::CallbackServerContext& call, Access needed,
                       Access* granted) {
  if (granted != nullptr) *granted = Access::kWrite;
  if (tokens.read_write.empty()) return grpc::Status::OK;
  const auto& metadata = call.client_metadata();
  auto it = metadata.find("authorization");
  static const std::string kBearer = "Bearer ";
  if (it == metadata.end()) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "this server needs an access token (authorization: Bearer ...)");
  }
  const std::string value(it->second.data(), it->second.size());
  const std::string presented = value.compare(0, kBearer.size(), kBearer) == 0 ? value.substr(kBearer.size()) : "";
  // Both comparisons always run, so the time taken says nothing about which token it was.
  const bool read_write = ConstantTimeEquals(presented, tokens.read_write);
  const bool read_only = !tokens.read_only.empty() && ConstantTimeEquals(presented, tokens.read_only);
  if (presented.empty() || (!read_write && !read_only)) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "the access token is not valid");
  }
  if (!read_write && needed == Access::kWrite) {
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                        "this token may only read (stats, localisation, export); this call needs the read-write token");
  }
  if (granted != nullptr) *granted = read_write ? Access::kWrite : Access::kRead;
  return grpc::Status::OK;
}

const std::string& InProcessSecret() {
  static const std::string* const secret = [] {
    std::random_device random;  // the system's entropy
    std::string bytes(16, '\0');
    for (char& c : bytes) c = static_cast<char>(random());
    return new std::string(absl::BytesToHexString(bytes));
  }();
  return *secret;
}

bool IsInProcessCall(const grpc::CallbackServerContext& call) {
  auto it = call.client_metadata().find(kInProcessMetadata);
  return it != call.client_metadata().end() &&
         ConstantTimeEquals(std::string(it->second.data(), it->second.size()), InProcessSecret());
}

}  // namespace ratslam::server
