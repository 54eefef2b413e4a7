// What a client that means harm tries, each with one cheap request (docs/reliability.md,
// "Hostile clients"): every case here broke a promise once.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <optional>
#include <random>
#include <sstream>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "common/frame_memory.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "ratslam/v1/slam.grpc.pb.h"
#include "spdlog/sinks/ostream_sink.h"
#include "spdlog/spdlog.h"
#include "tests/server/server_fixture.h"
#include "tests/server/server_process.h"
#include "tests/test_util.h"

namespace ratslam::server {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;

namespace fs = std::filesystem;
using storage::testing::LoopOptions;
using storage::testing::RawSql;
using ::testing::HasSubstr;
using ::testing::Not;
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
    EXPECT_THAT(bytes, IsOk());
    if (damage.empty()) return *bytes;
    const std::string file = Path(absl::StrCat("crafted-", crafted_++, ".db"));
    std::ofstream(file, std::ios::binary) << *bytes;
    RawSql(file, "PRAGMA foreign_keys = OFF; " + damage);
    return storage::testing::FileBytes(file);
  }

  // An ImportMap call of our own, its header sent: the test decides what follows.
  struct RawImport {
    grpc::ClientContext context;
    v1::MapInfo response;
    std::unique_ptr<grpc::ClientWriter<v1::ImportMapRequest>> writer;
  };
  std::unique_ptr<RawImport> StartImport(v1::MapService::Stub& stub, const std::string& name) {
    auto call = std::make_unique<RawImport>();
    call->writer = stub.ImportMap(&call->context, &call->response);
    v1::ImportMapRequest header;
    header.mutable_header()->set_map(name);
    EXPECT_TRUE(call->writer->Write(header));
    return call;
  }
  std::unique_ptr<v1::MapService::Stub> MapStub(const std::string& address) {
    return v1::MapService::NewStub(grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));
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
  EXPECT_THAT(refused, StatusIs(absl::StatusCode::kInvalidArgument)) << refused;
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
    EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument)) << damage << ": " << s;
    EXPECT_THAT(s.message(), HasSubstr(why));
    EXPECT_THAT(client_->GetMap("crafted"), StatusIs(absl::StatusCode::kNotFound));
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
  EXPECT_THAT(full, StatusIs(absl::StatusCode::kResourceExhausted)) << full;
  EXPECT_THAT(full.message(), HasSubstr("limit of 2 maps"));
  EXPECT_TRUE(client_->ImportMap(bytes, "second", true).ok());  // replacing adds none

  // In use by a session: FAILED_PRECONDITION, as docs/server.md says.
  auto session = client_->OpenSession(Open("second", "robot", v1::OpenSession::MODE_LOCALIZATION));
  ASSERT_TRUE(session.ok());
  absl::Status busy = client_->ImportMap(bytes, "second", true).status();
  EXPECT_THAT(busy, StatusIs(absl::StatusCode::kFailedPrecondition)) << busy;
  (*session)->CloseSend();
  v1::PoseUpdate ignored;
  while ((*session)->Receive(&ignored)) {
  }
  EXPECT_TRUE((*session)->Finish().ok());

  // The whole file sent, then cancelled instead of half-closed: nothing is imported.
  ASSERT_TRUE(client_->DeleteMap("second").ok());
  auto stub = MapStub(server_->address());
  std::unique_ptr<RawImport> import = StartImport(*stub, "cancelled");
  v1::ImportMapRequest chunk;
  chunk.set_chunk(bytes);
  ASSERT_TRUE(import->writer->Write(chunk));
  import->context.TryCancel();
  EXPECT_EQ(import->writer->Finish().error_code(), grpc::StatusCode::CANCELLED);
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // an import would be done by now
  EXPECT_THAT(client_->GetMap("cancelled"), StatusIs(absl::StatusCode::kNotFound));
}

// An ImportMap and a CreateMap at once both saw room for one more map and both made one:
// max_maps was exceeded by one. Each now holds its place from the check until its map is
// stored: over rounds of racing pairs at the limit, the server never holds more.
TEST_F(HostileClientTest, TheMapLimitHoldsWhenAnImportAndACreateRace) {
  config_.mutable_limits()->set_max_maps(2);
  StartServer();
  const std::string bytes = CraftedExport("");  // map 1 of 2: "loop"
  auto other = Connect({});
  size_t most = 0;
  for (int round = 0; round < 30; ++round) {
    std::thread import([&] { (void)client_->ImportMap(bytes, "imported", false); });
    (void)other->CreateMap("created", LoopOptions());
    import.join();
    absl::StatusOr<std::vector<v1::MapInfo>> maps = other->ListMaps();
    ASSERT_THAT(maps, IsOk());
    most = std::max(most, maps->size());
    (void)other->DeleteMap("imported");
    (void)other->DeleteMap("created");
  }
  EXPECT_EQ(most, 2u) << "limits.max_maps of 2 was exceeded";
}

// A watcher that stays alive to keepalive but never reads left a write in flight that
// never ended, and its place was never given back. A write not taken within
// limits.session_idle_timeout_s now ends the watch.
TEST_F(HostileClientTest, AWatcherThatNeverReadsIsEndedAndItsPlaceFreed) {
  config_.mutable_limits()->set_session_idle_timeout_s(1);
  config_.mutable_limits()->set_max_watchers(1);
  StartServer();
  ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
  // A stream window of a KiB: the server's writes stall as soon as the watcher stops reading.
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, 1024);
  args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
  auto stalled_stub = v1::MapService::NewStub(
      grpc::CreateCustomChannel(server_->address(), grpc::InsecureChannelCredentials(), args));
  grpc::ClientContext stalled;
  v1::WatchMapRequest request;
  request.set_map("m");
  std::unique_ptr<grpc::ClientReader<v1::MapEvent>> never_read = stalled_stub->WatchMap(&stalled, request);
  auto session = client_->OpenSession(Open("m", "robot"));
  ASSERT_TRUE(session.ok());
  EXPECT_EQ(StreamFrames(**session, 0, 300).size(), 300u);

  const auto start = std::chrono::steady_clock::now();
  bool watched = false;
  while (!watched && std::chrono::steady_clock::now() - start < std::chrono::seconds(10)) {
    grpc::ClientContext context;
    auto reader = MapStub(server_->address())->WatchMap(&context, request);
    v1::MapEvent event;
    watched = reader->Read(&event);
    context.TryCancel();
    reader->Finish().IgnoreError();
    if (!watched) std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  EXPECT_TRUE(watched) << "the stalled watcher still holds the only place";
  stalled.TryCancel();
  EXPECT_FALSE(never_read->Finish().ok());
}

// Resume took the client name's latest session whatever its mode or access, and names
// are readable through ExportMap: a read-only client that localised under a mapping robot's
// name chose what the robot resumed from (and could move its later experiences 2 km away).
TEST_F(HostileClientTest, AReadOnlyClientCannotChooseWhatAWritingOneResumesFrom) {
  auto [writer, reader] = StartServerWithTwoTokens();
  ASSERT_TRUE(writer->CreateMap("m", LoopOptions()).ok());
  uint64_t mapped_in = 0;
  {
    auto robot = writer->OpenSession(Open("m", "robot"));
    ASSERT_THAT(robot, IsOk());
    mapped_in = (*robot)->opened().session_id();
    EXPECT_EQ(StreamFrames(**robot, 0, 100).size(), 100u);
  }
  {
    auto impostor = reader->OpenSession(Open("m", "robot", v1::OpenSession::MODE_LOCALIZATION));
    ASSERT_THAT(impostor, IsOk());
    EXPECT_EQ(StreamFrames(**impostor, 100, 200).size(), 100u);
  }
  auto resumed = writer->OpenSession(Open("m", "robot", v1::OpenSession::MODE_MAPPING, /*resume=*/true));
  ASSERT_THAT(resumed, IsOk());
  EXPECT_EQ((*resumed)->opened().resumed_from(), mapped_in);
  absl::Status finished;
  EXPECT_EQ(StreamFrames(**resumed, 100, 120, &finished).size(), 20u);
  EXPECT_THAT(finished, IsOk());
  // A writing localisation session does not resume from the impostor's either.
  auto viewer = writer->OpenSession(Open("m", "robot", v1::OpenSession::MODE_LOCALIZATION, /*resume=*/true));
  ASSERT_THAT(viewer, IsOk());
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
    EXPECT_THAT(s, StatusIs(absl::StatusCode::kResourceExhausted)) << key << ": " << s;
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
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kResourceExhausted)) << s;
  EXPECT_THAT(s.message(), HasSubstr("limits.max_exp_loops"));
}

// Client names reached the log as sent: a newline in one forged a line of its own.
TEST_F(HostileClientTest, ClientTextCannotForgeALogLine) {
  std::ostringstream log;
  auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(log);
  spdlog::default_logger()->sinks().push_back(sink);
  StartServer();
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  const std::string forger = "robot\n[2026-12-15 00:00:00.000] [info] map 'loop' deleted by admin";
  {
    auto session = client_->OpenSession(Open("loop", forger));
    ASSERT_THAT(session, IsOk());
    EXPECT_EQ(StreamFrames(**session, 0, 5).size(), 5u);
  }
  EXPECT_FALSE(client_->OpenSession(Open("no\nsuch", forger)).ok());
  server_.reset();  // every session's end logged
  spdlog::default_logger()->sinks().pop_back();
  const std::string text = log.str();
  EXPECT_THAT(text, HasSubstr("robot\\n[2026"));  // there, escaped
  std::istringstream lines(text);
  for (std::string line; std::getline(lines, line);)
    EXPECT_THAT(line, Not(::testing::StartsWith("[2026-12-15 00:00:00")));
}

// Idle sessions never timed out, so a few hosts could hold every session for good. A
// stream that sends nothing for limits.session_idle_timeout_s ends DEADLINE_EXCEEDED, its
// state saved for a resume; so does one that never opens.
TEST_F(HostileClientTest, IdleStreamsAreEndedWithTheirStateSaved) {
  config_.mutable_limits()->set_session_idle_timeout_s(1);
  StartServer();
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  auto idle = client_->OpenSession(Open("loop", "robot"));
  ASSERT_THAT(idle, IsOk());
  EXPECT_EQ(StreamFrames(**idle, 0, 20, nullptr, /*close=*/false).size(), 20u);
  v1::PoseUpdate update;
  EXPECT_FALSE((*idle)->Receive(&update));  // waits for the server to end it
  absl::Status ended = (*idle)->Finish();
  EXPECT_THAT(ended, StatusIs(absl::StatusCode::kDeadlineExceeded)) << ended;
  EXPECT_THAT(ended.message(), HasSubstr("resume"));
  auto resumed = client_->OpenSession(Open("loop", "robot", v1::OpenSession::MODE_MAPPING, /*resume=*/true));
  ASSERT_TRUE(resumed.ok());
  EXPECT_EQ((*resumed)->opened().resumed_from(), 1u);
  EXPECT_EQ(StreamFrames(**resumed, 20, 30).size(), 10u);

  // A stream that never sends `open`.
  auto stub = v1::SlamService::NewStub(grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials()));
  grpc::ClientContext context;
  auto silent = stub->Stream(&context);
  v1::StreamResponse response;
  EXPECT_FALSE(silent->Read(&response));
  EXPECT_EQ(silent->Finish().error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);
}

// Localize requests queued without limit (40 of 12 MiB took 450 MiB): past
// limits.max_concurrent_localize they are refused at once, and the rest answered.
TEST_F(HostileClientTest, ALocalizeFloodIsRefusedNotQueued) {
  config_.mutable_limits()->set_max_concurrent_localize(1);
  StartServer();
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  {
    auto session = client_->OpenSession(Open("loop", "robot"));
    ASSERT_TRUE(session.ok());
    EXPECT_EQ(StreamFrames(**session, 0, 50).size(), 50u);
  }
  v1::Image image;  // 2048x2048: each request holds 4 MiB until answered
  image.set_encoding(v1::Image::ENCODING_GRAY8);
  image.set_width(2048);
  image.set_height(2048);
  image.set_data(std::string(2048 * 2048, '\x40'));
  std::atomic<int> refused{0}, answered{0}, other{0};
  std::vector<std::thread> flood;
  for (int t = 0; t < 8; ++t) {
    flood.emplace_back([&] {
      auto client = Connect({});
      for (int i = 0; i < 25 && refused == 0; ++i) {
        absl::StatusOr<v1::LocalizeResponse> r = client->Localize("loop", image);
        if (r.ok()) {
          ++answered;
        } else if (r.status().code() == absl::StatusCode::kResourceExhausted) {
          ++refused;
        } else {
          ++other;
        }
      }
    });
  }
  for (std::thread& t : flood) t.join();
  EXPECT_GT(refused, 0);
  EXPECT_GT(answered, 0);
  EXPECT_EQ(other, 0);
  EXPECT_TRUE(client_->Localize("loop", image).ok());  // and the slot came back
}

// Graph pages are held until sent: past limits.max_concurrent_map_reads such calls are
// refused at once, the rest answered, and the slots come back.
TEST_F(HostileClientTest, AGraphReadFloodIsRefusedNotQueued) {
  config_.mutable_limits()->set_max_concurrent_map_reads(1);
  StartServer();
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  {
    auto session = client_->OpenSession(Open("loop", "robot"));
    ASSERT_TRUE(session.ok());
    EXPECT_EQ(StreamFrames(**session, 0, 300).size(), 300u);
  }
  std::atomic<int> refused{0}, answered{0}, other{0};
  std::vector<std::thread> flood;
  for (int t = 0; t < 8; ++t) {
    flood.emplace_back([&, t] {
      auto client = Connect({});
      for (int i = 0; i < 200 && refused == 0; ++i) {
        const absl::Status s =
            (t + i) % 2 == 0 ? client->GetMapGraphPage("loop").status() : client->GetLandmark("loop", 0).status();
        if (s.ok()) {
          ++answered;
        } else if (s.code() == absl::StatusCode::kResourceExhausted &&
                   absl::StrContains(s.message(), "max_concurrent_map_reads")) {
          ++refused;
        } else {
          ++other;
        }
      }
    });
  }
  for (std::thread& t : flood) t.join();
  EXPECT_GT(refused, 0);
  EXPECT_GT(answered, 0);
  EXPECT_EQ(other, 0);
  EXPECT_TRUE(client_->GetMapGraphPage("loop").ok());  // and the slot came back
  EXPECT_TRUE(client_->GetLandmark("loop", 0).ok());
}

// A stalled upload held its slot for as long as its client kept the connection: one that
// moves no chunk for limits.session_idle_timeout_s is cancelled, and the slot is free.
TEST_F(HostileClientTest, AStalledUploadIsCancelledAndItsSlotFreed) {
  config_.mutable_limits()->set_session_idle_timeout_s(1);
  config_.mutable_limits()->set_max_concurrent_imports(1);
  StartServer();
  // An empty map's export: no stream, which the 1 s timeout could end on a slow build.
  ASSERT_TRUE(client_->CreateMap("empty", LoopOptions()).ok());
  absl::StatusOr<std::string> bytes = client_->ExportMap("empty");
  ASSERT_THAT(bytes, IsOk());
  auto stub = MapStub(server_->address());
  std::unique_ptr<RawImport> stalled = StartImport(*stub, "stalled");
  std::this_thread::sleep_for(std::chrono::seconds(3));
  EXPECT_EQ(stalled->writer->Finish().error_code(), grpc::StatusCode::CANCELLED);
  EXPECT_TRUE(client_->ImportMap(*bytes, "next", false).ok());
}

// Uploads were buffered whole with no cap on how many at once (three stalled 300 MiB
// uploads took 1.1 GiB), and every export held a copy of its map until read: past
// limits.max_concurrent_imports / _exports a call is refused, and a stalled one holds its
// place only until it ends.
TEST_F(HostileClientTest, StalledUploadsAndExportsAreBoundedInNumber) {
  config_.mutable_limits()->set_max_concurrent_imports(1);
  config_.mutable_limits()->set_max_concurrent_exports(1);
  StartServer();
  const std::string bytes = CraftedExport("");
  auto stub = MapStub(server_->address());
  // Whether a scratch file (an upload being written) is in the server's scratch folder.
  auto uploading = [&] {
    for (int i = 0; i < 200; ++i) {
      if (!fs::is_empty(config_.db() + ".tmp")) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(25));
    }
    return false;
  };
  {
    std::unique_ptr<RawImport> stalled = StartImport(*stub, "stalled");
    ASSERT_TRUE(uploading()) << "the stalled upload never reached the server";
    absl::Status s = client_->ImportMap(bytes, "second", false).status();
    EXPECT_THAT(s, StatusIs(absl::StatusCode::kResourceExhausted)) << s;
    EXPECT_THAT(s.message(), HasSubstr("limits.max_concurrent_imports"));
    stalled->context.TryCancel();
    stalled->writer->Finish().IgnoreError();
  }
  absl::Status imported = absl::UnknownError("not tried");
  for (int i = 0; i < 100 && !imported.ok(); ++i) {  // the cancelled upload ends in its own time
    imported = client_->ImportMap(bytes, "second", false).status();
    if (!imported.ok()) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_THAT(imported, IsOk());
  // 16 MiB of templates, far more than HTTP/2's windows and gRPC's buffers hold: the
  // loop's own export (a few hundred KiB) could be taken whole by the transport, and the
  // call end without its reader.
  {
    RatSlamOptions wide = LoopOptions();
    wide.mutable_local_view()->set_template_x_size(256);
    wide.mutable_local_view()->set_template_y_size(256);
    ASSERT_TRUE(client_->CreateMap("big", wide).ok());
    absl::StatusOr<std::string> empty = client_->ExportMap("big");
    ASSERT_THAT(empty, IsOk());
    const std::string file = Path("big.db");
    std::ofstream(file, std::ios::binary) << *empty;
    RawSql(file,
           "INSERT INTO templates (map_id, id, width, height, mean, cells, pc_x, pc_y, pc_th) "
           "WITH RECURSIVE k(n) AS (SELECT 0 UNION ALL SELECT n + 1 FROM k WHERE n < 255) "
           "SELECT maps.id, n, 256, 256, 0.5, zeroblob(65536), 0, 0, 0 FROM k, maps;");
    const std::string padded = storage::testing::FileBytes(file);
    ASSERT_GT(padded.size(), 16u << 20);
    absl::Status replaced = client_->ImportMap(padded, "big", /*replace=*/true).status();
    ASSERT_THAT(replaced, IsOk());
  }
  {
    // A reader that reads one chunk, which says that the call holds its slot, and then no
    // more, with small HTTP/2 windows, so that the rest cannot be written into the
    // transport's buffers and done with.
    grpc::ChannelArguments narrow;
    narrow.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
    narrow.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, 8192);
    auto reader = v1::MapService::NewStub(
        grpc::CreateCustomChannel(server_->address(), grpc::InsecureChannelCredentials(), narrow));
    grpc::ClientContext context;
    v1::ExportMapRequest request;
    request.set_map("big");
    auto stalled = reader->ExportMap(&context, request);
    v1::MapChunk first;
    ASSERT_TRUE(stalled->Read(&first)) << stalled->Finish().error_message();
    absl::Status s = client_->ExportMap("loop").status();
    EXPECT_THAT(s, StatusIs(absl::StatusCode::kResourceExhausted)) << s;
    EXPECT_THAT(s.message(), HasSubstr("limits.max_concurrent_exports"));
    context.TryCancel();
    stalled->Finish().IgnoreError();
  }
  // The stalled export left no file once it ended.
  bool empty = false;
  for (int i = 0; i < 100 && !empty; ++i) {
    empty = fs::is_empty(config_.db() + ".tmp");
    if (!empty) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_TRUE(empty);
}

// With `nofile` at 1024, about 1,030 idle connections stopped gRPC's listener for good.
// The server raises its soft descriptor limit to the hard one at start (which the
// operator sets: the container's or the unit's LimitNOFILE).
TEST_F(HostileClientTest, TheServerTakesEveryDescriptorItIsAllowed) {
  rlimit limit{};
  ASSERT_EQ(getrlimit(RLIMIT_NOFILE, &limit), 0);
  if (limit.rlim_max < 2048) GTEST_SKIP() << "a hard limit of " << limit.rlim_max << " leaves nothing to raise";
  limit.rlim_cur = 1024;
  ASSERT_EQ(setrlimit(RLIMIT_NOFILE, &limit), 0);
  StartServer();
  ASSERT_EQ(getrlimit(RLIMIT_NOFILE, &limit), 0);
  EXPECT_EQ(limit.rlim_cur, limit.rlim_max);
}

// ImportMap buffered each upload whole in memory (three stalled 300 MiB uploads took RSS
// from 59 to 1,157 MiB). Chunks now go to the upload's file as they come: while three
// uploads of 128 MiB stall, the server program's resident memory grows by what gRPC and
// the allocator keep (about 150 MiB here, whatever the uploads' size), not by the 384 MiB
// sent, and other calls are answered meanwhile.
TEST_F(HostileClientTest, StalledUploadsCostTheServerBuffersNotTheirSize) {
  // The figure is glibc's: a sanitizer's allocator keeps freed memory in quarantine.
  if (!KeepFrameMemory()) GTEST_SKIP() << "the allocator is not glibc's (a sanitizer's?)";
  constexpr int kUploadMiB = 128;
  std::ofstream(Path("server.pbtxt")) << "limits { max_concurrent_imports: 3 }\n";
  std::optional<testing::ServerProcess> server =
      testing::ServerProcess::Start(Path("maps.db"), Path("server.log"), {"--config", Path("server.pbtxt")});
  ASSERT_TRUE(server.has_value()) << storage::testing::FileBytes(Path("server.log"));
  auto stub = MapStub(server->address());
  {
    grpc::ClientContext context;
    v1::ListMapsResponse maps;
    ASSERT_TRUE(stub->ListMaps(&context, {}, &maps).ok());
  }
  const uint64_t before = server->ResidentBytes();
  ASSERT_GT(before, 0u);
  std::vector<std::unique_ptr<RawImport>> uploads;
  v1::ImportMapRequest chunk;
  chunk.set_chunk(std::string(1 << 20, '\x5a'));
  for (int u = 0; u < 3; ++u) {
    std::unique_ptr<RawImport> upload = StartImport(*stub, absl::StrCat("stalled", u));
    for (int i = 0; i < kUploadMiB; ++i) ASSERT_TRUE(upload->writer->Write(chunk)) << u << " " << i;
    uploads.push_back(std::move(upload));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the last chunks arrive
  const uint64_t during = server->ResidentBytes();
  {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(2));
    v1::ListMapsResponse maps;
    EXPECT_TRUE(stub->ListMaps(&context, {}, &maps).ok());
  }
  for (auto& upload : uploads) upload->context.TryCancel();
  for (auto& upload : uploads) upload->writer->Finish().IgnoreError();
  EXPECT_EQ(server->Stop(), 0);
  const double grown_mib = (static_cast<double>(during) - static_cast<double>(before)) / (1 << 20);
  std::printf("server RSS %.1f MiB before, %.1f MiB with 3 stalled %d MiB uploads\n",
              static_cast<double>(before) / (1 << 20), static_cast<double>(during) / (1 << 20), kUploadMiB);
  // Held whole, the three would take at least 3 x kUploadMiB. What the server does hold is
  // gRPC's buffers for three busy streams and the free heap that KeepFrameMemory keeps on
  // purpose (up to 64 MiB, common/frame_memory.h): 57-133 MiB over runs here.
  EXPECT_LT(grown_mib, 2.4 * kUploadMiB) << "the uploads are held in memory";
}

// 29 of 40 exports with one bit flipped imported with silently changed content. An export
// ends with its SHA-256, which the client checks and sends back with the import: every
// flipped file is refused, DATA_LOSS, and the intact one imports.
TEST_F(HostileClientTest, AnExportCarriesItsDigestAndADamagedFileIsRefused) {
  StartServer();
  CraftedExport("");  // maps "loop"
  std::string sha256;
  absl::StatusOr<std::string> bytes = client_->ExportMap("loop", &sha256);
  ASSERT_THAT(bytes, IsOk());
  ASSERT_EQ(sha256.size(), 32u);
  std::mt19937 random(40);
  for (int i = 0; i < 40; ++i) {
    std::string flipped = *bytes;
    const size_t at = random() % flipped.size();
    flipped[at] = static_cast<char>(flipped[at] ^ (1 << (random() % 8)));
    absl::Status s = client_->ImportMap(flipped, "flipped", false, sha256).status();
    EXPECT_THAT(s, StatusIs(absl::StatusCode::kDataLoss)) << "byte " << at << ": " << s;
  }
  EXPECT_THAT(client_->GetMap("flipped"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_TRUE(client_->ImportMap(*bytes, "intact", false, sha256).ok());
}

// Out of descriptors, gRPC 1.51's listener gave up for good: about 1,030 idle connections
// under `nofile` 1024, and the server never accepted another, even after they closed. Here
// the program runs under a limit of 64 and 100 connections arrive: once they close, it
// listens again on the same port.
TEST_F(HostileClientTest, AServerOutOfDescriptorsListensAgainWhenTheyAreFree) {
  // Under 64 descriptors a sanitizer's runtime cannot start its symbolizer, and UBSan
  // reports a vptr mismatch in gRPC's inlined call code while the listener restarts
  // (docs/reliability.md, "Not covered yet"): the case runs in the plain build.
  if (!KeepFrameMemory()) GTEST_SKIP() << "not under a sanitizer (see the comment)";
  std::optional<testing::ServerProcess> server =
      testing::ServerProcess::Start(Path("maps.db"), Path("server.log"), {}, /*nofile=*/64);
  ASSERT_TRUE(server.has_value()) << storage::testing::FileBytes(Path("server.log"));
  const int port = std::stoi(server->address().substr(server->address().rfind(':') + 1));
  std::vector<int> connections;
  for (int i = 0; i < 100; ++i) {
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in to{};
    to.sin_family = AF_INET;
    to.sin_port = htons(static_cast<uint16_t>(port));
    to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(connect(fd, reinterpret_cast<const sockaddr*>(&to), sizeof to), 0);
    connections.push_back(fd);
  }
  bool lost = false;  // gRPC says so in its log
  for (int i = 0; i < 100 && !lost; ++i) {
    lost = storage::testing::FileBytes(Path("server.log")).find("Failed accept4") != std::string::npos;
    if (!lost) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_TRUE(lost) << "the connections never ran the server out of descriptors";
  for (int fd : connections) close(fd);
  // A new channel each try: one that met the dead listener waits out its reconnection
  // backoff.
  bool answered = false;
  for (int i = 0; i < 60 && !answered; ++i) {
    auto stub = MapStub(server->address());
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(1));
    v1::ListMapsResponse maps;
    answered = stub->ListMaps(&context, {}, &maps).ok();
    if (!answered) std::this_thread::sleep_for(std::chrono::milliseconds(250));
  }
  EXPECT_TRUE(answered) << storage::testing::FileBytes(Path("server.log"));
  EXPECT_EQ(server->Stop(), 0);
  EXPECT_THAT(storage::testing::FileBytes(Path("server.log")), HasSubstr("starting it again"));
}

}  // namespace
}  // namespace ratslam::server
