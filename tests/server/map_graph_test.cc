// GetMapGraph and GetLandmark against a real server: what they answer is what the store
// holds, page after page, and bad pages and ids get the right code.
#include <cmath>
#include <set>
#include <string>
#include <vector>

#include <opencv2/core/mat.hpp>
#include <opencv2/imgcodecs.hpp>

#include "tests/server/server_fixture.h"

namespace ratslam::server::testing {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

// The map as the store holds it (poses as of its last checkpoint).
std::unique_ptr<Map> StoredMap(const std::string& db, const std::string& name) {
  auto store = std::move(*storage::OpenSqliteMapStore(db, ReadOnlyStore()));
  absl::StatusOr<std::unique_ptr<Map>> map = store->LoadMap(name);
  EXPECT_THAT(map, IsOk());
  return map.ok() ? std::move(*map) : nullptr;
}

// Every page of one paging, checked page by page: no page over `page_size` elements,
// every page with the first page's totals, and the sections in order.
v1::MapGraph PageThrough(client::MapClient& client, const std::string& map, uint32_t page_size, int* pages) {
  absl::StatusOr<v1::MapGraph> first = client.GetMapGraphPage(map, "", page_size);
  EXPECT_THAT(first, IsOk());
  if (!first.ok()) return {};
  v1::MapGraph joined = *first;
  *pages = 1;
  std::string token = first->next_page_token();
  while (!token.empty()) {
    absl::StatusOr<v1::MapGraph> page = client.GetMapGraphPage(map, token, page_size);
    EXPECT_THAT(page, IsOk());
    if (!page.ok()) return {};
    ++*pages;
    EXPECT_LE(page->experiences_size() + page->links_size() + page->landmarks_size(), static_cast<int>(page_size));
    EXPECT_EQ(page->total_experiences(), first->total_experiences());
    EXPECT_EQ(page->total_links(), first->total_links());
    EXPECT_EQ(page->total_landmarks(), first->total_landmarks());
    // Links start only once the experiences are done, landmarks once the links are.
    if (page->links_size() > 0) {
      EXPECT_EQ(joined.experiences_size() + page->experiences_size(), static_cast<int>(first->total_experiences()));
    }
    if (page->landmarks_size() > 0) {
      EXPECT_EQ(joined.links_size() + page->links_size(), static_cast<int>(first->total_links()));
    }
    token = page->next_page_token();
    joined.MergeFrom(*page);
  }
  joined.clear_next_page_token();
  return joined;
}

void ExpectGraphIs(const v1::MapGraph& graph, const Map& map) {
  ASSERT_EQ(graph.experiences_size(), static_cast<int>(map.graph().size()));
  ASSERT_EQ(graph.links_size(), static_cast<int>(map.graph().links().size()));
  ASSERT_EQ(graph.landmarks_size(), static_cast<int>(map.templates().size()));
  for (int i = 0; i < graph.experiences_size(); ++i) {
    const v1::GraphExperience& got = graph.experiences(i);
    const Experience& want = map.graph().experience(i);
    ASSERT_EQ(got.id(), static_cast<uint64_t>(i));
    ASSERT_TRUE(SameBits(got.pose().x(), want.x) && SameBits(got.pose().y(), want.y) &&
                SameBits(got.pose().theta(), want.th))
        << "experience " << i;
    ASSERT_EQ(got.landmark_id(), want.template_id) << i;
  }
  for (int i = 0; i < graph.links_size(); ++i) {
    const v1::GraphLink& got = graph.links(i);
    const Link& want = map.graph().links()[i];
    ASSERT_EQ(got.id(), static_cast<uint64_t>(i));
    ASSERT_EQ(got.from(), want.from) << i;
    ASSERT_EQ(got.to(), want.to) << i;
    // In from's frame: the direction of travel is `heading` off from's heading.
    EXPECT_NEAR(got.dx(), want.d * std::cos(want.heading), 1e-12) << i;
    EXPECT_NEAR(got.dy(), want.d * std::sin(want.heading), 1e-12) << i;
    EXPECT_NEAR(got.dtheta(), want.facing, 1e-12) << i;
    EXPECT_EQ(got.loop_closure(), want.kind == LinkKind::kLoopClosure) << i;
  }
  for (int i = 0; i < graph.landmarks_size(); ++i) {
    EXPECT_EQ(graph.landmarks(i).id(), static_cast<uint64_t>(i));
    EXPECT_EQ(graph.landmarks(i).experiences(), map.template_experiences(i).size()) << i;
  }
}

TEST_F(ServerTest, TheGraphIsTheStoredMapOnEveryPageSize) {
  StartServer();
  ASSERT_THAT(client_->CreateMap("loop", LoopOptions()), IsOk());
  ASSERT_THAT(MapLoop(0, 400), IsOk());
  absl::StatusOr<v1::MapStats> stats = client_->GetMapStats("loop");
  ASSERT_THAT(stats, IsOk());
  ASSERT_GT(stats->links(), stats->experiences() - 1) << "the loop should have closed";
  const std::unique_ptr<Map> stored = StoredMap(Path("maps.db"), "loop");
  ASSERT_NE(stored, nullptr);
  for (uint32_t page_size : {1u, 7u, 0u}) {
    SCOPED_TRACE(page_size);
    int pages = 0;
    const v1::MapGraph graph = PageThrough(*client_, "loop", page_size, &pages);
    EXPECT_EQ(graph.total_experiences(), stats->experiences());
    EXPECT_EQ(graph.total_links(), stats->links());
    EXPECT_EQ(graph.total_landmarks(), stats->landmarks());
    ExpectGraphIs(graph, *stored);
    const uint64_t elements = stats->experiences() + stats->links() + stats->landmarks();
    EXPECT_EQ(pages, page_size == 0 ? 1 : static_cast<int>((elements + page_size - 1) / page_size));
  }
  // The client's joined form is the same graph.
  absl::StatusOr<v1::MapGraph> joined = client_->GetMapGraph("loop", 50);
  ASSERT_THAT(joined, IsOk());
  EXPECT_TRUE(joined->next_page_token().empty());
  ExpectGraphIs(*joined, *stored);
}

TEST_F(ServerTest, APagingKeepsTheMapItBeganOnWhileTheMapGrows) {
  StartServer();
  ASSERT_THAT(client_->CreateMap("loop", LoopOptions()), IsOk());
  ASSERT_THAT(MapLoop(0, 200), IsOk());
  const std::unique_ptr<Map> before = StoredMap(Path("maps.db"), "loop");
  absl::StatusOr<v1::MapGraph> first = client_->GetMapGraphPage("loop", "", 10);
  ASSERT_THAT(first, IsOk());
  ASSERT_FALSE(first->next_page_token().empty());
  ASSERT_THAT(MapLoop(200, 500), IsOk());  // more experiences, links and landmarks
  absl::StatusOr<v1::MapGraph> second = client_->GetMapGraphPage("loop", first->next_page_token(), 100000);
  ASSERT_THAT(second, IsOk());
  EXPECT_TRUE(second->next_page_token().empty());
  EXPECT_EQ(second->total_experiences(), before->graph().size());
  EXPECT_EQ(second->total_landmarks(), before->templates().size());
  EXPECT_GT(second->map_version(), first->map_version());
  v1::MapGraph joined = *first;
  joined.MergeFrom(*second);
  ASSERT_EQ(joined.experiences_size(), static_cast<int>(before->graph().size()));
  ASSERT_EQ(joined.links_size(), static_cast<int>(before->graph().links().size()));
  ASSERT_EQ(joined.landmarks_size(), static_cast<int>(before->templates().size()));
  // A new paging sees the grown map.
  absl::StatusOr<v1::MapGraph> now = client_->GetMapGraphPage("loop");
  ASSERT_THAT(now, IsOk());
  EXPECT_GT(now->total_experiences(), before->graph().size());
}

TEST_F(ServerTest, ALandmarkIsItsTemplateScaledUp) {
  StartServer();
  ASSERT_THAT(client_->CreateMap("loop", LoopOptions()), IsOk());
  ASSERT_THAT(MapLoop(0, 300), IsOk());
  const std::unique_ptr<Map> stored = StoredMap(Path("maps.db"), "loop");
  ASSERT_NE(stored, nullptr);
  const int width = LoopOptions().local_view().template_x_size();
  const int height = LoopOptions().local_view().template_y_size();
  const uint32_t last = stored->templates().size() - 1;
  for (const auto& [id, scale] : {std::pair<uint32_t, uint32_t>{0, 0}, {last, 3}}) {
    SCOPED_TRACE(id);
    absl::StatusOr<v1::Landmark> landmark = client_->GetLandmark("loop", id, scale);
    ASSERT_THAT(landmark, IsOk());
    EXPECT_EQ(landmark->width(), static_cast<uint32_t>(width));
    EXPECT_EQ(landmark->height(), static_cast<uint32_t>(height));
    const uint32_t s = landmark->scale();
    if (scale == 0) {
      EXPECT_GE(static_cast<int>(s) * width, 240);
      EXPECT_LT(static_cast<int>(s - 1) * width, 240);
    } else {
      EXPECT_EQ(s, scale);
    }
    const std::string& png = landmark->png();
    const cv::Mat image = cv::imdecode(cv::Mat(1, static_cast<int>(png.size()), CV_8UC1, const_cast<char*>(png.data())),
                                       cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(image.empty()) << "not a PNG";
    ASSERT_EQ(image.type(), CV_8UC1);
    ASSERT_EQ(image.cols, width * static_cast<int>(s));
    ASSERT_EQ(image.rows, height * static_cast<int>(s));
    const std::span<const uint8_t> cells = stored->templates().cells(id);
    for (int y = 0; y < image.rows; ++y) {
      for (int x = 0; x < image.cols; ++x) {
        ASSERT_EQ(image.at<uint8_t>(y, x), cells[(y / s) * width + x / s]) << x << ", " << y;
      }
    }
    const std::span<const uint32_t> experiences = stored->template_experiences(id);
    EXPECT_EQ(landmark->landmark().experiences(), experiences.size());
    ASSERT_EQ(landmark->experience_poses_size(), static_cast<int>(experiences.size()));
    for (size_t i = 0; i < experiences.size(); ++i) {
      EXPECT_EQ(landmark->experience_poses(i).experience_id(), experiences[i]);
      EXPECT_EQ(landmark->experience_poses(i).pose().x(), stored->graph().experience(experiences[i]).x);
    }
    double sum = 0;
    for (uint8_t c : cells) sum += c;
    EXPECT_NEAR(landmark->landmark().mean_intensity(), sum / (255.0 * cells.size()), 1e-12);
  }
}

// The picture is made on the map's worker: one too large to make quickly is refused.
TEST_F(ServerTest, ALandmarkPictureIsBounded) {
  StartServer();
  RatSlamOptions options = LoopOptions();
  options.mutable_local_view()->set_template_x_size(120);
  options.mutable_local_view()->set_template_y_size(60);
  ASSERT_THAT(client_->CreateMap("wide", options), IsOk());
  {
    auto mapper = client_->OpenSession(Open("wide", "mapper"));
    ASSERT_THAT(mapper, IsOk());
    ASSERT_EQ(StreamFrames(**mapper, 0, 5).size(), 5u);
  }
  EXPECT_THAT(client_->GetLandmark("wide", 0, 32), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("pixels")));
  absl::StatusOr<v1::Landmark> small = client_->GetLandmark("wide", 0, 8);
  ASSERT_THAT(small, IsOk());
  EXPECT_EQ(small->scale(), 8u);
}

TEST_F(ServerTest, BadGraphAndLandmarkRequestsGetTheRightCode) {
  StartServer();
  ASSERT_THAT(client_->CreateMap("loop", LoopOptions()), IsOk());
  ASSERT_THAT(MapLoop(0, 100), IsOk());
  ASSERT_THAT(client_->CreateMap("other", LoopOptions()), IsOk());
  EXPECT_THAT(client_->GetMapGraphPage("nope"), StatusIs(absl::StatusCode::kNotFound, HasSubstr("nope")));
  EXPECT_THAT(client_->GetLandmark("nope", 0), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(client_->GetLandmark("loop", 100000), StatusIs(absl::StatusCode::kNotFound, HasSubstr("no landmark")));
  EXPECT_THAT(client_->GetLandmark("other", 0), StatusIs(absl::StatusCode::kNotFound));  // an empty map
  EXPECT_THAT(client_->GetLandmark("loop", 0, 33), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("scale")));
  for (const std::string token : {"garbage!", "AAAA", "not/base64=="}) {
    EXPECT_THAT(client_->GetMapGraphPage("loop", token),
                StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("page_token")))
        << token;
  }
  absl::StatusOr<v1::MapGraph> page = client_->GetMapGraphPage("loop", "", 5);
  ASSERT_THAT(page, IsOk());
  const std::string token = page->next_page_token();
  // Another map's token.
  EXPECT_THAT(client_->GetMapGraphPage("other", token), StatusIs(absl::StatusCode::kInvalidArgument));
  // A token from before the map was replaced by an import of itself: another map, though
  // the same size.
  absl::StatusOr<std::string> exported = client_->ExportMap("loop");
  ASSERT_THAT(exported, IsOk());
  ASSERT_THAT(client_->ImportMap(*exported, "loop", /*replace=*/true), IsOk());
  EXPECT_THAT(client_->GetMapGraphPage("loop", token),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("start again from the first page")));
  // And one from before it was deleted and made again, the same size again.
  const std::string imported_token = client_->GetMapGraphPage("loop", "", 5)->next_page_token();
  EXPECT_THAT(client_->GetMapGraphPage("loop", imported_token), IsOk());
  ASSERT_THAT(client_->DeleteMap("loop"), IsOk());
  ASSERT_THAT(client_->CreateMap("loop", LoopOptions()), IsOk());
  ASSERT_THAT(MapLoop(0, 100), IsOk());
  EXPECT_THAT(client_->GetMapGraphPage("loop", imported_token),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("start again from the first page")));
  // An empty map is one page with nothing in it.
  absl::StatusOr<v1::MapGraph> empty = client_->GetMapGraphPage("other");
  ASSERT_THAT(empty, IsOk());
  EXPECT_EQ(empty->total_experiences() + empty->total_links() + empty->total_landmarks(), 0u);
  EXPECT_TRUE(empty->next_page_token().empty());
}

TEST_F(ServerTest, TheGraphNeedsATokenAndAReadOnlyOneMayReadIt) {
  auto [writer, reader] = StartServerWithTwoTokens();
  ASSERT_THAT(writer->CreateMap("m", LoopOptions()), IsOk());
  {
    auto mapper = writer->OpenSession(Open("m", "mapper"));
    ASSERT_THAT(mapper, IsOk());
    EXPECT_EQ(StreamFrames(**mapper, 0, 60).size(), 60u);
  }
  EXPECT_THAT(client_->GetMapGraphPage("m"), StatusIs(absl::StatusCode::kUnauthenticated));
  EXPECT_THAT(client_->GetLandmark("m", 0), StatusIs(absl::StatusCode::kUnauthenticated));
  client::ClientOptions wrong;
  wrong.access_token = "read-only-tokeN";
  EXPECT_THAT(Connect(wrong)->GetMapGraphPage("m"), StatusIs(absl::StatusCode::kUnauthenticated));
  EXPECT_THAT(reader->GetMapGraph("m"), IsOk());
  EXPECT_THAT(reader->GetLandmark("m", 0), IsOk());
}

}  // namespace
}  // namespace ratslam::server::testing
