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

TEST(PeerAuthTest, ASignedCallVerifiesForItsTargetWithWhatItVouchesFor) {
  const ClusterKey key(kSecret);
  const SignedCall call = key.SignCall(kWriter, Access::kWrite, "ipv6:[::1]");
  const std::optional<PeerCall> verified = key.VerifyCall(call.value, kWriter, Now());
  ASSERT_TRUE(verified.has_value());
  EXPECT_EQ(verified->access, Access::kWrite);
  EXPECT_EQ(verified->host, "ipv6:[::1]");
  EXPECT_EQ(verified->nonce, call.nonce);
  EXPECT_NE(key.SignCall(kWriter, Access::kRead, "h").nonce, key.SignCall(kWriter, Access::kRead, "h").nonce);
}

TEST(PeerAuthTest, ASignatureHoldsForNoOtherAddressKeyOrTime) {
  const ClusterKey key(kSecret), other(std::string(kSecret) + "!");
  const SignedCall call = key.SignCall(kWriter, Access::kRead, "ipv4:10.0.0.9");
  EXPECT_FALSE(key.VerifyCall(call.value, "10.0.0.3:50051", Now())) << "replayed at another server";
  EXPECT_FALSE(other.VerifyCall(call.value, kWriter, Now())) << "checked with another key";
  EXPECT_FALSE(key.VerifyCall(call.value, kWriter, Now() + kPeerCallWindow + std::chrono::seconds(1)))
      << "presented after its window";
  EXPECT_FALSE(key.VerifyCall(call.value, kWriter, Now() - kPeerCallWindow - std::chrono::seconds(1)))
      << "presented before it was signed, past the window";
  EXPECT_TRUE(key.VerifyCall(call.value, kWriter, Now() + kPeerCallWindow - std::chrono::seconds(2)));
}

TEST(PeerAuthTest, NoFieldOfASignedCallCanBeChanged) {
  const ClusterKey key(kSecret);
  const SignedCall call = key.SignCall(kWriter, Access::kRead, "ipv4:10.0.0.9");
  const std::vector<std::string> fields = absl::StrSplit(call.value, ':');
  ASSERT_EQ(fields.size(), 6u);
  for (size_t i = 0; i < fields.size(); ++i) {
    std::vector<std::string> changed = fields;
    changed[i] = i == 3 ? "w" : changed[i] + "0";  // read access made write, or a field lengthened
    EXPECT_FALSE(key.VerifyCall(absl::StrJoin(changed, ":"), kWriter, Now())) << "field " << i << " changed";
  }
  for (const std::string& garbage : {std::string(), std::string("v1"), std::string(":::::"), std::string(5000, 'a'),
                                     call.value + ":", call.value.substr(0, call.value.size() - 1)}) {
    EXPECT_FALSE(key.VerifyCall(garbage, kWriter, Now())) << garbage.substr(0, 80);
  }
}

TEST(PeerAuthTest, ANonceIsAcceptedOnce) {
  const ClusterKey key(kSecret);
  const SignedCall call = key.SignCall(kWriter, Access::kRead, "h");
  EXPECT_TRUE(key.FirstUse(call.nonce, Now()));
  EXPECT_FALSE(key.FirstUse(call.nonce, Now()));
  EXPECT_FALSE(key.FirstUse(call.nonce, Now() + kPeerCallWindow)) << "forgotten while its call may still come";
  EXPECT_TRUE(key.FirstUse(key.SignCall(kWriter, Access::kRead, "h").nonce, Now()));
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
