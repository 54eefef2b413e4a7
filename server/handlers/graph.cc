#include "server/handlers/graph.h"

#include <algorithm>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core/mat.hpp>
#include <opencv2/imgcodecs.hpp>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "common/field_error.h"
#include "common/status_macros.h"
#include "ratslam/v1/server.pb.h"
#include "ratslam/v1/slam.grpc.pb.h"
#include "server/map_content.h"
#include "server/reactor.h"

namespace ratslam::server {
namespace {

// The call's answer when every map-read slot is taken, or its slot.
std::shared_ptr<Slot> MapReadSlot(ServiceContext& context, UnaryReactor* reactor) {
  auto slot = std::make_shared<Slot>(context.limits.map_reads, context.config.limits().max_concurrent_map_reads());
  if (!slot->ok()) {
    reactor->Finish(context.Refused(AllSlotsTaken(context.config.limits().max_concurrent_map_reads(),
                                                  "GetMapGraph and GetLandmark calls", "max_concurrent_map_reads")));
    return nullptr;
  }
  return slot;
}

// Runs `work` on the map's worker and finishes the call with its status; for a map another
// server writes, `forward` asks that server instead (its stub, its client context, and
// the callback that finishes the call).
using Forward = std::function<void(v1::MapService::Stub&, grpc::ClientContext*, std::function<void(grpc::Status)>)>;
void ReadOnWorker(ServiceContext& context, grpc::CallbackServerContext* call, bool from_peer, UnaryReactor* reactor,
                  std::shared_ptr<Slot> slot, const std::string& map, std::function<absl::Status(MapWorker&)> work,
                  Forward forward) {
  context.OnMap(
      map, std::move(work),
      [&context, reactor, slot](const absl::Status& status) {
        slot->Release();
        reactor->Finish(context.Reply(status));
      },
      [&context, call, reactor, slot, forward = std::move(forward)](const std::string& owner) {
        std::shared_ptr<v1::MapService::Stub> stub = v1::MapService::NewStub(context.forwarder.ChannelTo(owner));
        Forwarder::ForwardedCall forwarded =
            context.forwarder.ContextFor(owner, Access::kRead, ClientHost(*call, std::nullopt), call->deadline());
        context.metrics.forwarded_calls.With({"unary"}).Increment();
        reactor->CancelWith(forwarded.context);
        forward(*stub, forwarded.context.get(),
                [stub, client = forwarded.context, proven = context.forwarder.AnsweredBy(owner, forwarded.nonce), owner,
                 reactor, slot](grpc::Status status) {
                  // What an unproven peer answered is dropped: the call fails, and its
                  // response is not sent.
                  slot->Release();
                  reactor->Finish(Forwarder::ProvenAnswer(*client, proven, owner, status));
                });
      },
      from_peer);
}

absl::StatusOr<v1::GraphPageToken> ParsePageToken(const v1::GetMapGraphRequest& request) {
  v1::GraphPageToken token;
  if (request.page_token().empty()) return token;
  std::string bytes;
  if (!absl::WebSafeBase64Unescape(request.page_token(), &bytes) || !token.ParseFromString(bytes) ||
      token.map() != request.map() || token.next() == 0 ||
      token.next() >= token.experiences() + token.links() + token.landmarks()) {
    return FieldError(
        "page_token",
        absl::StrCat("page_token is not one that GetMapGraph gave for map '", request.map(),
                     "': pass the previous page's next_page_token unchanged, or none for the first page"));
  }
  return token;
}

// One page of the paging `token` describes (a first page when it holds no totals yet).
absl::Status GraphPage(const MapWorker& worker, const Map& map, v1::GraphPageToken token, uint32_t page_size,
                       v1::MapGraph* response) {
  const uint64_t experiences = map.graph().size(), links = map.graph().links().size(),
                 landmarks = map.templates().size();
  if (token.next() == 0) {
    token.set_map(worker.name());
    token.set_incarnation(worker.incarnation());
    token.set_experiences(experiences);
    token.set_links(links);
    token.set_landmarks(landmarks);
  } else if (token.incarnation() != worker.incarnation() || token.experiences() > experiences ||
             token.links() > links || token.landmarks() > landmarks) {
    return FieldError("page_token",
                      absl::StrCat("page_token is for another map '", worker.name(),
                                   "' than there is now (deleted and made again, or replaced by an import, since "
                                   "the first page; or the server restarted); start again from the first page"));
  }
  const uint64_t first_link = token.experiences(), first_landmark = first_link + token.links(),
                 total = first_landmark + token.landmarks();
  const uint64_t end = std::min(total, token.next() + page_size);
  response->set_total_experiences(token.experiences());
  response->set_total_links(token.links());
  response->set_total_landmarks(token.landmarks());
  response->set_map_version(worker.version());
  for (uint64_t i = token.next(); i < end; ++i) {
    if (i < first_link) {
      ToGraphExperience(map, static_cast<uint32_t>(i), response->add_experiences());
    } else if (i < first_landmark) {
      ToGraphLink(map, static_cast<uint32_t>(i - first_link), response->add_links());
    } else {
      ToGraphLandmark(map, static_cast<uint32_t>(i - first_landmark), response->add_landmarks());
    }
  }
  if (end < total) {
    token.set_next(end);
    response->set_next_page_token(absl::WebSafeBase64Escape(token.SerializeAsString()));
  }
  return absl::OkStatus();
}

absl::Status LandmarkOf(const MapWorker& worker, const Map& map, uint64_t id, uint32_t scale, v1::Landmark* out) {
  if (id >= map.templates().size()) {
    return absl::NotFoundError(
        absl::StrCat("map '", worker.name(), "' has no landmark ", id, " (it has ", map.templates().size(), ")"));
  }
  const auto landmark = static_cast<uint32_t>(id);
  const int width = map.options().local_view().template_x_size();
  const int height = map.options().local_view().template_y_size();
  if (scale == 0) scale = std::clamp<uint32_t>((kLandmarkMinWidth + width - 1) / width, 1, kMaxLandmarkScale);
  // The picture is made on the map's worker: a large template scaled far must not stall
  // mapping.
  const uint64_t pixels = uint64_t{static_cast<uint32_t>(width)} * static_cast<uint32_t>(height) * scale * scale;
  if (pixels > kMaxLandmarkPixels) {
    return FieldError("scale", absl::StrCat("scale ", scale, " makes a ", width * scale, "x", height * scale,
                                            " picture, over ", kMaxLandmarkPixels, " pixels; ask for less"));
  }
  // Nearest-neighbour: every cell a visible square, as the matcher sees it.
  const std::span<const uint8_t> cells = map.templates().cells(landmark);
  cv::Mat image(height * static_cast<int>(scale), width * static_cast<int>(scale), CV_8UC1);
  for (int y = 0; y < image.rows; ++y) {
    uint8_t* row = image.ptr<uint8_t>(y);
    const uint8_t* source = cells.data() + static_cast<size_t>(y / scale) * width;
    for (int x = 0; x < image.cols; ++x) row[x] = source[x / scale];
  }
  std::vector<uint8_t> png;
  if (!cv::imencode(".png", image, png)) return absl::InternalError("encoding the landmark as PNG failed");
  ToGraphLandmark(map, landmark, out->mutable_landmark());
  out->set_png(png.data(), png.size());
  out->set_width(width);
  out->set_height(height);
  out->set_scale(scale);
  for (uint32_t e : map.template_experiences(landmark)) {
    const Experience& experience = map.graph().experience(e);
    v1::LocalizedExperience* pose = out->add_experience_poses();
    pose->set_experience_id(e);
    pose->mutable_pose()->set_x(experience.x);
    pose->mutable_pose()->set_y(experience.y);
    pose->mutable_pose()->set_theta(experience.th);
  }
  return absl::OkStatus();
}

}  // namespace

grpc::ServerUnaryReactor* GetMapGraph(ServiceContext& context, grpc::CallbackServerContext* call,
                                      const v1::GetMapGraphRequest* request, v1::MapGraph* response) {
  auto* reactor = new UnaryReactor();
  std::optional<PeerCall> peer;
  if (grpc::Status auth = context.Authorize(call, Access::kRead, nullptr, &peer); !auth.ok()) {
    reactor->Finish(auth);
    return reactor;
  }
  if (peer) reactor->StartSendInitialMetadata();  // the proof, before the answer (see Localize)
  absl::StatusOr<v1::GraphPageToken> token = ParsePageToken(*request);
  if (!token.ok()) {
    reactor->Finish(context.Reply(token.status()));
    return reactor;
  }
  std::shared_ptr<Slot> slot = MapReadSlot(context, reactor);
  if (slot == nullptr) return reactor;
  const uint32_t page_size =
      request->page_size() == 0 ? kDefaultGraphPageSize : std::min(request->page_size(), kMaxGraphPageSize);
  ReadOnWorker(
      context, call, peer.has_value(), reactor, std::move(slot), request->map(),
      [token = *std::move(token), page_size, response](MapWorker& worker) {
        return GraphPage(worker, worker.live().map(), token, page_size, response);
      },
      [request, response](v1::MapService::Stub& stub, grpc::ClientContext* client,
                          std::function<void(grpc::Status)> finish) {
        stub.async()->GetMapGraph(client, request, response, std::move(finish));
      });
  return reactor;
}

grpc::ServerUnaryReactor* GetLandmark(ServiceContext& context, grpc::CallbackServerContext* call,
                                      const v1::GetLandmarkRequest* request, v1::Landmark* response) {
  auto* reactor = new UnaryReactor();
  std::optional<PeerCall> peer;
  if (grpc::Status auth = context.Authorize(call, Access::kRead, nullptr, &peer); !auth.ok()) {
    reactor->Finish(auth);
    return reactor;
  }
  if (peer) reactor->StartSendInitialMetadata();  // the proof, before the answer (see Localize)
  if (request->scale() > kMaxLandmarkScale) {
    reactor->Finish(context.Reply(FieldError("scale", absl::StrCat("scale must be at most ", kMaxLandmarkScale,
                                                                   " (0: automatic), got ", request->scale()))));
    return reactor;
  }
  std::shared_ptr<Slot> slot = MapReadSlot(context, reactor);
  if (slot == nullptr) return reactor;
  ReadOnWorker(
      context, call, peer.has_value(), reactor, std::move(slot), request->map(),
      [request, response](MapWorker& worker) {
        return LandmarkOf(worker, worker.live().map(), request->id(), request->scale(), response);
      },
      [request, response](v1::MapService::Stub& stub, grpc::ClientContext* client,
                          std::function<void(grpc::Status)> finish) {
        stub.async()->GetLandmark(client, request, response, std::move(finish));
      });
  return reactor;
}

}  // namespace ratslam::server
