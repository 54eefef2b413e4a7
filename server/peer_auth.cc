#include "server/peer_auth.h"

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>
#include <sys/stat.h>

#include <vector>

#include "absl/strings/escaping.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "common/check.h"
#include "common/file_util.h"

namespace ratslam::server {
namespace {

constexpr absl::string_view kVersion = "v1";

int64_t UnixMs(std::chrono::system_clock::time_point t) {
  return std::chrono::duration_cast<std::chrono::milliseconds>(t.time_since_epoch()).count();
}

bool SameBytes(absl::string_view a, absl::string_view b) {
  return a.size() == b.size() && CRYPTO_memcmp(a.data(), b.data(), a.size()) == 0;
}

// The signed fields, each on a line of its own: none can hold a newline (the host is
// base64), so no two different calls sign the same text.
std::string CallMessage(absl::string_view target, absl::string_view ms, absl::string_view nonce,
                        absl::string_view access, absl::string_view host64) {
  return absl::StrCat("ratslam peer call ", kVersion, "\n", target, "\n", ms, "\n", nonce, "\n", access, "\n", host64);
}

}  // namespace

absl::StatusOr<std::unique_ptr<ClusterKey>> ClusterKey::Read(const std::string& path) {
  struct stat st {};
  if (stat(path.c_str(), &st) == 0 && (st.st_mode & (S_IRWXG | S_IRWXO)) != 0) {
    return absl::FailedPreconditionError(absl::StrCat("cluster_key_file ", path, " may be read by other users (mode ",
                                                      absl::StrFormat("%04o", st.st_mode & 07777),
                                                      "): make it private with chmod 600"));
  }
  absl::StatusOr<std::string> text = ReadFileToString(path);
  if (!text.ok()) return absl::FailedPreconditionError(absl::StrCat("cluster_key_file: ", text.status().message()));
  std::string secret(absl::StripTrailingAsciiWhitespace(*text));
  if (secret.size() < kMinClusterKeyBytes) {
    return absl::FailedPreconditionError(absl::StrCat(
        "cluster_key_file ", path, " holds ", secret.size(), " bytes; a cluster key needs at least ",
        kMinClusterKeyBytes, " (make one with: openssl rand -hex 32 > ", path, "; chmod 600 ", path, ")"));
  }
  return std::make_unique<ClusterKey>(std::move(secret));
}

std::string ClusterKey::Mac(absl::string_view message) const {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int length = 0;
  RATSLAM_CHECK(HMAC(EVP_sha256(), secret_.data(), static_cast<int>(secret_.size()),
                     reinterpret_cast<const unsigned char*>(message.data()), message.size(), digest,
                     &length) != nullptr);
  return absl::BytesToHexString(absl::string_view(reinterpret_cast<const char*>(digest), length));
}

SignedCall ClusterKey::SignCall(absl::string_view target, Access access, absl::string_view host) const {
  unsigned char random[16];
  RATSLAM_CHECK(RAND_bytes(random, sizeof(random)) == 1);
  SignedCall call;
  call.nonce = absl::BytesToHexString(absl::string_view(reinterpret_cast<const char*>(random), sizeof(random)));
  const std::string ms = absl::StrCat(UnixMs(std::chrono::system_clock::now()));
  const absl::string_view level = access == Access::kWrite ? "w" : "r";
  const std::string host64 = absl::WebSafeBase64Escape(host);
  call.value = absl::StrCat(kVersion, ":", ms, ":", call.nonce, ":", level, ":", host64, ":",
                            Mac(CallMessage(target, ms, call.nonce, level, host64)));
  return call;
}

std::optional<PeerCall> ClusterKey::VerifyCall(absl::string_view value, absl::string_view self,
                                               std::chrono::system_clock::time_point now) const {
  if (value.size() > 1024) return std::nullopt;
  const std::vector<absl::string_view> fields = absl::StrSplit(value, ':');
  if (fields.size() != 6 || fields[0] != kVersion) return std::nullopt;
  const absl::string_view ms = fields[1], nonce = fields[2], level = fields[3], host64 = fields[4], mac = fields[5];
  if (!SameBytes(mac, Mac(CallMessage(self, ms, nonce, level, host64)))) return std::nullopt;
  int64_t sent_ms = 0;
  if (!absl::SimpleAtoi(ms, &sent_ms)) return std::nullopt;
  const int64_t window_ms = std::chrono::duration_cast<std::chrono::milliseconds>(kPeerCallWindow).count();
  if (sent_ms < UnixMs(now) - window_ms || sent_ms > UnixMs(now) + window_ms) return std::nullopt;
  PeerCall call;
  if (level == "w") {
    call.access = Access::kWrite;
  } else if (level != "r") {
    return std::nullopt;
  }
  if (!absl::WebSafeBase64Unescape(host64, &call.host)) return std::nullopt;
  call.nonce = std::string(nonce);
  return call;
}

bool ClusterKey::FirstUse(const std::string& nonce, std::chrono::system_clock::time_point now) const {
  const int64_t now_ms = UnixMs(now);
  const int64_t window_ms = std::chrono::duration_cast<std::chrono::milliseconds>(kPeerCallWindow).count();
  MutexLock lock(&nonces_mu_);
  if (now_ms >= next_sweep_ms_) {
    absl::erase_if(nonces_, [now_ms](const auto& entry) { return entry.second < now_ms; });
    next_sweep_ms_ = now_ms + window_ms;
  }
  // A call signed up to a window ahead may come until a window after that.
  return nonces_.emplace(nonce, now_ms + 2 * window_ms).second;
}

std::string ClusterKey::Prove(absl::string_view nonce, absl::string_view self) const {
  return Mac(absl::StrCat("ratslam peer answer ", kVersion, "\n", self, "\n", nonce));
}

bool ClusterKey::CheckProof(absl::string_view proof, absl::string_view nonce, absl::string_view target) const {
  return SameBytes(proof, Prove(nonce, target));
}

}  // namespace ratslam::server
