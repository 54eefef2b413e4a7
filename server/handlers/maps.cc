#include "server/handlers/maps.h"

#include <algorithm>
#include <functional>
#include <memory>
#include <utility>
#include <vector>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "common/field_error.h"
#include "common/status_macros.h"
#include "core/options.h"
#include "google/protobuf/util/time_util.h"
#include "server/reactor.h"

namespace ratslam::server {
namespace {

// Runs `work` on the control executor and finishes the call with its status.
grpc::ServerUnaryReactor* OnControl(ServiceContext& context, grpc::CallbackServerContext* call, Access needed,
                                    std::function<absl::Status()> work) {
  auto* reactor = new UnaryReactor();
  if (grpc::Status auth = context.Authorize(call, needed); !auth.ok()) {
    reactor->Finish(auth);
    return reactor;
  }
  context.control.Post([&context, reactor, work = std::move(work)] { reactor->Finish(context.Reply(work())); });
  return reactor;
}

int OpenSessions(ServiceContext& context, const std::string& map) {
  const std::shared_ptr<MapWorker> worker = context.registry.Find(map);
  return worker ? worker->sessions() : 0;
}

// The store's ISO 8601 text as a Timestamp (unset if it does not parse).
void SetTimestamp(const std::string& iso, google::protobuf::Timestamp* out) {
  if (!google::protobuf::util::TimeUtil::FromString(iso, out)) out->Clear();
}

}  // namespace

absl::StatusOr<std::string> RequestedMap(const std::string& map, const std::string& name, bool may_be_empty) {
  if (!map.empty() && !name.empty() && map != name) {
    return FieldError("name", absl::StrCat("map ('", map, "') and its old spelling name ('", name,
                                           "') are both set and differ; set map only"));
  }
  std::string requested = map.empty() ? name : map;
  if (!(may_be_empty && requested.empty())) RATSLAM_RETURN_IF_ERROR(storage::ValidateMapName(requested));
  return requested;
}

void FillMapInfo(const storage::MapInfo& info, int open_sessions, v1::MapInfo* out) {
  out->set_name(info.name);
  out->set_created_at(info.created_at);
  out->set_updated_at(info.updated_at);
  SetTimestamp(info.created_at, out->mutable_create_time());
  SetTimestamp(info.updated_at, out->mutable_update_time());
  *out->mutable_options() = info.options;
  out->set_writer_address(info.writer_address);
  out->set_open_session_count(static_cast<uint64_t>(open_sessions));
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
  out->set_open_sessions(static_cast<uint32_t>(open_sessions));  // for older clients
#pragma GCC diagnostic pop
}

grpc::ServerUnaryReactor* CreateMap(ServiceContext& context, grpc::CallbackServerContext* call,
                                    const v1::CreateMapRequest* request, v1::MapInfo* response) {
  return OnControl(context, call, Access::kWrite, [&context, request, response]() -> absl::Status {
    RATSLAM_ASSIGN_OR_RETURN(const std::string name, RequestedMap(*request));
    const RatSlamOptions options = MergeOptions(context.config.default_options(), request->options());
    RATSLAM_RETURN_IF_ERROR(WithFieldPrefix(ValidateOptions(options), "options."));
    RATSLAM_RETURN_IF_ERROR(CheckOptionsWithinLimits(options, context.config.limits()));
    RATSLAM_ASSIGN_OR_RETURN(const CallLimits::MapReservation room, context.limits.ReserveAnotherMap(*context.store));
    RATSLAM_ASSIGN_OR_RETURN(const storage::MapInfo info, context.store->CreateMap(name, options));
    // Every field set: the snapshot says exactly what the map runs with.
    FillMapInfo(info, 0, response);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* ListMaps(ServiceContext& context, grpc::CallbackServerContext* call,
                                   const v1::ListMapsRequest* request, v1::ListMapsResponse* response) {
  return OnControl(context, call, Access::kRead, [&context, request, response]() -> absl::Status {
    // The token is the last name of the page before, and pages go by name.
    std::string after;
    if (!request->page_token().empty() &&
        (!absl::WebSafeBase64Unescape(request->page_token(), &after) || !storage::ValidateMapName(after).ok())) {
      return FieldError(
          "page_token",
          "page_token is not one that ListMaps gave: pass the previous page's next_page_token unchanged, or none for "
          "the first page");
    }
    RATSLAM_ASSIGN_OR_RETURN(std::vector<storage::MapInfo> maps, context.store->ListMaps());
    std::sort(maps.begin(), maps.end(), [](const auto& a, const auto& b) { return a.name < b.name; });
    static constexpr uint32_t kMaxPage = 1000;
    const size_t page_size = request->page_size() == 0 ? maps.size() : std::min(request->page_size(), kMaxPage);
    auto it = std::upper_bound(maps.begin(), maps.end(), after,
                               [](const std::string& name, const storage::MapInfo& m) { return name < m.name; });
    for (; it != maps.end() && static_cast<size_t>(response->maps_size()) < page_size; ++it) {
      FillMapInfo(*it, OpenSessions(context, it->name), response->add_maps());
    }
    if (it != maps.end()) response->set_next_page_token(absl::WebSafeBase64Escape(response->maps().rbegin()->name()));
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* GetMap(ServiceContext& context, grpc::CallbackServerContext* call,
                                 const v1::GetMapRequest* request, v1::MapInfo* response) {
  return OnControl(context, call, Access::kRead, [&context, request, response]() -> absl::Status {
    RATSLAM_ASSIGN_OR_RETURN(const std::string name, RequestedMap(*request));
    RATSLAM_ASSIGN_OR_RETURN(const storage::MapInfo info, context.store->GetMap(name));
    FillMapInfo(info, OpenSessions(context, info.name), response);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* DeleteMap(ServiceContext& context, grpc::CallbackServerContext* call,
                                    const v1::DeleteMapRequest* request) {
  return OnControl(context, call, Access::kWrite, [&context, request]() -> absl::Status {
    RATSLAM_ASSIGN_OR_RETURN(const std::string name, RequestedMap(*request));
    RATSLAM_RETURN_IF_ERROR(context.store->GetMap(name).status());
    RATSLAM_RETURN_IF_ERROR(context.registry.Unload(name));
    RATSLAM_RETURN_IF_ERROR(context.store->DeleteMap(name));
    context.watch_hub.EndAll(name, absl::NotFoundError(absl::StrCat("map '", name, "' was deleted")));
    context.metrics.ForgetMap(name);
    return absl::OkStatus();
  });
}

absl::Status FillMapStats(ServiceContext& context, const std::string& map, v1::MapStats* response) {
  RATSLAM_RETURN_IF_ERROR(storage::ValidateMapName(map));
  RATSLAM_ASSIGN_OR_RETURN(const storage::MapStats stats, context.store->GetStats(map));
  response->set_landmarks(stats.templates);
  response->set_experiences(stats.experiences);
  response->set_links(stats.links);
  response->set_sessions(stats.sessions);
  response->set_open_sessions(stats.open_sessions);
  response->set_template_bytes(stats.template_bytes);
  response->set_graph_bytes(stats.graph_bytes);
  response->set_bytes_on_disk(stats.map_bytes);
  response->set_database_bytes(stats.database_bytes);
  response->set_last_update(stats.last_update);
  SetTimestamp(stats.last_update, response->mutable_update_time());
  // A loaded map's thresholds are newer than the last ones checkpointed.
  MapWorker::ThresholdsNow now{stats.thresholds, stats.threshold_samples};
  if (const std::shared_ptr<MapWorker> worker = context.registry.Find(map)) now = worker->thresholds();
  response->set_create_threshold(now.thresholds.create);
  response->set_recognize_threshold(now.thresholds.recognize);
  response->set_adaptive_thresholds(stats.adaptive_thresholds);
  response->set_threshold_samples(now.samples);
  response->set_places(stats.places);
  response->set_place_bytes(stats.place_bytes);
  return absl::OkStatus();
}

grpc::ServerUnaryReactor* GetMapStats(ServiceContext& context, grpc::CallbackServerContext* call,
                                      const v1::GetMapStatsRequest* request, v1::MapStats* response) {
  return OnControl(context, call, Access::kRead,
                   [&context, request, response] { return FillMapStats(context, request->map(), response); });
}

grpc::ServerUnaryReactor* GetMetrics(ServiceContext& context, grpc::CallbackServerContext* call,
                                     v1::Metrics* response) {
  auto* reactor = new UnaryReactor();
  grpc::Status auth = context.Authorize(call, Access::kRead);
  if (auth.ok()) response->set_text(context.metrics.Render());
  reactor->Finish(auth);
  return reactor;
}

}  // namespace ratslam::server
