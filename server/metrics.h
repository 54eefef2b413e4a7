// What a fleet's operators scrape: counters, gauges and histograms of the server, in
// Prometheus's text exposition format (version 0.0.4), served as GET /metrics on the HTTP
// listener and as MapService.GetMetrics. docs/operations.md lists every metric and what
// an alert on it would watch.
//
// Counting costs an atomic add: a handler looks its labelled counter up once (With) and
// keeps it; a series removed meanwhile (its map deleted) lives on for the holder and is no
// longer rendered.
#ifndef RATSLAM_SERVER_METRICS_H_
#define RATSLAM_SERVER_METRICS_H_

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "common/mutex.h"
#include "grpcpp/support/status.h"

namespace ratslam::server {

class Counter {
 public:
  void Increment(uint64_t n = 1) { value_.fetch_add(n, std::memory_order_relaxed); }
  uint64_t value() const { return value_.load(std::memory_order_relaxed); }

 private:
  std::atomic<uint64_t> value_{0};
};

// Seconds, in buckets from 100 µs to 10 s (a frame's reply, a store's commit).
class Histogram {
 public:
  static constexpr std::array<double, 12> kBounds = {0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005,
                                                     0.01,   0.025,   0.05,   0.1,   1,      10};
  // The same as the `le` labels write them.
  static constexpr std::array<const char*, kBounds.size()> kBoundLabels = {
      "0.0001", "0.00025", "0.0005", "0.001", "0.0025", "0.005", "0.01", "0.025", "0.05", "0.1", "1", "10"};
  void Observe(double seconds);
  // Cumulative counts per bound, then the count of all; and the sum.
  std::array<uint64_t, kBounds.size() + 1> Cumulative() const;
  double sum() const { return static_cast<double>(sum_ns_.load(std::memory_order_relaxed)) * 1e-9; }

 private:
  std::array<std::atomic<uint64_t>, kBounds.size() + 1> counts_{};  // the last: above every bound
  std::atomic<uint64_t> sum_ns_{0};
};

// Metrics of one name told apart by their labels' values.
template <typename Metric>
class Family {
 public:
  Family(std::string name, std::string help, std::vector<std::string> labels)
      : name_(std::move(name)), help_(std::move(help)), labels_(std::move(labels)) {}

  // The metric with these label values (as many as the family's labels), made at the
  // first call.
  Metric& With(const std::vector<std::string>& values) ABSL_LOCKS_EXCLUDED(mu_) { return *Shared(values); }
  // The same, for a holder that may outlive the series (RemoveIf).
  std::shared_ptr<Metric> Shared(const std::vector<std::string>& values) ABSL_LOCKS_EXCLUDED(mu_) {
    MutexLock lock(&mu_);
    std::shared_ptr<Metric>& metric = metrics_[values];
    if (metric == nullptr) metric = std::make_shared<Metric>();
    return metric;
  }
  // Drops the series whose label `label` (an index into labels()) is `value`: a deleted
  // map's, so that maps made and deleted over a server's life do not pile up.
  void RemoveIf(size_t label, const std::string& value) ABSL_LOCKS_EXCLUDED(mu_) {
    MutexLock lock(&mu_);
    for (auto it = metrics_.begin(); it != metrics_.end();) {
      if (it->first.size() > label && it->first[label] == value) {
        metrics_.erase(it++);
      } else {
        ++it;
      }
    }
  }

  const std::string& name() const { return name_; }
  const std::string& help() const { return help_; }
  const std::vector<std::string>& labels() const { return labels_; }
  // Calls `each` with every metric's label values and the metric, in no set order.
  void ForEach(const std::function<void(const std::vector<std::string>&, const Metric&)>& each) const
      ABSL_LOCKS_EXCLUDED(mu_) {
    MutexLock lock(&mu_);
    for (const auto& [values, metric] : metrics_) each(values, *metric);
  }

 private:
  const std::string name_, help_;
  const std::vector<std::string> labels_;
  mutable Mutex mu_;
  absl::flat_hash_map<std::vector<std::string>, std::shared_ptr<Metric>> metrics_ ABSL_GUARDED_BY(mu_);
};

// Why a call was refused, for ratslam_refusals_total: "limits" (RESOURCE_EXHAUSTED),
// "auth" (UNAUTHENTICATED, PERMISSION_DENIED), "bad_input" (INVALID_ARGUMENT,
// OUT_OF_RANGE), or null for a status that is no refusal.
const char* RefusalReason(grpc::StatusCode code);

class Metrics {
 public:
  Metrics();

  // A gauge read when scraped, from the thread that renders (any).
  void AddGauge(std::string name, std::string help, std::function<double()> read);
  // Counts `status` in ratslam_refusals_total when it is a refusal (RefusalReason).
  void CountRefusal(const grpc::Status& status);
  // A map is gone: its series go too.
  void ForgetMap(const std::string& map);

  // Every metric, sorted by name, in Prometheus's text format.
  std::string Render() const;

  Family<Counter> frames_received{"ratslam_frames_received_total",
                                  "Frames accepted from clients' streams, by map and session mode.",
                                  {"map", "mode"}};
  Family<Counter> frames_answered{
      "ratslam_frames_answered_total", "Frames answered with a pose, by map and session mode.", {"map", "mode"}};
  Family<Histogram> reply_seconds{
      "ratslam_reply_seconds", "From a frame accepted to its pose queued for the client, by session mode.", {"mode"}};
  Family<Histogram> commit_seconds{
      "ratslam_commit_seconds", "One commit of a map's frames to the store, by its outcome.", {"outcome"}};
  Family<Counter> refusals{
      "ratslam_refusals_total", "Calls and streams refused, by reason: limits, auth or bad_input.", {"reason", "code"}};
  Family<Counter> store_errors{
      "ratslam_store_errors_total", "Commits to the store that failed, by gRPC status code.", {"code"}};
  Family<Counter> lease_takeovers{
      "ratslam_lease_takeovers_total",
      "Maps another server took over from this one: a commit refused because the shared store's lease had passed.",
      {}};
  Family<Counter> forwarded_calls{"ratslam_forwarded_calls_total",
                                  "Calls passed on to the server writing their map, by kind (stream, unary, watch).",
                                  {"kind"}};

 private:
  struct Gauge {
    std::string name, help;
    std::function<double()> read;
  };
  mutable Mutex mu_;
  std::vector<Gauge> gauges_ ABSL_GUARDED_BY(mu_);
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_METRICS_H_
