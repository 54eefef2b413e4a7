// The v1 API as older and newer clients speak it: requests built the old way (a map named
// by `name`, no page size) still work and still get the fields those clients read, and
// the newer fields (presence of ids that may be 0, paging, timestamps) say what they
// promise.
#include <string>
#include <vector>

#include "google/protobuf/util/time_util.h"
#include "tests/server/server_fixture.h"

namespace ratslam::server::testing {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

// The deprecated fields are what older clients set and read: this file uses them on
// purpose.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"

class ApiCompatTest : public ServerTest {
 protected:
  std::unique_ptr<v1::MapService::Stub> RawStub() {
    return v1::MapService::NewStub(grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials()));
  }
};

TEST_F(ApiCompatTest, RequestsBuiltTheOldWayStillWork) {
  StartServer();
  auto stub = RawStub();
  v1::MapInfo info;
  {
    grpc::ClientContext context;
    v1::CreateMapRequest create;
    create.set_name("old");
    *create.mutable_options() = LoopOptions();
    ASSERT_TRUE(stub->CreateMap(&context, create, &info).ok());
  }
  EXPECT_EQ(info.name(), "old");
  EXPECT_EQ(info.open_sessions(), 0u);
  {
    grpc::ClientContext context;
    v1::GetMapRequest get;
    get.set_name("old");
    ASSERT_TRUE(stub->GetMap(&context, get, &info).ok());
    EXPECT_EQ(info.name(), "old");
  }
  std::string exported;
  {
    grpc::ClientContext context;
    v1::ExportMapRequest request;
    request.set_name("old");
    auto reader = stub->ExportMap(&context, request);
    v1::MapChunk chunk;
    while (reader->Read(&chunk)) exported += chunk.data();
    ASSERT_TRUE(reader->Finish().ok());
  }
  {
    grpc::ClientContext context;
    auto writer = stub->ImportMap(&context, &info);
    v1::ImportMapRequest request;
    request.mutable_header()->set_name("copy");
    ASSERT_TRUE(writer->Write(request));
    request.set_chunk(exported);
    ASSERT_TRUE(writer->Write(request));
    writer->WritesDone();
    ASSERT_TRUE(writer->Finish().ok());
    EXPECT_EQ(info.name(), "copy");
  }
  {
    // No page size: every map, as before paging.
    grpc::ClientContext context;
    v1::ListMapsResponse list;
    ASSERT_TRUE(stub->ListMaps(&context, v1::ListMapsRequest(), &list).ok());
    ASSERT_EQ(list.maps_size(), 2);
    EXPECT_TRUE(list.next_page_token().empty());
  }
  {
    grpc::ClientContext context;
    v1::DeleteMapRequest request;
    request.set_name("copy");
    v1::DeleteMapResponse deleted;
    ASSERT_TRUE(stub->DeleteMap(&context, request, &deleted).ok());
  }
  EXPECT_THAT(client_->GetMap("copy"), StatusIs(absl::StatusCode::kNotFound));
  // Both spellings at once must agree.
  grpc::ClientContext context;
  v1::GetMapRequest both;
  both.set_map("old");
  both.set_name("other");
  const grpc::Status s = stub->GetMap(&context, both, &info);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("old spelling"));
}

TEST_F(ApiCompatTest, IdsThatMayBeZeroHavePresence) {
  StartServer();
  ASSERT_THAT(client_->CreateMap("loop", LoopOptions()), IsOk());
  auto mapper = client_->OpenSession(Open("loop", "mapper"));
  ASSERT_THAT(mapper, IsOk());
  const std::vector<v1::PoseUpdate> replies = StreamFrames(**mapper, 0, 100);
  ASSERT_EQ(replies.size(), 100u);
  // Frame 0 creates landmark 0 and experience 0: both present, both 0.
  EXPECT_EQ(replies[0].landmark().kind(), v1::LandmarkEvent::KIND_CREATED);
  EXPECT_TRUE(replies[0].landmark().has_id());
  EXPECT_EQ(replies[0].landmark().id(), 0u);
  EXPECT_TRUE(replies[0].has_experience_id());
  EXPECT_EQ(replies[0].experience_id(), 0u);
  EXPECT_TRUE(replies[0].has_experience());  // and the old flag, for older clients
  for (const v1::PoseUpdate& r : replies) {
    // KIND_NONE names the nearest landmark only when one lay between the thresholds.
    EXPECT_EQ(r.landmark().has_id(),
              r.landmark().kind() != v1::LandmarkEvent::KIND_NONE || r.landmark().distance() >= 0)
        << r.seq();
    EXPECT_EQ(r.has_experience(), r.has_experience_id()) << r.seq();
  }
  // On a map with no landmark: NOT_FOUND, and no landmark id at all.
  ASSERT_THAT(client_->CreateMap("empty", LoopOptions()), IsOk());
  absl::StatusOr<v1::LocalizeResponse> found = client_->Localize("empty", WireFrame(0, LoopFrames()[0]).image());
  ASSERT_THAT(found, IsOk());
  EXPECT_EQ(found->status(), v1::LocalizeResponse::STATUS_NOT_FOUND);
  EXPECT_FALSE(found->has_landmark_id());
  EXPECT_EQ(found->distance(), -1.0);
  // Frame 0 is landmark 0: present, and 0.
  found = client_->Localize("loop", WireFrame(0, LoopFrames()[0]).image());
  ASSERT_THAT(found, IsOk());
  ASSERT_NE(found->status(), v1::LocalizeResponse::STATUS_NOT_FOUND);
  EXPECT_TRUE(found->has_landmark_id());
  EXPECT_EQ(found->landmark_id(), 0u);
}

TEST_F(ApiCompatTest, ListMapsPagesByNameAndTimestampsMatchTheirText) {
  StartServer();
  for (const char* name : {"d", "b", "e", "a", "c"}) ASSERT_THAT(client_->CreateMap(name, LoopOptions()), IsOk());
  auto stub = RawStub();
  std::vector<std::string> names;
  std::string token;
  int pages = 0;
  do {
    grpc::ClientContext context;
    v1::ListMapsRequest request;
    request.set_page_size(2);
    request.set_page_token(token);
    v1::ListMapsResponse page;
    ASSERT_TRUE(stub->ListMaps(&context, request, &page).ok());
    ++pages;
    EXPECT_LE(page.maps_size(), 2);
    for (const v1::MapInfo& m : page.maps()) {
      names.push_back(m.name());
      EXPECT_EQ(google::protobuf::util::TimeUtil::ToString(m.create_time()).substr(0, 19),
                m.created_at().substr(0, 19));
      EXPECT_GT(m.create_time().seconds(), 1700000000);
      EXPECT_EQ(m.open_session_count(), m.open_sessions());
    }
    token = page.next_page_token();
  } while (!token.empty() && pages < 10);
  EXPECT_EQ(pages, 3);
  EXPECT_EQ(names, (std::vector<std::string>{"a", "b", "c", "d", "e"}));
  grpc::ClientContext context;
  v1::ListMapsRequest bad;
  bad.set_page_token("%%%");
  v1::ListMapsResponse page;
  const grpc::Status s = stub->ListMaps(&context, bad, &page);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("page_token"));
  absl::StatusOr<v1::MapStats> stats = client_->GetMapStats("a");
  ASSERT_THAT(stats, IsOk());
  EXPECT_GT(stats->update_time().seconds(), 1700000000);
}

#pragma GCC diagnostic pop

}  // namespace
}  // namespace ratslam::server::testing
