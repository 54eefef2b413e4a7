// The parts of ServiceContext with one job each, held to their promises without a socket:
// the limits on what clients hold at once (server/call_limits.h), and the sets of calls in
// flight that housekeeping ends (stream_set.h, transfer_set.h, forwarder.h's ForwardedCalls).
#include <atomic>
#include <chrono>
#include <memory>
#include <optional>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/call_limits.h"
#include "server/forwarder.h"
#include "server/stream_set.h"
#include "server/transfer_set.h"
#include "storage/memory_map_store.h"
#include "tests/test_util.h"

namespace ratslam::server {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

v1::ServerConfig::Limits SmallLimits() {
  v1::ServerConfig::Limits limits;
  limits.set_max_sessions(3);
  limits.set_max_sessions_per_host(2);
  limits.set_max_watchers(4);
  limits.set_max_watchers_per_host(3);
  limits.set_max_maps(2);
  return limits;
}

TEST(CallLimitsTest, SessionsAreCountedInAllAndPerHost) {
  CallLimits limits(SmallLimits());
  ASSERT_THAT(limits.AcquireSession("ipv4:10.0.0.1"), IsOk());
  ASSERT_THAT(limits.AcquireSession("ipv4:10.0.0.1"), IsOk());
  EXPECT_THAT(limits.AcquireSession("ipv4:10.0.0.1"),
              StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("limits.max_sessions_per_host")));
  ASSERT_THAT(limits.AcquireSession("ipv4:10.0.0.2"), IsOk());
  EXPECT_THAT(limits.AcquireSession("ipv4:10.0.0.3"),
              StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("limit of 3 sessions")));
  // A refusal counted nothing: one release makes room for exactly one more.
  limits.ReleaseSession("ipv4:10.0.0.1");
  EXPECT_THAT(limits.AcquireSession("ipv4:10.0.0.3"), IsOk());
  EXPECT_THAT(limits.AcquireSession("ipv4:10.0.0.3"), StatusIs(absl::StatusCode::kResourceExhausted));
}

TEST(CallLimitsTest, WatchersLeaveHalfToGrpcClientsAndGoBackWhenTheirPlaceGoes) {
  CallLimits limits(SmallLimits());
  std::vector<WatcherPlace> places;
  for (int i = 0; i < 2; ++i) {
    absl::StatusOr<WatcherPlace> place = limits.AcquireWatcher("http:browser", /*viewer=*/true);
    ASSERT_THAT(place, IsOk());
    places.push_back(*std::move(place));
  }
  EXPECT_THAT(limits.AcquireWatcher("http:other-browser", true),
              StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("half of limits.max_watchers")));
  absl::StatusOr<WatcherPlace> grpc_client = limits.AcquireWatcher("ipv4:10.0.0.1", false);
  ASSERT_THAT(grpc_client, IsOk());
  absl::StatusOr<WatcherPlace> last = limits.AcquireWatcher("ipv4:10.0.0.2", false);
  ASSERT_THAT(last, IsOk());
  EXPECT_THAT(limits.AcquireWatcher("ipv4:10.0.0.3", false),
              StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("limits.max_watchers")));
  places.clear();  // their places go back with them
  EXPECT_THAT(limits.AcquireWatcher("ipv4:10.0.0.3", false), IsOk());
  // Released early (before the call finishes) and then destroyed: given back once only.
  last->Release();
  WatcherPlace moved = *std::move(grpc_client);
  moved.Release();
  EXPECT_THAT(limits.AcquireWatcher("ipv4:10.0.0.1", false), IsOk());
}

TEST(CallLimitsTest, AWatcherHostHasItsOwnLimit) {
  CallLimits limits(SmallLimits());
  std::vector<WatcherPlace> places;
  for (int i = 0; i < 3; ++i) {
    absl::StatusOr<WatcherPlace> place = limits.AcquireWatcher("ipv4:10.0.0.1", false);
    ASSERT_THAT(place, IsOk());
    places.push_back(*std::move(place));
  }
  EXPECT_THAT(limits.AcquireWatcher("ipv4:10.0.0.1", false),
              StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("limits.max_watchers_per_host")));
  EXPECT_THAT(limits.AcquireWatcher("ipv4:10.0.0.2", false), IsOk());
}

TEST(CallLimitsTest, MapsBeingMadeCountWithThoseStored) {
  CallLimits limits(SmallLimits());
  std::unique_ptr<storage::MapStore> store = storage::NewMemoryMapStore();
  ASSERT_THAT(store->CreateMap("stored", RatSlamOptions()), IsOk());
  {
    absl::StatusOr<CallLimits::MapReservation> one = limits.ReserveAnotherMap(*store);
    ASSERT_THAT(one, IsOk());
    EXPECT_THAT(limits.ReserveAnotherMap(*store),
                StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("limit of 2 maps")));
  }
  // The reservation went with its call (the map was not made): the place is free again.
  EXPECT_THAT(limits.ReserveAnotherMap(*store), IsOk());
}

TEST(CallLimitsTest, SlotsHoldAtMostTheirMaximum) {
  std::atomic<uint32_t> count{0};
  Slot a(count, 2), b(count, 2), c(count, 2);
  EXPECT_TRUE(a.ok());
  EXPECT_TRUE(b.ok());
  EXPECT_FALSE(c.ok());
  EXPECT_EQ(count.load(), 2u);
  a.Release();
  a.Release();  // once only
  EXPECT_EQ(count.load(), 1u);
  Slot d(count, 2);
  EXPECT_TRUE(d.ok());
}

// A stream as housekeeping sees it, which removes itself from the set when told to end,
// as a stream's reactor does, from inside the call.
class EndingStream final : public OpenStream, public std::enable_shared_from_this<EndingStream> {
 public:
  explicit EndingStream(StreamSet& set) : set_(set) {}
  void Drain() override {
    ++drained;
    set_.Remove(shared_from_this());
  }
  void EndIfIdleSince(std::chrono::steady_clock::time_point, uint32_t timeout_s) override {
    ++idle_checks;
    last_timeout_s = timeout_s;
  }
  int drained = 0, idle_checks = 0;
  uint32_t last_timeout_s = 0;

 private:
  StreamSet& set_;
};

TEST(StreamSetTest, DrainsEveryStreamWithNoLockHeldAndWaitsForThemToGo) {
  StreamSet set(/*idle_timeout_s=*/30);
  auto a = std::make_shared<EndingStream>(set);
  auto b = std::make_shared<EndingStream>(set);
  set.Add(a);
  set.Add(b);
  EXPECT_FALSE(set.WaitUntilEmpty(std::chrono::steady_clock::now() + std::chrono::milliseconds(20)));
  set.EndIdle();
  EXPECT_EQ(a->idle_checks, 1);
  EXPECT_EQ(b->last_timeout_s, 30u);
  set.DrainAll();  // each removes itself inside Drain: a lock held here would deadlock
  EXPECT_EQ(a->drained, 1);
  EXPECT_EQ(b->drained, 1);
  EXPECT_TRUE(set.WaitUntilEmpty(std::chrono::steady_clock::now()));
}

TEST(StreamSetTest, NoIdleTimeoutEndsNothing) {
  StreamSet set(/*idle_timeout_s=*/0);
  auto a = std::make_shared<EndingStream>(set);
  set.Add(a);
  set.EndIdle();
  EXPECT_EQ(a->idle_checks, 0);
  set.Remove(a);
  EXPECT_TRUE(set.WaitUntilEmpty(std::chrono::steady_clock::now()));
}

TEST(TransferSetTest, WaitsUntilTheLastTransferIsRemoved) {
  TransferSet set(/*idle_timeout_s=*/0);
  grpc::CallbackServerContext first, second;
  set.Add(&first);
  set.Add(&second);
  set.Touch(&first);
  set.EndIdle();  // no timeout: nothing is cancelled
  EXPECT_FALSE(set.WaitUntilEmpty(std::chrono::steady_clock::now() + std::chrono::milliseconds(20)));
  std::thread remover([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    set.Remove(&first);
    set.Remove(&second);
    set.Remove(&second);  // again: nothing left to remove
  });
  EXPECT_TRUE(set.WaitUntilEmpty(std::chrono::steady_clock::now() + std::chrono::seconds(10)));
  remover.join();
}

// A forwarded call as the registry sees it: cancelling it ends it, as gRPC's OnDone would,
// by removing it, here from inside the cancel (gRPC may run OnDone inline).
class EndingCall final : public ForwardedCalls::Call, public std::enable_shared_from_this<EndingCall> {
 public:
  explicit EndingCall(ForwardedCalls& calls) : calls_(calls) {}
  void Cancel() override {
    ++cancels;
    calls_.Remove(this);
  }
  int cancels = 0;

 private:
  ForwardedCalls& calls_;
};

TEST(ForwardedCallsTest, ShutdownCancelsEveryCallInFlightAndWaitsForThem) {
  ForwardedCalls calls;
  auto a = std::make_shared<EndingCall>(calls);
  auto b = std::make_shared<EndingCall>(calls);
  calls.Add(a);
  calls.Add(b);
  EXPECT_EQ(calls.size(), 2u);
  EXPECT_FALSE(calls.WaitUntilEmpty(std::chrono::steady_clock::now() + std::chrono::milliseconds(20)));
  calls.CancelAll();  // each removes itself inside Cancel: a lock held here would deadlock
  EXPECT_EQ(a->cancels, 1);
  EXPECT_EQ(b->cancels, 1);
  EXPECT_TRUE(calls.WaitUntilEmpty(std::chrono::steady_clock::now()));
  calls.CancelAll();  // none left: nothing is cancelled twice
  EXPECT_EQ(a->cancels, 1);
}

TEST(ForwardedCallsTest, ACallThatAlreadyWentIsNotCancelled) {
  ForwardedCalls calls;
  auto gone = std::make_shared<EndingCall>(calls);
  calls.Add(gone);
  EndingCall* raw = gone.get();
  gone.reset();  // its last owner let go before its OnDone removed it
  calls.CancelAll();
  calls.Remove(raw);
  EXPECT_TRUE(calls.WaitUntilEmpty(std::chrono::steady_clock::now()));
}

}  // namespace
}  // namespace ratslam::server
