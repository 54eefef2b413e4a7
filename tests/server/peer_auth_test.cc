// The cluster key (server/peer_auth.h): what a signature binds, what it refuses, and the
// key file's checks.
#include "server/peer_auth.h"

#include <sys/stat.h>

#include <chrono>
#include <fstream>
#include <string>
#include <vector>

#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/cluster_key.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::server {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

constexpr char kSecret[] = "an-example-cluster-secret-of-more-than-32-bytes";
constexpr char kWriter[] = "10.0.0.2:50051";

std::chrono::system_clock::time_point Now() { return std::chrono::system_clock::now(); }
std::chrono::system_clock::time_point Epoch() { return {}; }

// The policy of servers with the same tokens.
std::string Policy(const ClusterKey& key) { return key.TokenPolicy(AccessTokens{"rw-token", "ro-token"}); }

TEST(PeerAuthTest, ASignedCallVerifiesForItsTargetWithWhatItVouchesFor) {
  const ClusterKey key(kSecret);
  const SignedCall call = key.SignCall(kWriter, Access::kWrite, "ipv6:[::1]", Policy(key));
  absl::StatusOr<PeerCall> verified = key.VerifyCall(call.value, kWriter, Policy(key), Now(), Epoch());
  ASSERT_THAT(verified, IsOk());
  EXPECT_EQ(verified->access, Access::kWrite);
  EXPECT_EQ(verified->host, "ipv6:[::1]");
  EXPECT_EQ(verified->nonce, call.nonce);
  EXPECT_NE(key.SignCall(kWriter, Access::kRead, "h", Policy(key)).nonce,
            key.SignCall(kWriter, Access::kRead, "h", Policy(key)).nonce);
}

TEST(PeerAuthTest, ASignatureHoldsForNoOtherAddressKeyTokensOrTime) {
  const ClusterKey key(kSecret), other(std::string(kSecret) + "!");
  const std::string policy = Policy(key);
  const SignedCall call = key.SignCall(kWriter, Access::kRead, "ipv4:10.0.0.9", policy);
  EXPECT_THAT(key.VerifyCall(call.value, "10.0.0.3:50051", policy, Now(), Epoch()),
              StatusIs(absl::StatusCode::kUnauthenticated))
      << "replayed at another server";
  EXPECT_THAT(other.VerifyCall(call.value, kWriter, policy, Now(), Epoch()),
              StatusIs(absl::StatusCode::kUnauthenticated))
      << "checked with another key";
  EXPECT_THAT(key.VerifyCall(call.value, kWriter, key.TokenPolicy(AccessTokens{}), Now(), Epoch()),
              StatusIs(absl::StatusCode::kPermissionDenied, HasSubstr("access tokens differ")))
      << "taken by a server whose tokens differ";
  EXPECT_THAT(key.VerifyCall(call.value, kWriter, policy, Now() + kPeerCallWindow + std::chrono::seconds(1), Epoch()),
              StatusIs(absl::StatusCode::kUnauthenticated, HasSubstr("clocks")))
      << "presented after its window";
  EXPECT_THAT(key.VerifyCall(call.value, kWriter, policy, Now() - kPeerCallWindow - std::chrono::seconds(1), Epoch()),
              StatusIs(absl::StatusCode::kUnauthenticated))
      << "presented before it was signed, past the window";
  EXPECT_THAT(key.VerifyCall(call.value, kWriter, policy, Now(), Now() + std::chrono::seconds(1)),
              StatusIs(absl::StatusCode::kUnauthenticated, HasSubstr("listener started")))
      << "signed before the writer's listener started (it may have reached whoever held the address)";
  EXPECT_THAT(key.VerifyCall(call.value, kWriter, policy, Now() + kPeerCallWindow - std::chrono::seconds(2), Epoch()),
              IsOk());
}

TEST(PeerAuthTest, NoFieldOfASignedCallCanBeChanged) {
  const ClusterKey key(kSecret);
  const SignedCall call = key.SignCall(kWriter, Access::kRead, "ipv4:10.0.0.9", Policy(key));
  const std::vector<std::string> fields = absl::StrSplit(call.value, ':');
  ASSERT_EQ(fields.size(), 7u);
  for (size_t i = 0; i < fields.size(); ++i) {
    std::vector<std::string> changed = fields;
    changed[i] = i == 3 ? "w" : changed[i] + "0";  // read access made write, or a field lengthened
    EXPECT_FALSE(key.VerifyCall(absl::StrJoin(changed, ":"), kWriter, Policy(key), Now(), Epoch()).ok())
        << "field " << i << " changed";
  }
  for (const std::string& garbage : {std::string(), std::string("v1"), std::string("::::::"), std::string(5000, 'a'),
                                     call.value + ":", call.value.substr(0, call.value.size() - 1)}) {
    EXPECT_FALSE(key.VerifyCall(garbage, kWriter, Policy(key), Now(), Epoch()).ok()) << garbage.substr(0, 80);
  }
}

TEST(PeerAuthTest, ANonceIsAcceptedOnce) {
  const ClusterKey key(kSecret);
  const SignedCall call = key.SignCall(kWriter, Access::kRead, "h", Policy(key));
  EXPECT_THAT(key.FirstUse(call.nonce), IsOk());
  EXPECT_THAT(key.FirstUse(call.nonce), StatusIs(absl::StatusCode::kUnauthenticated, HasSubstr("used before")));
  EXPECT_THAT(key.FirstUse(key.SignCall(kWriter, Access::kRead, "h", Policy(key)).nonce), IsOk());
}

TEST(PeerAuthTest, AProofIsTheTargetsAnswerToThatNonce) {
  const ClusterKey key(kSecret), other(std::string(kSecret) + "!");
  const std::string proof = key.Prove("nonce-1", kWriter);
  EXPECT_TRUE(key.CheckProof(proof, "nonce-1", kWriter));
  EXPECT_FALSE(key.CheckProof(proof, "nonce-2", kWriter)) << "an old proof passed for a new call";
  EXPECT_FALSE(key.CheckProof(proof, "nonce-1", "10.0.0.3:50051")) << "another server's proof passed";
  EXPECT_FALSE(key.CheckProof(other.Prove("nonce-1", kWriter), "nonce-1", kWriter)) << "a proof without the key";
  EXPECT_FALSE(key.CheckProof("", "nonce-1", kWriter));
}

class ClusterKeyFileTest : public storage::testing::TempDirTest {};

TEST_F(ClusterKeyFileTest, APrivateFileOfEnoughBytesIsRead) {
  const std::string path = testing::WriteClusterKey(Path("key"), std::string(32, 'k'));
  auto key = ClusterKey::Read(path);
  ASSERT_THAT(key, IsOk());
  EXPECT_TRUE((*key)->CheckProof(ClusterKey(std::string(32, 'k')).Prove("n", kWriter), "n", kWriter))
      << "the trailing newline was kept in the secret";
}

TEST_F(ClusterKeyFileTest, AShortMissingOrSharedFileIsRefusedSayingWhy) {
  EXPECT_THAT(ClusterKey::Read(testing::WriteClusterKey(Path("short"), std::string(31, 'k'))),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("at least 32")));
  EXPECT_THAT(ClusterKey::Read(Path("missing")),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("cluster_key_file")));
  const std::string shared = testing::WriteClusterKey(Path("shared"), std::string(40, 'k'));
  chmod(shared.c_str(), 0644);
  EXPECT_THAT(ClusterKey::Read(shared), StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("chmod 600")));
}

}  // namespace
}  // namespace ratslam::server
