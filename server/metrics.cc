#include "server/metrics.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "server/status.h"

namespace ratslam::server {

void Histogram::Observe(double seconds) {
  if (!(seconds >= 0)) seconds = 0;  // NaN or a clock that stepped back
  const auto bucket = static_cast<size_t>(std::lower_bound(kBounds.begin(), kBounds.end(), seconds) - kBounds.begin());
  counts_[bucket].fetch_add(1, std::memory_order_relaxed);
  sum_ns_.fetch_add(static_cast<uint64_t>(std::min(seconds, 1e9) * 1e9), std::memory_order_relaxed);
}

std::array<uint64_t, Histogram::kBounds.size() + 1> Histogram::Cumulative() const {
  std::array<uint64_t, kBounds.size() + 1> out{};
  uint64_t total = 0;
  for (size_t i = 0; i < out.size(); ++i) out[i] = total += counts_[i].load(std::memory_order_relaxed);
  return out;
}

const char* RefusalReason(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
      return "limits";
    case grpc::StatusCode::UNAUTHENTICATED:
    case grpc::StatusCode::PERMISSION_DENIED:
      return "auth";
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::OUT_OF_RANGE:
      return "bad_input";
    default:
      return nullptr;
  }
}

namespace {

// A label value as the text format quotes it: backslash, double quote and newline escaped.
std::string Quoted(const std::string& value) {
  std::string out = "\"";
  for (char c : value) {
    if (c == '\\' || c == '"') {
      out += '\\';
      out += c;
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out + "\"";
}

// {a="x",b="y"}, with `extra` (already formatted, e.g. le="0.5") last; empty for none.
std::string Labels(const std::vector<std::string>& names, const std::vector<std::string>& values,
                   const std::string& extra = "") {
  std::string out;
  for (size_t i = 0; i < names.size() && i < values.size(); ++i) {
    absl::StrAppend(&out, out.empty() ? "" : ",", names[i], "=", Quoted(values[i]));
  }
  if (!extra.empty()) absl::StrAppend(&out, out.empty() ? "" : ",", extra);
  return out.empty() ? out : absl::StrCat("{", out, "}");
}

// HELP text escapes backslash and newline.
std::string Help(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

std::string Number(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
  // The shortest text that reads back as `v`: 0.00025, not 0.00025000000000000001.
  char text[32];
  const std::to_chars_result end = std::to_chars(text, text + sizeof text, v);
  return std::string(text, end.ptr);
}

// One family's lines, its samples sorted by label values so that scrapes compare.
template <typename Metric, typename Write>
std::string RenderFamily(const Family<Metric>& family, const char* type, Write write) {
  std::vector<std::pair<std::vector<std::string>, const Metric*>> metrics;
  family.ForEach([&](const std::vector<std::string>& values, const Metric& m) { metrics.emplace_back(values, &m); });
  std::sort(metrics.begin(), metrics.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  std::string out =
      absl::StrCat("# HELP ", family.name(), " ", Help(family.help()), "\n# TYPE ", family.name(), " ", type, "\n");
  for (const auto& [values, metric] : metrics) write(&out, values, *metric);
  return out;
}

}  // namespace

Metrics::Metrics() {
  // A counter without labels is there from the start: an alert on its rate needs it.
  lease_takeovers.With({});
}

void Metrics::AddGauge(std::string name, std::string help, std::function<double()> read) {
  MutexLock lock(&mu_);
  gauges_.push_back(Gauge{std::move(name), std::move(help), std::move(read)});
}

void Metrics::CountRefusal(const grpc::Status& status) {
  if (const char* reason = RefusalReason(status.error_code())) {
    refusals.With({reason, CodeName(status.error_code())}).Increment();
  }
}

void Metrics::ForgetMap(const std::string& map) {
  frames_received.RemoveIf(0, map);
  frames_answered.RemoveIf(0, map);
}

std::string Metrics::Render() const {
  std::vector<std::pair<std::string, std::string>> families;  // name, lines
  auto counters = [&](const Family<Counter>& family) {
    families.emplace_back(family.name(),
                          RenderFamily(family, "counter", [&](std::string* out, const auto& values, const Counter& c) {
                            absl::StrAppend(out, family.name(), Labels(family.labels(), values), " ", c.value(), "\n");
                          }));
  };
  auto histograms = [&](const Family<Histogram>& family) {
    families.emplace_back(
        family.name(), RenderFamily(family, "histogram", [&](std::string* out, const auto& values, const Histogram& h) {
          const auto cumulative = h.Cumulative();
          for (size_t i = 0; i < Histogram::kBounds.size(); ++i) {
            absl::StrAppend(out, family.name(), "_bucket",
                            Labels(family.labels(), values, absl::StrCat("le=\"", Histogram::kBoundLabels[i], "\"")),
                            " ", cumulative[i], "\n");
          }
          absl::StrAppend(out, family.name(), "_bucket", Labels(family.labels(), values, "le=\"+Inf\""), " ",
                          cumulative.back(), "\n");
          absl::StrAppend(out, family.name(), "_sum", Labels(family.labels(), values), " ", Number(h.sum()), "\n");
          absl::StrAppend(out, family.name(), "_count", Labels(family.labels(), values), " ", cumulative.back(), "\n");
        }));
  };
  for (const Family<Counter>* family :
       {&frames_received, &frames_answered, &refusals, &store_errors, &lease_takeovers, &forwarded_calls}) {
    counters(*family);
  }
  for (const Family<Histogram>* family : {&reply_seconds, &commit_seconds}) histograms(*family);
  std::vector<Gauge> gauges;
  {
    MutexLock lock(&mu_);
    gauges = gauges_;  // read outside the lock: a gauge takes locks of its own
  }
  for (const Gauge& g : gauges) {
    families.emplace_back(g.name, absl::StrCat("# HELP ", g.name, " ", Help(g.help), "\n# TYPE ", g.name, " gauge\n",
                                               g.name, " ", Number(g.read()), "\n"));
  }
  std::sort(families.begin(), families.end());
  std::string out;
  for (const auto& [name, lines] : families) out += lines;
  return out;
}

}  // namespace ratslam::server
