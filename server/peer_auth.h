// How the servers that share a store (docs/scale-out.md) know each other: by a secret
// they have in common (cluster_key_file), never by the address the database names. The
// database names where a map's writer serves, but anyone who may write a row, or bind a
// dead writer's freed port, could stand there.
//
// A forwarding server signs each call it makes to a map's writer (kPeerCallMetadata): the
// address it dials, the time, a fresh nonce, a fingerprint of its access tokens, and what
// it vouches for, the access its client's token allows and the client's host. It sends no
// client token. The writer takes the call as forwarded only when the signature holds for
// its own address and tokens, within kPeerCallWindow of its clock and after its listener
// started, with a nonce it has not seen; and it answers with a proof
// (kPeerProofMetadata) over the nonce and its address, which the forwarder checks before
// it sends a stream's first message or relays any answer. A stranger learns no token,
// cannot replay a signature at another address, and cannot acknowledge a frame.
#ifndef RATSLAM_SERVER_PEER_AUTH_H_
#define RATSLAM_SERVER_PEER_AUTH_H_

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_set.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "common/mutex.h"
#include "server/auth.h"
#include "server/config.h"

namespace ratslam::server {

inline constexpr char kPeerCallMetadata[] = "x-ratslam-peer";
inline constexpr char kPeerProofMetadata[] = "x-ratslam-peer-proof";
// How far a signed call's time may be from the writer's clock (the servers' clocks are
// kept by NTP); a nonce is remembered this long, so a replay within it is refused.
inline constexpr std::chrono::seconds kPeerCallWindow{30};
// The shortest secret accepted, in bytes.
inline constexpr size_t kMinClusterKeyBytes = 32;

// What an authenticated forwarding server says of the client it forwards.
struct PeerCall {
  Access access = Access::kRead;  // what the client's token allows there
  std::string host;               // the client's host, for the per-host limits
  std::string nonce;              // for the proof
};

// Signed calls remembered against replays, at most (each some 100 bytes): a server
// forwarded more than this many calls within a few minutes is refused more until they
// pass.
inline constexpr size_t kMaxRememberedNonces = 1 << 20;

// A call signed for a writer: the metadata value, and the nonce its proof will cover.
struct SignedCall {
  std::string value;
  std::string nonce;
};

class ClusterKey {
 public:
  // The secret in `path` (trailing whitespace dropped). FailedPrecondition, naming
  // `path`, for a file that cannot be read, holds fewer than kMinClusterKeyBytes, or may
  // be read by other users than its owner (it must be private, like an ssh key).
  static absl::StatusOr<std::unique_ptr<ClusterKey>> Read(const std::string& path);
  explicit ClusterKey(std::string secret) : secret_(std::move(secret)) {}

  // A fingerprint of what the servers must have in common besides the key: their access
  // tokens (TokenPolicy). A forwarder vouches for a client's access only to a writer whose
  // tokens are the same, so one without tokens cannot open another's maps to anyone.
  std::string TokenPolicy(const AccessTokens& tokens) const;

  // A call to the server advertised at `target`, for a client with `access` from `host`,
  // by a server whose tokens have `policy`.
  SignedCall SignCall(absl::string_view target, Access access, absl::string_view host,
                      absl::string_view policy) const;

  // The call's claims when `value` was signed with this key for `self`, by a server of
  // the same `policy`, within the window of `now` and not before `not_before` (when this
  // server's listener started: what reached a stranger holding the address before is
  // worth nothing); else why not (UNAUTHENTICATED, PERMISSION_DENIED for another policy).
  // Checks nothing against replays (see FirstUse).
  absl::StatusOr<PeerCall> VerifyCall(absl::string_view value, absl::string_view self, absl::string_view policy,
                                      std::chrono::system_clock::time_point now,
                                      std::chrono::system_clock::time_point not_before) const;
  // OK the first time `nonce` is presented (it is remembered for two to four windows,
  // longer than its signature can be taken): a signed call is accepted once. UNAUTHENTICATED for a replay, UNAVAILABLE past kMaxRememberedNonces.
  absl::Status FirstUse(const std::string& nonce) const;

  // What `self` answers to the call of `nonce`, and whether `proof` is that answer from
  // `target`.
  std::string Prove(absl::string_view nonce, absl::string_view self) const;
  bool CheckProof(absl::string_view proof, absl::string_view nonce, absl::string_view target) const;

 private:
  std::string Mac(absl::string_view message) const;  // HMAC-SHA-256, hex

  const std::string secret_;
  // The nonces seen in this period and the last (steady time, which no clock step
  // moves); forgetting is a swap.
  mutable Mutex nonces_mu_;
  mutable absl::flat_hash_set<std::string> nonces_now_ ABSL_GUARDED_BY(nonces_mu_),
      nonces_before_ ABSL_GUARDED_BY(nonces_mu_);
  mutable std::chrono::steady_clock::time_point window_ends_ ABSL_GUARDED_BY(nonces_mu_);
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_PEER_AUTH_H_
