// The hub of watchers per map: what a deleted map leaves behind (nothing), and the events
// it sends by itself.
#include "server/watch_hub.h"

#include <cstdint>
#include <memory>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace ratslam::server {
namespace {

// A watch as the hub sees one, keeping what it was given.
class RecordingWatcher : public MapWatcher {
 public:
  void Offer(std::shared_ptr<const v1::MapEvent> event, size_t bytes) override {
    EXPECT_EQ(bytes, event->ByteSizeLong());
    offered.push_back(*event);
    shared.push_back(std::move(event));
  }
  std::vector<std::shared_ptr<const v1::MapEvent>> shared;
  void End(const absl::Status& status) override { ended.push_back(status); }
  std::vector<v1::MapEvent> offered;
  std::vector<absl::Status> ended;
};

TEST(WatchHubTest, DeletingAMapEndsItsWatchesAndForgetsIt) {
  WatchHub hub;
  auto watcher = std::make_shared<RecordingWatcher>();
  std::shared_ptr<MapWatchers> watchers = hub.For("a");
  watchers->Add(watcher);
  watchers->CountChange();
  EXPECT_EQ(hub.Find("a"), watchers);
  const uint64_t incarnation = watchers->incarnation();
  hub.EndAll("a", absl::NotFoundError("map 'a' was deleted"));
  ASSERT_EQ(watcher->ended.size(), 1u);
  EXPECT_EQ(watcher->ended[0].code(), absl::StatusCode::kNotFound);
  // Nothing kept: a new map of the name starts its own count.
  EXPECT_EQ(hub.Find("a"), nullptr);
  EXPECT_EQ(hub.For("a")->version(), 0u);
  EXPECT_NE(hub.For("a")->incarnation(), incarnation);       // another map (2^-64 of the same draw)
  hub.EndAll("never-watched", absl::NotFoundError("gone"));  // nothing to end
}

TEST(WatchHubTest, AResyncCarriesTheVersionAndRenewsTheIncarnation) {
  WatchHub hub;
  hub.Resync("nobody");  // no watchers: nothing made
  EXPECT_EQ(hub.Find("nobody"), nullptr);
  auto watcher = std::make_shared<RecordingWatcher>();
  hub.For("a")->Add(watcher);
  hub.For("a")->CountChange();
  hub.For("a")->CountChange();
  const uint64_t incarnation = hub.For("a")->incarnation();
  hub.Resync("a");
  // An import made the map anew: another map to page through.
  EXPECT_NE(hub.For("a")->incarnation(), incarnation);
  ASSERT_EQ(watcher->offered.size(), 1u);
  EXPECT_TRUE(watcher->offered[0].resync());
  EXPECT_EQ(watcher->offered[0].map_version(), 2u);
}

TEST(WatchHubTest, EveryWatcherGetsTheOneEvent) {
  WatchHub hub;
  auto a = std::make_shared<RecordingWatcher>(), b = std::make_shared<RecordingWatcher>();
  hub.For("m")->Add(a);
  hub.For("m")->Add(b);
  auto event = std::make_shared<v1::MapEvent>();
  event->add_moved_ids(7);
  hub.For("m")->Publish(event);
  // No copy per watcher: the worker publishes once, whatever the number of watchers.
  ASSERT_EQ(a->shared.size(), 1u);
  ASSERT_EQ(b->shared.size(), 1u);
  EXPECT_EQ(a->shared[0].get(), event.get());
  EXPECT_EQ(b->shared[0].get(), event.get());
}

}  // namespace
}  // namespace ratslam::server
