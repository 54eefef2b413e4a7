// What a client that means harm tries, each with one cheap request (docs/reliability.md,
// "Hostile clients"): every case here broke a promise once.
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "ratslam/v1/slam.grpc.pb.h"
#include "tests/server/server_fixture.h"

namespace ratslam::server {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;
using storage::testing::LoopOptions;
using storage::testing::RawSql;
using testing::ServerTest;

class HostileClientTest : public ServerTest {
 protected:
  // A real export of a short mapped loop, with `damage` (SQL) done to it behind the
  // server's back, as an attacker's file.
  std::string CraftedExport(const std::string& damage) {
    if (!client_->GetMap("loop").ok()) {
      EXPECT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
      auto session = client_->OpenSession(Open("loop", "robot"));
      EXPECT_TRUE(session.ok());
      EXPECT_EQ(StreamFrames(**session, 0, 150).size(), 150u);
    }
    absl::StatusOr<std::string> bytes = client_->ExportMap("loop");
    EXPECT_TRUE(bytes.ok()) << bytes.status();
    if (damage.empty()) return *bytes;
    const std::string file = Path(absl::StrCat("crafted-", crafted_++, ".db"));
    std::ofstream(file, std::ios::binary) << *bytes;
    RawSql(file, "PRAGMA foreign_keys = OFF; " + damage);
    return storage::testing::FileBytes(file);
  }

  int crafted_ = 0;
};

// Sessions as a view over an endless recursive query froze the whole server: the copy ran
// forever holding the database's write lock. Such a file is refused at once, and the
// server answers everything meanwhile.
TEST_F(HostileClientTest, ACraftedImportIsRefusedAndFreezesNothing) {
  StartServer();
  const std::string endless = CraftedExport(
      "DROP TABLE sessions; CREATE VIEW sessions (map_id, id, client_name, mode, started_at, ended_at, "
      "closed_cleanly, frames, resumed_from) AS WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) "
      "SELECT 1, x, 'robot', 1, '', NULL, 0, 0, NULL FROM c;");
  const auto start = std::chrono::steady_clock::now();
  absl::Status refused = client_->ImportMap(endless, "endless", false).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kInvalidArgument) << refused;
  EXPECT_THAT(refused.message(), HasSubstr("view"));
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(10));
  EXPECT_TRUE(client_->ListMaps().ok());
  auto session = client_->OpenSession(Open("loop", "robot", v1::OpenSession::MODE_MAPPING, true));
  ASSERT_TRUE(session.ok());
  EXPECT_EQ(StreamFrames(**session, 150, 170).size(), 20u);

  // Rows that SQLite takes but `ratslam-map check` refuses never become a map either.
  for (const auto& [damage, why] : std::vector<std::pair<std::string, std::string>>{
           {"UPDATE agent_states SET state = x'0a0bffff';", "agent state"},
           {"UPDATE templates SET width = 41 WHERE id = 0;", "templates are not"},
           {"CREATE TRIGGER t AFTER INSERT ON maps BEGIN SELECT 1; END;", "trigger"}}) {
    absl::Status s = client_->ImportMap(CraftedExport(damage), "crafted", false).status();
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << damage << ": " << s;
    EXPECT_THAT(s.message(), HasSubstr(why));
    EXPECT_EQ(client_->GetMap("crafted").status().code(), absl::StatusCode::kNotFound);
  }
  // A session that never ended is not reported open by the map it was imported into.
  ASSERT_TRUE(client_->ImportMap(CraftedExport("UPDATE sessions SET ended_at = NULL;"), "unended", false).ok());
  absl::StatusOr<v1::MapStats> stats = client_->GetMapStats("unended");
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->open_sessions(), 0u);
  // No error names the server's files.
  EXPECT_THAT(refused.message(), Not(HasSubstr(Path(""))));
}

// Uploads went to a predictable path in /tmp through a writer that follows links: a local
// user could make the server overwrite any file it may write. They go to the server's own
// folder now, under names nobody can guess, and leftovers of a killed run are removed.
TEST_F(HostileClientTest, UploadsNeverFollowALinkAndLeaveNothingBehind) {
  const std::string victim = Path("victim.txt");
  std::ofstream(victim) << "precious";
  std::vector<std::string> traps;
  for (int i = 0; i < 4; ++i) {
    traps.push_back((fs::temp_directory_path() / absl::StrCat("ratslam-server-", getpid(), "-import-", i, ".db")));
    fs::remove(traps.back());
    fs::create_symlink(victim, traps.back());
  }
  fs::create_directories(config_.db() + ".tmp");
  std::ofstream(config_.db() + ".tmp/import-left-by-a-killed-run") << "x";
  StartServer();
  struct stat st {};
  ASSERT_EQ(lstat((config_.db() + ".tmp").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0700u);
  EXPECT_FALSE(fs::exists(config_.db() + ".tmp/import-left-by-a-killed-run"));

  const std::string bytes = CraftedExport("");
  ASSERT_TRUE(client_->ImportMap(bytes, "copy", false).ok());
  EXPECT_EQ(storage::testing::FileBytes(victim), "precious");
  for (const std::string& trap : traps) fs::remove(trap);
  EXPECT_TRUE(fs::is_empty(config_.db() + ".tmp"));
}

// ImportMap ignored limits.max_maps; a cancelled upload was imported anyway; replacing a
// map in use answered INVALID_ARGUMENT.
TEST_F(HostileClientTest, ImportsKeepTheMapLimitHonourCancelsAndSayWhyTheyCannotReplace) {
  config_.mutable_limits()->set_max_maps(2);
  StartServer();
  const std::string bytes = CraftedExport("");
  ASSERT_TRUE(client_->ImportMap(bytes, "second", false).ok());
  absl::Status full = client_->ImportMap(bytes, "third", false).status();
  EXPECT_EQ(full.code(), absl::StatusCode::kResourceExhausted) << full;
  EXPECT_THAT(full.message(), HasSubstr("limit of 2 maps"));
  EXPECT_TRUE(client_->ImportMap(bytes, "second", true).ok());  // replacing adds none

  // In use by a session: FAILED_PRECONDITION, as docs/server.md says.
  auto session = client_->OpenSession(Open("second", "robot", v1::OpenSession::MODE_LOCALIZATION));
  ASSERT_TRUE(session.ok());
  absl::Status busy = client_->ImportMap(bytes, "second", true).status();
  EXPECT_EQ(busy.code(), absl::StatusCode::kFailedPrecondition) << busy;
  (*session)->CloseSend();
  v1::PoseUpdate ignored;
  while ((*session)->Receive(&ignored)) {
  }
  EXPECT_TRUE((*session)->Finish().ok());

  // The whole file sent, then cancelled instead of half-closed: nothing is imported.
  ASSERT_TRUE(client_->DeleteMap("second").ok());
  auto stub = v1::MapService::NewStub(grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials()));
  grpc::ClientContext context;
  v1::MapInfo response;
  auto writer = stub->ImportMap(&context, &response);
  v1::ImportMapRequest header;
  header.mutable_header()->set_name("cancelled");
  ASSERT_TRUE(writer->Write(header));
  v1::ImportMapRequest chunk;
  chunk.set_chunk(bytes);
  ASSERT_TRUE(writer->Write(chunk));
  context.TryCancel();
  EXPECT_EQ(writer->Finish().error_code(), grpc::StatusCode::CANCELLED);
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // an import would be done by now
  EXPECT_EQ(client_->GetMap("cancelled").status().code(), absl::StatusCode::kNotFound);
}

// Resume took the client name's latest session whatever its mode or access, and names
// are readable through ExportMap: a read-only client that localised under a mapping robot's
// name chose what the robot resumed from (and could move its later experiences 2 km away).
TEST_F(HostileClientTest, AReadOnlyClientCannotChooseWhatAWritingOneResumesFrom) {
  std::ofstream(Path("token")) << "read-write-token\n";
  std::ofstream(Path("ro-token")) << "read-only-token\n";
  config_.set_access_token_file(Path("token"));
  config_.set_read_only_token_file(Path("ro-token"));
  StartServer();
  client::ClientOptions rw;
  rw.access_token = "read-write-token";
  auto writer = Connect(rw);
  ASSERT_TRUE(writer->CreateMap("m", LoopOptions()).ok());
  uint64_t mapped_in = 0;
  {
    auto robot = writer->OpenSession(Open("m", "robot"));
    ASSERT_TRUE(robot.ok()) << robot.status();
    mapped_in = (*robot)->opened().session_id();
    EXPECT_EQ(StreamFrames(**robot, 0, 100).size(), 100u);
  }
  client::ClientOptions ro;
  ro.access_token = "read-only-token";
  auto reader = Connect(ro);
  {
    auto impostor = reader->OpenSession(Open("m", "robot", v1::OpenSession::MODE_LOCALIZATION));
    ASSERT_TRUE(impostor.ok()) << impostor.status();
    EXPECT_EQ(StreamFrames(**impostor, 100, 200).size(), 100u);
  }
  auto resumed = writer->OpenSession(Open("m", "robot", v1::OpenSession::MODE_MAPPING, /*resume=*/true));
  ASSERT_TRUE(resumed.ok()) << resumed.status();
  EXPECT_EQ((*resumed)->opened().resumed_from(), mapped_in);
  absl::Status finished;
  EXPECT_EQ(StreamFrames(**resumed, 100, 120, &finished).size(), 20u);
  EXPECT_TRUE(finished.ok()) << finished;
  // A writing localisation session does not resume from the impostor's either.
  auto viewer = writer->OpenSession(Open("m", "robot", v1::OpenSession::MODE_LOCALIZATION, /*resume=*/true));
  ASSERT_TRUE(viewer.ok()) << viewer.status();
  EXPECT_EQ((*viewer)->opened().resumed_from(), 0u);
}

// Options that validate but cost without bound (pose cells of 256^3, 100000 relaxation
// loops a frame, 64 scan threads a map) are capped by the server's limits.
TEST_F(HostileClientTest, MapsThatWouldCostWithoutBoundAreRefused) {
  config_.mutable_limits()->set_max_map_threads(32);
  StartServer();
  RatSlamOptions huge;
  huge.mutable_pose_cells()->set_pc_dim_xy(256);
  huge.mutable_pose_cells()->set_pc_dim_th(256);
  RatSlamOptions loops;
  loops.mutable_experience_map()->set_exp_loops(100000);
  RatSlamOptions threads;
  threads.mutable_local_view()->set_vt_scan_threads(64);
  for (const auto& [options, key] : std::vector<std::pair<RatSlamOptions, std::string>>{
           {huge, "limits.max_pose_cells"}, {loops, "limits.max_exp_loops"}, {threads, "limits.max_map_threads"}}) {
    absl::Status s = client_->CreateMap("costly", options).status();
    EXPECT_EQ(s.code(), absl::StatusCode::kResourceExhausted) << key << ": " << s;
    EXPECT_THAT(s.message(), HasSubstr(key));
  }
  // Nor does such a map get in by import.
  const std::string costly = CraftedExport("");
  auto store = std::move(*storage::OpenSqliteMapStore(Path("costly.db"), {}));
  RatSlamOptions options = LoopOptions();
  options.mutable_experience_map()->set_exp_loops(100000);
  ASSERT_TRUE(store->CreateMap("costly", options).ok());
  store.reset();
  absl::Status s = client_->ImportMap(storage::testing::FileBytes(Path("costly.db")), "", false).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kResourceExhausted) << s;
  EXPECT_THAT(s.message(), HasSubstr("limits.max_exp_loops"));
}

}  // namespace
}  // namespace ratslam::server
