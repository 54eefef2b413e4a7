#include "server/peer_auth.h"

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>
#include <sys/stat.h>

#include <algorithm>
#include <vector>

#include "absl/strings/ascii.h"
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

bool IsLowerHex(absl::string_view text, size_t size) {
  return text.size() == size &&
         std::all_of(text.begin(), text.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

bool IsDigits(absl::string_view text) {
  return !text.empty() && text.size() <= 19 && std::all_of(text.begin(), text.end(), absl::ascii_isdigit);
}

// The signed fields, each on a line of its own: none can hold a newline (each is checked:
// the target is an address without control characters, the nonce and policy hex, the
// time digits, the host base64), so no two different calls sign the same text.
std::string CallMessage(absl::string_view target, absl::string_view ms, absl::string_view nonce,
                        absl::string_view access, absl::string_view policy, absl::string_view host64) {
  return absl::StrCat("ratslam peer call ", kVersion, "\n", target, "\n", ms, "\n", nonce, "\n", access, "\n",
                      policy, "\n", host64);
}

constexpr size_t kNonceHex = 32, kPolicyHex = 32;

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

std::string ClusterKey::TokenPolicy(const AccessTokens& tokens) const {
  // Length-prefixed: no two pairs of tokens give the same text.
  return Mac(absl::StrCat("ratslam token policy ", kVersion, "\n", tokens.read_write.size(), ":", tokens.read_write,
                          "\n", tokens.read_only.size(), ":", tokens.read_only))
      .substr(0, kPolicyHex);
}

SignedCall ClusterKey::SignCall(absl::string_view target, Access access, absl::string_view host,
                                absl::string_view policy) const {
  unsigned char random[kNonceHex / 2];
  RATSLAM_CHECK(RAND_bytes(random, sizeof(random)) == 1);
  SignedCall call;
  call.nonce = absl::BytesToHexString(absl::string_view(reinterpret_cast<const char*>(random), sizeof(random)));
  const std::string ms = absl::StrCat(UnixMs(std::chrono::system_clock::now()));
  const absl::string_view level = access == Access::kWrite ? "w" : "r";
  const std::string host64 = absl::WebSafeBase64Escape(host);
  call.value = absl::StrCat(kVersion, ":", ms, ":", call.nonce, ":", level, ":", policy, ":", host64, ":",
                            Mac(CallMessage(target, ms, call.nonce, level, policy, host64)));
  return call;
}

absl::StatusOr<PeerCall> ClusterKey::VerifyCall(absl::string_view value, absl::string_view self,
                                                absl::string_view policy, std::chrono::system_clock::time_point now,
                                                std::chrono::system_clock::time_point not_before) const {
  const absl::Status unsigned_call = absl::UnauthenticatedError(
      "the call is not signed with this cluster's key for this server (a different cluster_key_file, or an "
      "address this server does not advertise)");
  if (value.size() > 1024) return unsigned_call;
  const std::vector<absl::string_view> fields = absl::StrSplit(value, ':');
  if (fields.size() != 7 || fields[0] != kVersion) return unsigned_call;
  const absl::string_view ms = fields[1], nonce = fields[2], level = fields[3], signed_policy = fields[4],
                          host64 = fields[5], mac = fields[6];
  if (!IsDigits(ms) || !IsLowerHex(nonce, kNonceHex) || (level != "r" && level != "w") ||
      !IsLowerHex(signed_policy, kPolicyHex)) {
    return unsigned_call;
  }
  if (!SameBytes(mac, Mac(CallMessage(self, ms, nonce, level, signed_policy, host64)))) return unsigned_call;
  int64_t sent_ms = 0;
  if (!absl::SimpleAtoi(ms, &sent_ms)) return unsigned_call;
  const int64_t window_ms = std::chrono::duration_cast<std::chrono::milliseconds>(kPeerCallWindow).count();
  if (sent_ms < UnixMs(now) - window_ms || sent_ms > UnixMs(now) + window_ms) {
    return absl::UnauthenticatedError(absl::StrCat("the call was signed ", (UnixMs(now) - sent_ms) / 1000.0,
                                                   " s from this server's clock, more than ", kPeerCallWindow.count(),
                                                   " s: keep the servers' clocks in step (NTP)"));
  }
  if (sent_ms < UnixMs(not_before)) {
    return absl::UnauthenticatedError("the call was signed before this server's listener started; sign it again");
  }
  if (!SameBytes(signed_policy, policy)) {
    return absl::PermissionDeniedError(
        "the forwarding server's access tokens differ from this server's: the servers sharing a store must have the "
        "same access_token_file and read_only_token_file");
  }
  PeerCall call;
  call.access = level == "w" ? Access::kWrite : Access::kRead;
  if (!absl::WebSafeBase64Unescape(host64, &call.host)) return unsigned_call;
  call.nonce = std::string(nonce);
  return call;
}

absl::Status ClusterKey::FirstUse(const std::string& nonce) const {
  // A signature is taken while the clock is within a window either side of its time, so
  // a replay can come up to two windows after its first use: each nonce is kept at least
  // that long (in one period, then the next), at most twice that.
  constexpr std::chrono::steady_clock::duration kPeriod = 2 * kPeerCallWindow;
  const auto now = std::chrono::steady_clock::now();
  MutexLock lock(&nonces_mu_);
  if (now >= window_ends_) {
    nonces_before_.clear();
    if (now < window_ends_ + kPeriod) nonces_before_.swap(nonces_now_);
    nonces_now_.clear();
    window_ends_ = now + kPeriod;
  }
  if (nonces_before_.contains(nonce) || nonces_now_.contains(nonce)) {
    return absl::UnauthenticatedError("this forwarded call's signature was used before");
  }
  if (nonces_before_.size() + nonces_now_.size() >= kMaxRememberedNonces) {
    return absl::UnavailableError("this server took more forwarded calls in a minute than it can remember; try again");
  }
  nonces_now_.insert(nonce);
  return absl::OkStatus();
}

std::string ClusterKey::Prove(absl::string_view nonce, absl::string_view self) const {
  return Mac(absl::StrCat("ratslam peer answer ", kVersion, "\n", self, "\n", nonce));
}

bool ClusterKey::CheckProof(absl::string_view proof, absl::string_view nonce, absl::string_view target) const {
  return SameBytes(proof, Prove(nonce, target));
}

}  // namespace ratslam::server
