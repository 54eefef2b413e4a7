#include "server/watch_hub.h"

#include <algorithm>
#include <utility>

#include "absl/random/random.h"

namespace ratslam::server {

uint64_t MapWatchers::Draw() {
  absl::BitGen bits;  // seeded from the system's entropy; never throws, unlike random_device
  return absl::Uniform<uint64_t>(bits);
}

void MapWatchers::Add(std::shared_ptr<MapWatcher> watcher) {
  MutexLock lock(&mu_);
  watchers_.push_back(std::move(watcher));
  count_.store(static_cast<int>(watchers_.size()), std::memory_order_release);
}

void MapWatchers::Remove(const MapWatcher* watcher) {
  MutexLock lock(&mu_);
  std::erase_if(watchers_, [watcher](const std::shared_ptr<MapWatcher>& w) { return w.get() == watcher; });
  count_.store(static_cast<int>(watchers_.size()), std::memory_order_release);
}

std::vector<std::shared_ptr<MapWatcher>> MapWatchers::Watchers() {
  MutexLock lock(&mu_);
  return watchers_;
}

void MapWatchers::Publish(std::shared_ptr<const v1::MapEvent> event) {
  const size_t bytes = event->ByteSizeLong();  // once, not per watcher
  for (const std::shared_ptr<MapWatcher>& watcher : Watchers()) watcher->Offer(event, bytes);
}

void MapWatchers::EndAll(const absl::Status& status) {
  for (const std::shared_ptr<MapWatcher>& watcher : Watchers()) watcher->End(status);
}

std::shared_ptr<MapWatchers> WatchHub::For(const std::string& map) {
  MutexLock lock(&mu_);
  std::shared_ptr<MapWatchers>& watchers = maps_[map];
  if (watchers == nullptr) watchers = std::make_shared<MapWatchers>();
  return watchers;
}

std::shared_ptr<MapWatchers> WatchHub::Find(const std::string& map) {
  MutexLock lock(&mu_);
  auto it = maps_.find(map);
  return it == maps_.end() ? nullptr : it->second;
}

std::vector<std::pair<std::string, std::shared_ptr<MapWatchers>>> WatchHub::Watched() {
  std::vector<std::pair<std::string, std::shared_ptr<MapWatchers>>> watched;
  MutexLock lock(&mu_);
  for (const auto& [map, watchers] : maps_) {
    if (watchers->watched()) watched.emplace_back(map, watchers);
  }
  return watched;
}

void WatchHub::EndAll(const std::string& map, const absl::Status& status) {
  std::shared_ptr<MapWatchers> watchers;
  {
    MutexLock lock(&mu_);
    auto it = maps_.find(map);
    if (it == maps_.end()) return;
    watchers = std::move(it->second);
    maps_.erase(it);
  }
  watchers->EndAll(status);
}

void WatchHub::Resync(const std::string& map, const v1::MapStats* stats) {
  std::shared_ptr<MapWatchers> watchers = Find(map);
  if (watchers == nullptr) return;
  watchers->Renew();
  auto resync = std::make_shared<v1::MapEvent>();
  resync->set_resync(true);
  resync->set_map_version(watchers->version());
  if (stats != nullptr) *resync->mutable_stats() = *stats;
  watchers->Publish(std::move(resync));
}

}  // namespace ratslam::server
