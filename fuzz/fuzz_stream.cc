// Request handling: the bytes as a sequence of length-delimited StreamRequest messages,
// taken as a session would take them: an `open` first, then frames checked, decoded and
// run on a map of an in-memory store (mapping or localising, as the open says), each
// committed. Whatever the engine accepts, the store must take.
#include <cstddef>
#include <cstdint>
#include <memory>

#include "core/engine.h"
#include "google/protobuf/io/coded_stream.h"
#include "google/protobuf/io/zero_copy_stream_impl_lite.h"
#include "google/protobuf/stubs/logging.h"
#include "google/protobuf/util/delimited_message_util.h"
#include "ratslam/v1/slam.pb.h"
#include "server/frames.h"
#include "storage/live_map.h"
#include "storage/sqlite_map_store.h"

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
  // One store for the whole run, in memory; each input maps a new map and deletes it.
  static const std::unique_ptr<ratslam::storage::MapStore> store =
      std::move(*ratslam::storage::OpenSqliteMapStore(":memory:", {}));
  google::protobuf::io::ArrayInputStream input(data, static_cast<int>(size));
  ratslam::v1::StreamRequest request;
  bool clean_eof = false;
  if (!google::protobuf::util::ParseDelimitedFromZeroCopyStream(&request, &input, &clean_eof)) return 0;
  if (!request.has_open()) return 0;
  const ratslam::storage::SessionMode mode = request.open().mode() == ratslam::v1::OpenSession::MODE_MAPPING
                                                 ? ratslam::storage::SessionMode::kMapping
                                                 : ratslam::storage::SessionMode::kLocalization;
  if (!store->CreateMap("fuzz", Options()).ok()) abort();
  {
    auto live = ratslam::storage::LiveMap::Open(*store, "fuzz", std::make_unique<ratslam::Map>(Options()), {});
    if (!live.ok()) abort();
    auto session = (*live)->OpenSession("fuzz", mode, false);
    if (!session.ok()) abort();
    ratslam::FrameResult result;
    cv::Mat decoded;
    for (int frames = 0; frames < 64; ++frames) {
      if (!google::protobuf::util::ParseDelimitedFromZeroCopyStream(&request, &input, &clean_eof)) break;
      if (!request.has_frame()) break;  // a second open ends the session, as the server does
      const ratslam::v1::Frame& frame = request.frame();
      if (!ratslam::server::CheckFrame(frame, 1 << 16).ok()) break;
      absl::StatusOr<ratslam::Frame> engine_frame = ratslam::server::ToEngineFrame(frame, 1 << 16, decoded);
      if (!engine_frame.ok()) break;
      if (!(*live)->Step(**session, *engine_frame, &result).ok()) break;
      // What the engine accepted, the store must take.
      if (!(*live)->Commit().ok()) abort();
      ratslam::server::ToPoseUpdate(frame.seq(), result);
    }
    if (!(*live)->End(*session, true).ok()) abort();
  }
  if (!store->DeleteMap("fuzz").ok()) abort();
  return 0;
}
