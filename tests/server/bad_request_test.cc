// Every INVALID_ARGUMENT on the wire names the request field at fault: a google.rpc.Status
// in the `grpc-status-details-bin` trailer, with the call's code and message and one
// google.rpc.BadRequest. Read with raw stubs, as any gRPC client in any language reads it,
// and through MapClient, which hands the detail on.
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "absl/strings/escaping.h"
#include "common/field_error.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "tests/server/server_fixture.h"

namespace ratslam::server::testing {
namespace {

using ::testing::ElementsAre;

// The field `status`'s BadRequest names, after checking the detail is well formed; "" if
// there is none.
std::string NamedField(const grpc::Status& status) {
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << status.error_message();
  google::rpc::Status rich;
  if (!rich.ParseFromString(status.error_details())) return "(details do not parse)";
  EXPECT_EQ(rich.code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_EQ(rich.message(), status.error_message());
  if (rich.details_size() != 1) return "";
  google::rpc::BadRequest bad;
  EXPECT_EQ(rich.details(0).type_url(), kBadRequestTypeUrl);
  if (!rich.details(0).UnpackTo(&bad) || bad.field_violations_size() != 1) return "(not one violation)";
  EXPECT_FALSE(bad.field_violations(0).description().empty());
  return bad.field_violations(0).field();
}

class BadRequestTest : public ServerTest {
 protected:
  void SetUp() override {
    ServerTest::SetUp();
    StartServer();
    ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
    auto channel = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
    maps_ = v1::MapService::NewStub(channel);
    slam_ = v1::SlamService::NewStub(channel);
  }

  // A stream carrying `requests` (and then half-closed); how it ended.
  grpc::Status Stream(const std::vector<v1::StreamRequest>& requests) {
    grpc::ClientContext context;
    auto stream = slam_->Stream(&context);
    for (const v1::StreamRequest& request : requests) {
      if (!stream->Write(request)) break;
    }
    stream->WritesDone();
    v1::StreamResponse response;
    while (stream->Read(&response)) {
    }
    return stream->Finish();
  }

  static v1::StreamRequest OpenRequest(const std::string& map,
                                       v1::OpenSession::Mode mode = v1::OpenSession::MODE_MAPPING) {
    v1::StreamRequest request;
    *request.mutable_open() = Open(map, "robot", mode);
    return request;
  }
  static v1::StreamRequest FrameRequest(uint64_t seq) {
    v1::StreamRequest request;
    *request.mutable_frame() = WireFrame(seq, LoopFrames()[seq]);
    return request;
  }

  // A PNG whose header reads (so it passes the checks before queuing) but whose pixels
  // are cut off: only decoding, on the map's worker, finds it.
  static std::string TruncatedPng() {
    std::vector<uint8_t> png;
    cv::imencode(".png", cv::Mat(60, 160, CV_8UC1, cv::Scalar(7)), png);
    return std::string(png.begin(), png.begin() + 40);
  }

  std::unique_ptr<v1::MapService::Stub> maps_;
  std::unique_ptr<v1::SlamService::Stub> slam_;
};

TEST_F(BadRequestTest, MapCallsNameTheField) {
  {
    grpc::ClientContext context;
    v1::CreateMapRequest request;
    request.set_map("bad");
    request.mutable_options()->mutable_local_view()->set_vt_match_threshold(1.5);
    v1::MapInfo info;
    EXPECT_EQ(NamedField(maps_->CreateMap(&context, request, &info)), "options.local_view.vt_match_threshold");
  }
  {
    grpc::ClientContext context;
    v1::CreateMapRequest request;
    request.set_map("bad");
    request.mutable_options()->mutable_pose_cells()->set_pc_w_e_dim(4);
    v1::MapInfo info;
    EXPECT_EQ(NamedField(maps_->CreateMap(&context, request, &info)), "options.pose_cells.pc_w_e_dim");
  }
  {
    grpc::ClientContext context;
    v1::CreateMapRequest request;
    request.set_map("-dash");
    v1::MapInfo info;
    EXPECT_EQ(NamedField(maps_->CreateMap(&context, request, &info)), "map");
  }
  {
    grpc::ClientContext context;
    v1::GetMapRequest request;
    request.set_map("m");
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
    request.set_name("other");
#pragma GCC diagnostic pop
    v1::MapInfo info;
    EXPECT_EQ(NamedField(maps_->GetMap(&context, request, &info)), "name");
  }
  {
    grpc::ClientContext context;
    v1::ListMapsRequest request;
    request.set_page_token("!!");
    v1::ListMapsResponse response;
    EXPECT_EQ(NamedField(maps_->ListMaps(&context, request, &response)), "page_token");
  }
  {
    grpc::ClientContext context;
    v1::GetMapGraphRequest request;
    request.set_map("m");
    request.set_page_token(absl::WebSafeBase64Escape("not a token"));
    v1::MapGraph graph;
    EXPECT_EQ(NamedField(maps_->GetMapGraph(&context, request, &graph)), "page_token");
  }
  {
    grpc::ClientContext context;
    v1::GetLandmarkRequest request;
    request.set_map("m");
    request.set_scale(1000);
    v1::Landmark landmark;
    EXPECT_EQ(NamedField(maps_->GetLandmark(&context, request, &landmark)), "scale");
  }
}

TEST_F(BadRequestTest, LocalizeNamesTheField) {
  {
    grpc::ClientContext context;
    v1::LocalizeRequest request;
    request.set_map("m");
    *request.mutable_image() = WireFrame(0, LoopFrames()[0]).image();
    request.set_rival_ratio(2);
    v1::LocalizeResponse response;
    EXPECT_EQ(NamedField(maps_->Localize(&context, request, &response)), "rival_ratio");
  }
  {
    grpc::ClientContext context;
    v1::LocalizeRequest request;
    request.set_map("m");
    *request.mutable_image() = WireFrame(0, LoopFrames()[0]).image();
    request.mutable_image()->mutable_data()->pop_back();
    v1::LocalizeResponse response;
    EXPECT_EQ(NamedField(maps_->Localize(&context, request, &response)), "image.data");
  }
  {
    // Found only when the map's worker decodes it.
    grpc::ClientContext context;
    v1::LocalizeRequest request;
    request.set_map("m");
    request.mutable_image()->set_encoding(v1::Image::ENCODING_PNG_OR_JPEG);
    request.mutable_image()->set_data(TruncatedPng());
    v1::LocalizeResponse response;
    EXPECT_EQ(NamedField(maps_->Localize(&context, request, &response)), "image.data");
  }
  {
    grpc::ClientContext context;
    v1::LocalizeRequest request;
    request.set_map("m");
    request.mutable_image()->set_data("pixels");
    v1::LocalizeResponse response;
    EXPECT_EQ(NamedField(maps_->Localize(&context, request, &response)), "image.encoding");
  }
}

TEST_F(BadRequestTest, StreamsNameTheField) {
  EXPECT_EQ(NamedField(Stream({FrameRequest(0)})), "open");
  EXPECT_EQ(NamedField(Stream({OpenRequest("m", v1::OpenSession::MODE_UNSPECIFIED)})), "open.mode");
  EXPECT_EQ(NamedField(Stream({OpenRequest("no/slash")})), "open.map");
  {
    v1::StreamRequest open = OpenRequest("m");
    open.mutable_open()->set_client_name(std::string(300, 'c'));
    EXPECT_EQ(NamedField(Stream({open})), "open.client_name");
  }
  EXPECT_EQ(NamedField(Stream({OpenRequest("m"), OpenRequest("m")})), "open");
  EXPECT_EQ(NamedField(Stream({OpenRequest("m"), FrameRequest(3), FrameRequest(2)})), "frame.seq");
  {
    v1::StreamRequest frame = FrameRequest(1);
    frame.mutable_frame()->set_timestamp(std::numeric_limits<double>::quiet_NaN());
    EXPECT_EQ(NamedField(Stream({OpenRequest("m"), frame})), "frame.timestamp");
  }
  {
    v1::StreamRequest frame = FrameRequest(1);
    frame.mutable_frame()->mutable_odometry()->set_v_rot(INFINITY);
    EXPECT_EQ(NamedField(Stream({OpenRequest("m"), frame})), "frame.odometry.v_rot");
  }
  {
    v1::StreamRequest frame = FrameRequest(1);
    frame.mutable_frame()->mutable_image()->set_width(7);
    EXPECT_EQ(NamedField(Stream({OpenRequest("m"), frame})), "frame.image.data");
  }
  {
    // Found only when the map's worker decodes it.
    v1::StreamRequest frame = FrameRequest(1);
    frame.mutable_frame()->mutable_image()->Clear();
    frame.mutable_frame()->mutable_image()->set_encoding(v1::Image::ENCODING_PNG_OR_JPEG);
    frame.mutable_frame()->mutable_image()->set_data(TruncatedPng());
    EXPECT_EQ(NamedField(Stream({OpenRequest("m"), frame})), "frame.image.data");
  }
}

TEST_F(BadRequestTest, WhatTheEngineRefusesNamesTheField) {
  // Checked on the wire, refused by the engine on the map's worker.
  v1::StreamRequest later = FrameRequest(1), earlier = FrameRequest(2);
  later.mutable_frame()->set_timestamp(5);
  earlier.mutable_frame()->set_timestamp(4);
  EXPECT_EQ(NamedField(Stream({OpenRequest("m"), later, earlier})), "frame.timestamp");
  v1::StreamRequest tiny = FrameRequest(1);
  v1::Image* image = tiny.mutable_frame()->mutable_image();
  image->set_width(2);
  image->set_height(2);
  image->set_data(std::string(4, '\x40'));
  EXPECT_EQ(NamedField(Stream({OpenRequest("m"), tiny})), "frame.image");
  grpc::ClientContext context;
  v1::LocalizeRequest request;
  request.set_map("m");
  *request.mutable_image() = *image;
  v1::LocalizeResponse response;
  EXPECT_EQ(NamedField(maps_->Localize(&context, request, &response)), "image");
}

TEST_F(BadRequestTest, ImportsNameTheField) {
  auto import = [this](const std::vector<v1::ImportMapRequest>& requests) {
    grpc::ClientContext context;
    v1::MapInfo info;
    auto writer = maps_->ImportMap(&context, &info);
    for (const v1::ImportMapRequest& request : requests) {
      if (!writer->Write(request)) break;
    }
    writer->WritesDone();
    return writer->Finish();
  };
  v1::ImportMapRequest header, chunk;
  header.mutable_header()->set_map("copy");
  chunk.set_chunk("not a database, not at all");
  EXPECT_EQ(NamedField(import({})), "header");
  EXPECT_EQ(NamedField(import({chunk})), "header");
  EXPECT_EQ(NamedField(import({header, header})), "chunk");
  EXPECT_EQ(NamedField(import({header, chunk})), "chunk");
  v1::ImportMapRequest bad_name = header;
  bad_name.mutable_header()->set_map(".hidden");
  EXPECT_EQ(NamedField(import({bad_name, chunk})), "header.map");
  v1::ImportMapRequest bad_digest = header;
  bad_digest.mutable_header()->set_sha256("short");
  EXPECT_EQ(NamedField(import({bad_digest, chunk})), "header.sha256");
}

TEST_F(BadRequestTest, TheClientHandsTheDetailOn) {
  RatSlamOptions options = LoopOptions();
  options.mutable_local_view()->set_vt_create_threshold(0.1);
  options.mutable_local_view()->set_vt_recognize_threshold(0.2);  // s_m over s_c
  absl::StatusOr<v1::MapInfo> created = client_->CreateMap("two", options);
  EXPECT_EQ(created.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(ViolatedFields(created.status()), ElementsAre("options.local_view.vt_recognize_threshold"));
  // For a person: code and message, not the detail's bytes.
  EXPECT_EQ(client::StatusText(created.status()), absl::StrCat("INVALID_ARGUMENT: ", created.status().message()));
}

// A name no map can have was NOT_FOUND on the calls that read a map, where CreateMap and
// the error table say INVALID_ARGUMENT: now every call says so, naming the field.
TEST_F(BadRequestTest, ANameNoMapCanHaveIsInvalidOnEveryCall) {
  for (const std::string& bad : {std::string("../x"), std::string("a b"), std::string(300, 'm'), std::string()}) {
    SCOPED_TRACE(absl::CHexEscape(bad));
    {
      grpc::ClientContext context;
      v1::GetMapStatsRequest request;
      request.set_map(bad);
      v1::MapStats stats;
      EXPECT_EQ(NamedField(maps_->GetMapStats(&context, request, &stats)), "map");
    }
    {
      grpc::ClientContext context;
      v1::GetMapGraphRequest request;
      request.set_map(bad);
      v1::MapGraph graph;
      EXPECT_EQ(NamedField(maps_->GetMapGraph(&context, request, &graph)), "map");
    }
    {
      grpc::ClientContext context;
      v1::GetLandmarkRequest request;
      request.set_map(bad);
      v1::Landmark landmark;
      EXPECT_EQ(NamedField(maps_->GetLandmark(&context, request, &landmark)), "map");
    }
    {
      grpc::ClientContext context;
      v1::WatchMapRequest request;
      request.set_map(bad);
      auto reader = maps_->WatchMap(&context, request);
      v1::MapEvent event;
      EXPECT_FALSE(reader->Read(&event));
      EXPECT_EQ(NamedField(reader->Finish()), "map");
    }
    {
      grpc::ClientContext context;
      v1::GetMapRequest request;
      request.set_map(bad);
      v1::MapInfo info;
      EXPECT_EQ(NamedField(maps_->GetMap(&context, request, &info)), "map");
    }
    {
      grpc::ClientContext context;
      v1::DeleteMapRequest request;
      request.set_map(bad);
      v1::DeleteMapResponse deleted;
      EXPECT_EQ(NamedField(maps_->DeleteMap(&context, request, &deleted)), "map");
    }
    {
      grpc::ClientContext context;
      v1::LocalizeRequest request;
      request.set_map(bad);
      *request.mutable_image() = WireFrame(0, LoopFrames()[0]).image();
      v1::LocalizeResponse response;
      EXPECT_EQ(NamedField(maps_->Localize(&context, request, &response)), "map");
    }
    {
      grpc::ClientContext context;
      v1::ExportMapRequest request;
      request.set_map(bad);
      auto reader = maps_->ExportMap(&context, request);
      v1::MapChunk chunk;
      while (reader->Read(&chunk)) {
      }
      EXPECT_EQ(NamedField(reader->Finish()), "map");
    }
  }
}

TEST_F(BadRequestTest, OtherCodesCarryNoDetail) {
  grpc::ClientContext context;
  v1::GetMapStatsRequest request;
  request.set_map("absent");
  v1::MapStats stats;
  const grpc::Status status = maps_->GetMapStats(&context, request, &stats);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_TRUE(status.error_details().empty());
}

}  // namespace
}  // namespace ratslam::server::testing
