#include "server/handlers/localize.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "absl/strings/str_cat.h"
#include "common/field_error.h"
#include "common/status_macros.h"
#include "ratslam/v1/slam.grpc.pb.h"
#include "server/frames.h"
#include "server/reactor.h"

namespace ratslam::server {

namespace {

v1::LocalizeResponse::Status ToWireStatus(RecognitionStatus status) {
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

constexpr uint32_t kDefaultCandidates = 5;
constexpr uint32_t kMaxCandidates = 50;
// No sequence is longer (place_recognition.sequence_length's bound).
constexpr int kMaxPrevious = 99;

// The place candidates of `request`'s image and the frames before it, on a map with a
// place index. The image itself was decoded and preprocessed for its landmark answer just
// before (the engine's last_view); only the previous frames are decoded here.
absl::Status RecognizePlaceOnWorker(MapWorker& worker, uint32_t max_image_pixels, const v1::LocalizeRequest& request,
                                    v1::LocalizeResponse* response) {
  const Map& map = worker.live().map();
  if (map.places().empty()) {
    if (request.previous_size() == 0) return absl::OkStatus();  // the landmarks' answer alone
    return absl::FailedPreconditionError(
        "the map has no place index (it has no experiences yet, was mapped before places existed, or with "
        "place_recognition.enabled false): send the image alone for its landmarks' answer, or map the route again "
        "to localise from sequences (ratslam-map rebuild-places gives an old one-threshold map some)");
  }
  Engine& engine = worker.live().engine();
  const int length = std::min(request.previous_size() + 1, map.options().place_recognition().sequence_length());
  const int first = request.previous_size() + 1 - length;  // earlier frames than a sequence holds are not used
  const size_t cells = map.templates().cell_count();
  std::vector<std::vector<uint8_t>> views(static_cast<size_t>(length), std::vector<uint8_t>(cells));
  std::vector<double> moved(static_cast<size_t>(length), 0.0);
  cv::Mat decoded;
  for (int k = 0; k < length; ++k) {
    const int i = first + k;  // previous[i], or the image itself at previous_size()
    if (k > 0) moved[static_cast<size_t>(k)] = request.previous(i - 1).travelled_m();
    std::vector<uint8_t>& view = views[static_cast<size_t>(k)];
    if (i == request.previous_size()) {
      const std::span<const uint8_t> seen = engine.last_view();
      std::copy(seen.begin(), seen.end(), view.begin());
      continue;
    }
    const std::string prefix = absl::StrCat("previous[", i, "].");
    absl::StatusOr<ImageView> image = DecodeImage(request.previous(i).image(), max_image_pixels, decoded);
    if (!image.ok()) return WithMessagePrefix(WithFieldPrefix(image.status(), prefix), prefix);
    RATSLAM_RETURN_IF_ERROR(
        NamingField(engine.Preprocess(*image, view), prefix + "image", "the map's engine refused the image"));
  }
  std::vector<std::span<const uint8_t>> spans(views.begin(), views.end());
  PlaceMatch match;
  RATSLAM_RETURN_IF_ERROR(engine.RecognizePlace(map, spans, moved, &match));
  response->set_confidence(match.confidence);
  response->set_localisation(ToProto(match.status));
  response->set_sequence_frames(match.frames);
  const uint32_t count = request.max_candidates() == 0 ? kDefaultCandidates : request.max_candidates();
  for (uint32_t id :
       RankPlaces(map.places(), engine.place_scores(), map.options().place_recognition().neighbourhood(), count)) {
    v1::PlaceCandidate* out = response->add_candidates();
    out->set_place_id(id);
    const uint32_t experience = map.places().place(id).experience;
    out->set_experience_id(experience);
    const Experience& e = map.graph().experience(experience);
    out->mutable_pose()->set_x(e.x);
    out->mutable_pose()->set_y(e.y);
    out->mutable_pose()->set_theta(e.th);
    out->set_score(engine.place_scores()[id]);
  }
  return absl::OkStatus();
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
  response->set_status(ToWireStatus(recognition.status));
  const bool rival = recognition.rival != kNoId;
  response->set_rival_landmark_id(rival ? int64_t{recognition.rival} : -1);
  response->set_rival_distance(rival ? recognition.rival_distance : -1.0);
  if (event.id != kNoId) {
    response->set_landmark_id(event.id);
    for (uint32_t id : map.template_experiences(event.id)) {
      const Experience& e = map.graph().experience(id);
      v1::LocalizedExperience* out = response->add_experiences();
      out->set_experience_id(id);
      out->mutable_pose()->set_x(e.x);
      out->mutable_pose()->set_y(e.y);
      out->mutable_pose()->set_theta(e.th);
    }
  }
  return RecognizePlaceOnWorker(worker, max_image_pixels, request, response);
}

absl::Status CheckSequence(const v1::LocalizeRequest& request, uint32_t max_image_pixels) {
  if (request.max_candidates() > kMaxCandidates) {
    return FieldError("max_candidates", absl::StrCat("max_candidates must be at most ", kMaxCandidates, ", got ",
                                                     request.max_candidates()));
  }
  if (request.previous_size() > kMaxPrevious) {
    return FieldError("previous", absl::StrCat("at most ", kMaxPrevious, " previous frames (a sequence is at most ",
                                               kMaxPrevious + 1, " long), got ", request.previous_size()));
  }
  // The whole sequence decodes within one image's limit: the work lands on the map's
  // worker, ahead of every mapping session's frames.
  uint64_t pixels = ImagePixels(request.image());
  for (int i = 0; i < request.previous_size(); ++i) {
    const v1::SequenceFrame& frame = request.previous(i);
    const std::string field = absl::StrCat("previous[", i, "]");
    if (!(std::isfinite(frame.travelled_m()) && frame.travelled_m() >= 0 && frame.travelled_m() <= 1e6)) {
      return FieldError(
          field + ".travelled_m",
          absl::StrCat(field, ".travelled_m must be finite and in [0, 1e6] m, got ", frame.travelled_m()));
    }
    if (absl::Status s = CheckImage(frame.image(), max_image_pixels); !s.ok()) {
      return WithMessagePrefix(s, field + ".image: ");
    }
    pixels += ImagePixels(frame.image());
    if (pixels > max_image_pixels) {
      return absl::ResourceExhaustedError(absl::StrCat(
          "the image and its ", request.previous_size(), " previous frames are more than ", max_image_pixels,
          " pixels in all (limits.max_image_pixels, for a whole sequence); send smaller frames or fewer"));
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
  auto slot = std::make_shared<Slot>(context.limits.localizes, context.config.limits().max_concurrent_localize());
  if (!slot->ok()) {
    reactor->Finish(context.Refused(
        AllSlotsTaken(context.config.limits().max_concurrent_localize(), "Localize calls", "max_concurrent_localize")));
    return reactor;
  }
  if (absl::Status s = CheckImage(request->image(), context.config.limits().max_image_pixels()); !s.ok()) {
    slot->Release();
    reactor->Finish(context.Reply(WithMessagePrefix(s, "image: ")));
    return reactor;
  }
  // Every image of a sequence is checked before any work: one too large refuses the call.
  if (absl::Status s = CheckSequence(*request, context.config.limits().max_image_pixels()); !s.ok()) {
    slot->Release();
    reactor->Finish(context.Reply(s));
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
        std::shared_ptr<v1::MapService::Stub> stub = v1::MapService::NewStub(context.forwarder.ChannelTo(owner));
        Forwarder::ForwardedCall forwarded =
            context.forwarder.ContextFor(owner, Access::kRead, ClientHost(*call, std::nullopt), call->deadline());
        context.metrics.forwarded_calls.With({"unary"}).Increment();
        reactor->CancelWith(forwarded.context);
        grpc::ClientContext* client = forwarded.context.get();
        stub->async()->Localize(
            client, request, response,
            [stub, client = forwarded.context, proven = context.forwarder.AnsweredBy(owner, forwarded.nonce), owner,
             response, reactor, slot](grpc::Status status) {
              status = Forwarder::ProvenAnswer(*client, proven, owner, status);
              if (!status.ok()) response->Clear();
              slot->Release();
              reactor->Finish(status);
            });
      },
      peer.has_value());
  return reactor;
}

}  // namespace ratslam::server
