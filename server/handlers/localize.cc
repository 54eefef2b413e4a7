#include "server/handlers/localize.h"

#include <memory>
#include <string>

#include <opencv2/core/mat.hpp>

#include "absl/strings/str_cat.h"
#include "common/field_error.h"
#include "common/status_macros.h"
#include "server/frames.h"
#include "ratslam/v1/slam.grpc.pb.h"
#include "server/reactor.h"

namespace ratslam::server {

namespace {

v1::LocalizeResponse::Status ToProto(RecognitionStatus status) {
  switch (status) {
    case RecognitionStatus::kFound:
      return v1::LocalizeResponse::STATUS_FOUND;
    case RecognitionStatus::kAmbiguous:
      return v1::LocalizeResponse::STATUS_AMBIGUOUS;
    case RecognitionStatus::kNotFound:
      return v1::LocalizeResponse::STATUS_NOT_FOUND;
  }
  return v1::LocalizeResponse::STATUS_UNSPECIFIED;
}

// The answer to `request`, on the map's worker thread (the map to itself).
absl::Status LocalizeOnWorker(MapWorker& worker, uint32_t max_image_pixels, const v1::LocalizeRequest& request,
                              const RecognitionOptions& options, v1::LocalizeResponse* response) {
  cv::Mat decoded;
  RATSLAM_ASSIGN_OR_RETURN(const ImageView image, DecodeImage(request.image(), max_image_pixels, decoded));
  const Map& map = worker.live().map();
  Recognition recognition;
  RATSLAM_RETURN_IF_ERROR(NamingField(worker.live().engine().Recognize(map, image, options, &recognition), "image",
                                      "the map's engine refused the image"));
  const LandmarkEvent& event = recognition.landmark;
  response->set_distance(ToLandmarkEvent(event).distance());
  response->set_status(ToProto(recognition.status));
  const bool rival = recognition.rival != kNoId;
  response->set_rival_landmark_id(rival ? int64_t{recognition.rival} : -1);
  response->set_rival_distance(rival ? recognition.rival_distance : -1.0);
  if (event.id != kNoId) {
    response->set_landmark_id(event.id);
    for (uint32_t id : map.template_info(event.id).experiences) {
      const Experience& e = map.graph().experience(id);
      v1::LocalizedExperience* out = response->add_experiences();
      out->set_experience_id(id);
      out->mutable_pose()->set_x(e.x);
      out->mutable_pose()->set_y(e.y);
      out->mutable_pose()->set_theta(e.th);
    }
  }
  return absl::OkStatus();
}

}  // namespace

grpc::ServerUnaryReactor* Localize(ServiceContext& context, grpc::CallbackServerContext* call,
                                   const v1::LocalizeRequest* request, v1::LocalizeResponse* response) {
  auto* reactor = new UnaryReactor();
  std::optional<PeerCall> peer;
  if (grpc::Status auth = context.Authorize(call, Access::kRead, nullptr, &peer); !auth.ok()) {
    reactor->Finish(auth);
    return reactor;
  }
  // A forwarding server gets this server's proof at once, not only with the answer: a
  // deadline it reaches first is then told from a stranger's silence.
  if (peer) reactor->StartSendInitialMetadata();
  // The request (up to max_message_bytes) is held until answered: a flood is refused.
  auto slot = std::make_shared<Slot>(context.localizes, context.config.limits().max_concurrent_localize());
  if (!slot->ok()) {
    reactor->Finish(
        AllSlotsTaken(context.config.limits().max_concurrent_localize(), "Localize calls", "max_concurrent_localize"));
    return reactor;
  }
  if (absl::Status s = CheckImage(request->image(), context.config.limits().max_image_pixels()); !s.ok()) {
    slot->Release();
    reactor->Finish(context.Reply(WithMessagePrefix(s, "image: ")));
    return reactor;
  }
  RecognitionOptions recognition_options;
  if (request->rival_ratio() != 0) {
    if (!(request->rival_ratio() > 0 && request->rival_ratio() <= 1)) {
      slot->Release();
      reactor->Finish(context.Reply(FieldError(
          "rival_ratio", absl::StrCat("rival_ratio must be in (0, 1] (or 0 for 0.8), got ", request->rival_ratio()))));
      return reactor;
    }
    recognition_options.rival_ratio = request->rival_ratio();
  }
  context.OnMap(
      request->map(),
      [&context, request, response, recognition_options](MapWorker& worker) {
        return LocalizeOnWorker(worker, context.config.limits().max_image_pixels(), *request, recognition_options,
                                response);
      },
      [&context, reactor, slot](const absl::Status& status) {
        slot->Release();
        reactor->Finish(context.Reply(status));
      },
      [&context, call, request, response, reactor, slot](const std::string& owner) {
        // The map's writer answers into this call's response, and its status is passed on
        // once it proved it is one of the cluster's servers (else the answer is dropped).
        std::shared_ptr<v1::MapService::Stub> stub = v1::MapService::NewStub(context.ChannelTo(owner));
        ServiceContext::ForwardedCall forwarded = context.ForwardedContext(
            owner, Access::kRead, ServiceContext::ClientHost(*call, std::nullopt), call->deadline());
        reactor->CancelWith(forwarded.context);
        grpc::ClientContext* client = forwarded.context.get();
        stub->async()->Localize(client, request, response,
                                [stub, client = forwarded.context, proven = context.AnsweredBy(owner, forwarded.nonce),
                                 owner, response, reactor, slot](grpc::Status status) {
                                  status = ServiceContext::ProvenAnswer(*client, proven, owner, status);
                                  if (!status.ok()) response->Clear();
                                  slot->Release();
                                  reactor->Finish(status);
                                });
      },
      peer.has_value());
  return reactor;
}

}  // namespace ratslam::server
