// Request handling: the bytes as a sequence of length-delimited StreamRequest messages,
// taken as a session would take them: an `open` first, then frames checked, decoded and
// run by the engine on a map (mapping or localising, as the open says).
#include <cstddef>
#include <cstdint>
#include <memory>

#include "core/engine.h"
#include "google/protobuf/io/coded_stream.h"
#include "google/protobuf/stubs/logging.h"
#include "google/protobuf/io/zero_copy_stream_impl_lite.h"
#include "google/protobuf/util/delimited_message_util.h"
#include "ratslam/v1/slam.pb.h"
#include "server/frames.h"

namespace {

ratslam::RatSlamOptions Options() {
  ratslam::RatSlamOptions o;
  o.mutable_local_view()->set_template_x_size(16);
  o.mutable_local_view()->set_template_y_size(4);
  o.mutable_local_view()->set_vt_shift_match(2);
  o.mutable_pose_cells()->set_pc_dim_xy(11);
  o.mutable_pose_cells()->set_pc_dim_th(9);
  return o;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  google::protobuf::SetLogHandler(nullptr);  // invalid UTF-8 in string fields is logged, and expected
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::unique_ptr<ratslam::Engine> engine = std::move(*ratslam::Engine::Create(Options()));
  google::protobuf::io::ArrayInputStream input(data, static_cast<int>(size));
  ratslam::v1::StreamRequest request;
  bool clean_eof = false;
  if (!google::protobuf::util::ParseDelimitedFromZeroCopyStream(&request, &input, &clean_eof)) return 0;
  if (!request.has_open()) return 0;
  const bool mapping = request.open().mode() == ratslam::v1::OpenSession::MODE_MAPPING;
  auto map = engine->NewMap();
  ratslam::Agent agent = engine->NewAgent();
  ratslam::FrameResult result;
  cv::Mat decoded;
  for (int frames = 0; frames < 64; ++frames) {
    if (!google::protobuf::util::ParseDelimitedFromZeroCopyStream(&request, &input, &clean_eof)) break;
    if (!request.has_frame()) break;  // a second open ends the session, as the server does
    const ratslam::v1::Frame& frame = request.frame();
    if (!ratslam::server::CheckFrame(frame, 1 << 16).ok()) break;
    absl::StatusOr<ratslam::Frame> engine_frame = ratslam::server::ToEngineFrame(frame, 1 << 16, decoded);
    if (!engine_frame.ok()) break;
    const absl::Status stepped = mapping ? engine->Step(*map, agent, *engine_frame, &result)
                                         : engine->Localize(*map, agent, *engine_frame, &result);
    if (!stepped.ok()) break;
    ratslam::server::ToPoseUpdate(frame.seq(), result);
  }
  return 0;
}
