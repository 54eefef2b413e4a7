// What the PostgreSQL store adds to the contract (tests/storage/map_store_contract_test.cc
// holds it for every store, maps moving to and from the SQLite file format included):
// several processes on one database with one writer per map, and the lease that fences
// off a writer that stopped. Against a real server (tests/postgres_server.h).
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <deque>
#include <filesystem>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <tuple>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "core/engine.h"
#include "core/experience_cursor.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/live_map.h"
#include "storage/postgres.h"
#include "storage/postgres_map_store.h"
#include "tests/postgres_server.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::storage {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using testing::CheckpointEvery;
using ::testing::HasSubstr;
using testing::LoopFrames;
using testing::LoopOptions;
using testing::MapFrames;
using ::testing::Not;
using ::testing::SizeIs;

std::string SnapshotBytes(const Map& map) { return map.ToSnapshot().SerializeAsString(); }

class PostgresMapStoreTest : public testing::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    if (!ratslam::testing::RequirePostgres()) GTEST_SKIP() << "PostgreSQL is not installed";
    options_ = testing::NewPostgresDatabase();
  }

  // Another process on the same database, as a second server would be.
  std::unique_ptr<MapStore> Open(const std::string& name = "") {
    absl::StatusOr<std::unique_ptr<MapStore>> store = OpenPostgresMapStore(options_, name);
    EXPECT_THAT(store, IsOk());
    return store.ok() ? std::move(*store) : nullptr;
  }

  // Maps `frames` of the loop into `name` on `store`, one session, ended cleanly.
  std::unique_ptr<Map> MapLoop(MapStore& store, const std::string& name, size_t frames,
                               const RatSlamOptions& options = LoopOptions()) {
    EXPECT_THAT(store.CreateMap(name, options), IsOk());
    auto live = LiveMap::Open(store, name, std::make_unique<Map>(options), CheckpointEvery(100));
    EXPECT_THAT(live, IsOk());
    auto session = (*live)->OpenSession("robot", SessionMode::kMapping, false);
    EXPECT_THAT(session, IsOk());
    EXPECT_THAT(MapFrames(**live, **session, LoopFrames(), 0, frames, nullptr), IsOk());
    EXPECT_THAT((*live)->End(*session, true), IsOk());
    return std::move(*Map::FromSnapshot((*live)->map().ToSnapshot()));
  }

  v1::PostgresqlOptions options_;
};

TEST_F(PostgresMapStoreTest, OneWriterPerMapAcrossProcesses) {
  auto a = Open("replica-a");
  auto b = Open("replica-b");
  ASSERT_THAT(a->CreateMap("loop", LoopOptions()), IsOk());
  EXPECT_THAT(b->CreateMap("loop", LoopOptions()), StatusIs(absl::StatusCode::kAlreadyExists));
  const Map empty(LoopOptions());
  absl::StatusOr<std::unique_ptr<MapWriter>> writer = a->OpenWriter("loop", empty);
  ASSERT_THAT(writer, IsOk());
  // Held, and renewed while its process lives: past several lease times, still held.
  for (int i = 0; i < 3; ++i) {
    EXPECT_THAT(b->OpenWriter("loop", empty), StatusIs(absl::StatusCode::kUnavailable, HasSubstr("replica-a")));
    EXPECT_THAT(b->DeleteMap("loop"), StatusIs(absl::StatusCode::kFailedPrecondition));
    std::this_thread::sleep_for(std::chrono::milliseconds(options_.writer_lease_ms()));
  }
  // A process that advertises where it serves its maps tells the others in the refusal.
  a->Advertise("10.0.0.7:50051");
  const absl::Status refused = b->OpenWriter("loop", empty).status();
  EXPECT_EQ(OwnerAddress(refused), "10.0.0.7:50051") << refused;
  writer->reset();  // released: the other process may write at once
  EXPECT_THAT(b->OpenWriter("loop", empty), IsOk());
}

// Where a map not loaded goes: to its live writer; a free one to this process while it
// writes no more than its share, else to the least busy process; never to one that
// withdrew (is stopping). And any process says who writes a map.
TEST_F(PostgresMapStoreTest, PlacesFreeMapsByShareAndSaysWhoWritesEach) {
  auto a = Open("a");
  auto b = Open("b");
  a->Advertise("10.0.0.1:50051");
  b->Advertise("10.0.0.2:50051");
  for (const char* name : {"m1", "m2", "m3"}) ASSERT_THAT(a->CreateMap(name, LoopOptions()), IsOk());
  EXPECT_EQ(a->PlaceWriter("m1", true).value(), std::nullopt) << "nobody writes a map: a's share is 1";
  auto m1 = a->LoadMap("m1");
  ASSERT_THAT(m1, IsOk());
  auto writer = a->OpenWriter("m1", **m1);
  ASSERT_THAT(writer, IsOk());

  EXPECT_EQ(b->PlaceWriter("m1", false).value(), "10.0.0.1:50051") << "a writes m1";
  EXPECT_EQ(a->PlaceWriter("m2", true).value(), "10.0.0.2:50051") << "a has its share (1 of 2): b is to take m2";
  EXPECT_EQ(a->PlaceWriter("m2", false).value(), std::nullopt) << "without placement, a free map is taken";
  EXPECT_EQ(b->PlaceWriter("m2", true).value(), std::nullopt);
  absl::StatusOr<MapInfo> info = b->GetMap("m1");
  ASSERT_THAT(info, IsOk());
  EXPECT_EQ(info->writer_address, "10.0.0.1:50051");
  absl::StatusOr<std::vector<MapInfo>> maps = b->ListMaps();
  ASSERT_THAT(maps, IsOk());
  ASSERT_THAT(*maps, SizeIs(3));
  EXPECT_EQ((*maps)[0].writer_address, "10.0.0.1:50051");
  EXPECT_EQ((*maps)[1].writer_address, "") << "nobody writes m2";

  ASSERT_THAT(b->Withdraw(), IsOk());  // stopping: a takes what comes
  EXPECT_EQ(a->PlaceWriter("m2", true).value(), std::nullopt);
  EXPECT_EQ(b->PlaceWriter("m3", true).value(), "10.0.0.1:50051") << "a withdrawn process sends free maps on";
  writer->reset();  // let go: nobody writes m1
  EXPECT_EQ(b->PlaceWriter("m1", false).value(), std::nullopt);
  EXPECT_EQ(b->GetMap("m1")->writer_address, "");

  // A lease of a's that a's writer could not give back (the database was out of reach
  // when it went): a's renewer lets go of it rather than renewing it for good.
  auto sql = pg::Connection::Open(options_.uri(), {});
  ASSERT_THAT(sql, IsOk());
  ASSERT_THAT((*sql)->Exec("UPDATE maps SET writer = 'a', writer_expires_at = now() + interval '1 hour' WHERE name = "
                           "'m3'"),
              IsOk());
  EXPECT_EQ(b->GetMap("m3")->writer_address, "10.0.0.1:50051");
  std::this_thread::sleep_for(std::chrono::milliseconds(options_.writer_lease_ms()));  // past a renewal
  EXPECT_EQ(b->GetMap("m3")->writer_address, "") << "a renewed a lease of a map it does not write";
}

// A writer whose process stops (SIGSTOP: a pause, a partition) loses its lease; another
// process takes the map over, and when the first one wakes up its commit is refused and
// nothing of it reaches the map.
TEST_F(PostgresMapStoreTest, AStoppedWriterIsFencedOffAfterItsLeasePasses) {
  {
    auto setup = Open();
    ASSERT_THAT(setup->CreateMap("loop", LoopOptions()), IsOk());
  }
  int ready[2], go[2];
  ASSERT_EQ(pipe(ready), 0);
  ASSERT_EQ(pipe(go), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    // The first writer: one commit, then (once stopped and continued) another.
    absl::StatusOr<std::unique_ptr<MapStore>> store = OpenPostgresMapStore(options_, "paused");
    if (!store.ok()) _exit(10);
    absl::StatusOr<std::unique_ptr<LiveMap>> live = LiveMap::Load(**store, "loop", CheckpointEvery(0));
    if (!live.ok()) _exit(11);
    absl::StatusOr<LiveSession*> session = (*live)->OpenSession("first", SessionMode::kMapping, false);
    if (!session.ok()) _exit(12);
    if (!MapFrames(**live, **session, LoopFrames(), 0, 50, nullptr).ok()) _exit(13);
    char byte = 1;
    if (write(ready[1], &byte, 1) != 1 || read(go[0], &byte, 1) != 1) _exit(14);
    const absl::Status late = MapFrames(**live, **session, LoopFrames(), 50, 100, nullptr);
    _exit(late.code() == absl::StatusCode::kAborted ? 0 : 20 + static_cast<int>(late.code()));
  }
  char byte = 0;
  ASSERT_EQ(read(ready[0], &byte, 1), 1);
  ASSERT_EQ(kill(child, SIGSTOP), 0);

  auto other = Open("taker");
  absl::StatusOr<std::unique_ptr<Map>> committed = other->LoadMap("loop");
  ASSERT_THAT(committed, IsOk());
  const size_t templates_before = (*committed)->templates().size();
  EXPECT_GT(templates_before, 0u);
  absl::StatusOr<std::unique_ptr<MapWriter>> writer;
  for (int attempt = 0; attempt < 100; ++attempt) {
    writer = other->OpenWriter("loop", **committed);
    if (writer.ok()) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_THAT(writer, IsOk()) << "the stopped writer's lease never passed";

  ASSERT_EQ(kill(child, SIGCONT), 0);
  ASSERT_EQ(write(go[1], &byte, 1), 1);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << "the fenced writer's commit was not refused as ABORTED";
  absl::StatusOr<std::unique_ptr<Map>> after = other->LoadMap("loop");
  ASSERT_THAT(after, IsOk());
  EXPECT_EQ(SnapshotBytes(**after), SnapshotBytes(**committed)) << "the fenced writer wrote after the takeover";
  close(ready[0]);
  close(ready[1]);
  close(go[0]);
  close(go[1]);
}

// The sessions that processes left open when they died are ended (by a process starting,
// or by a live one's renewal), never those of processes still alive.
TEST_F(PostgresMapStoreTest, EndsOnlyTheSessionsOfProcessesThatAreGone) {
  auto alive = Open("alive");
  ASSERT_THAT(alive->CreateMap("loop", LoopOptions()), IsOk());
  ASSERT_THAT(alive->OpenSession("loop", "kept", SessionMode::kMapping, false, true), IsOk());
  // A process that registers, opens a session and dies without closing it (no
  // destructor runs, as after a SIGKILL): its registration expires with its short lease.
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    v1::PostgresqlOptions short_lease = options_;
    short_lease.set_writer_lease_ms(300);
    absl::StatusOr<std::unique_ptr<MapStore>> gone = OpenPostgresMapStore(short_lease, "gone");
    if (!gone.ok()) _exit(10);
    if (!(*gone)->OpenSession("loop", "lost", SessionMode::kMapping, false, true).ok()) _exit(11);
    _exit(0);
  }
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  std::this_thread::sleep_for(std::chrono::milliseconds(800));
  auto starting = Open("starting");
  absl::StatusOr<int> ended = starting->EndAbandonedSessions();
  ASSERT_THAT(ended, IsOk());
  absl::StatusOr<std::vector<SessionInfo>> sessions = starting->ListSessions("loop");
  ASSERT_THAT(sessions, IsOk());
  ASSERT_THAT(*sessions, SizeIs(2));
  EXPECT_FALSE((*sessions)[0].ended_at.has_value()) << "a live process's session was ended";
  EXPECT_TRUE((*sessions)[1].ended_at.has_value());
  EXPECT_FALSE((*sessions)[1].closed_cleanly);
  // Ended by the starting process, or already by a live one's renewal, which ends the
  // sessions of processes whose registration expired.
  EXPECT_LE(*ended, 1);
}

TEST_F(PostgresMapStoreTest, BadOptionsAndUnreachableServersAreClearErrors) {
  v1::PostgresqlOptions bad = options_;
  bad.clear_uri();
  EXPECT_THAT(OpenPostgresMapStore(bad), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("uri")));
  bad = options_;
  bad.set_pool_size(0);
  EXPECT_THAT(OpenPostgresMapStore(bad), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("pool_size")));
  bad = options_;
  bad.set_writer_lease_ms(10);
  EXPECT_THAT(OpenPostgresMapStore(bad), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("writer_lease_ms")));

  // Nothing listens on port 1; the password is never shown.
  v1::PostgresqlOptions unreachable;
  unreachable.set_uri("postgresql://robot:s3cret@127.0.0.1:1/maps");
  unreachable.set_connect_timeout_ms(1000);
  const absl::Status s = OpenPostgresMapStore(unreachable).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kUnavailable, HasSubstr("127.0.0.1:1")));
  EXPECT_THAT(s.message(), Not(HasSubstr("s3cret")));
  EXPECT_TRUE(IsPostgresUri("postgresql://h/db"));
  EXPECT_TRUE(IsPostgresUri("postgres://h/db"));
  EXPECT_FALSE(IsPostgresUri("maps.db"));
}

// Runs `command`, returning its exit status and its standard output.
std::pair<int, std::string> RunCommand(const std::string& command) {
  std::string out;
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return {-1, out};
  char buffer[4096];
  for (size_t n; (n = fread(buffer, 1, sizeof buffer, pipe)) > 0;) out.append(buffer, n);
  const int status = pclose(pipe);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

// ratslam-map works on either store: --db takes a postgresql:// URI.
TEST_F(PostgresMapStoreTest, RatslamMapWorksOnPostgresql) {
  {
    auto store = Open();
    MapLoop(*store, "loop", 200);
  }
  const std::string map = absl::StrCat(RATSLAM_MAP_BINARY, " --db '", options_.uri(), "' ");
  auto [status, out] = RunCommand(map + "list");
  EXPECT_EQ(status, 0) << out;
  EXPECT_THAT(out, HasSubstr("loop"));
  std::tie(status, out) = RunCommand(map + "info loop");
  EXPECT_EQ(status, 0) << out;
  EXPECT_THAT(out, HasSubstr("sessions      1, 0 open"));
  std::tie(status, out) = RunCommand(map + "check");
  EXPECT_EQ(status, 0) << out;
  const std::string file = Path("loop.db");
  std::tie(status, out) = RunCommand(map + "export loop " + file);
  ASSERT_EQ(status, 0) << out;
  std::tie(status, out) = RunCommand(absl::StrCat(RATSLAM_MAP_BINARY, " --db ", file, " check"));
  EXPECT_EQ(status, 0) << out;
  std::tie(status, out) = RunCommand(map + "import " + file + " --as copy");
  EXPECT_EQ(status, 0) << out;
  std::tie(status, out) = RunCommand(map + "delete loop");
  EXPECT_EQ(status, 0) << out;
  std::tie(status, out) = RunCommand(map + "list");
  EXPECT_THAT(out, HasSubstr("copy"));
  EXPECT_THAT(out, Not(HasSubstr("loop ")));
  std::tie(status, out) =
      RunCommand(absl::StrCat(RATSLAM_MAP_BINARY, " --db postgresql://nobody@127.0.0.1:1/none list"));
  EXPECT_EQ(status, 2) << out;
  EXPECT_THAT(out, HasSubstr("cannot connect to PostgreSQL"));
}

// A store opened again on a database it created migrates nothing; one of a newer schema
// is refused untouched.
TEST_F(PostgresMapStoreTest, RefusesADatabaseOfANewerSchema) {
  ASSERT_NE(Open(), nullptr);
  ASSERT_NE(Open(), nullptr);
  {
    absl::StatusOr<std::unique_ptr<pg::Connection>> conn = pg::Connection::Open(options_.uri(), {});
    ASSERT_THAT(conn, IsOk());
    ASSERT_THAT((*conn)->Exec("UPDATE ratslam_schema SET version = 99"), IsOk());
  }
  EXPECT_THAT(OpenPostgresMapStore(options_),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("newer than this build")));
}

// Frames of new ground, each a landmark, an experience and a link (as bench/store_bench.cc
// commits them).
class NewGround {
 public:
  // Grows `map` by `frames` such frames, recorded on `writer` as `session`'s.
  void Grow(Map& map, MapWriter& writer, uint32_t session, int frames) {
    std::vector<uint8_t> cells(static_cast<size_t>(map.options().local_view().template_x_size() *
                                                   map.options().local_view().template_y_size()));
    for (int i = 0; i < frames; ++i) {
      for (uint8_t& c : cells) c = static_cast<uint8_t>(rng_() & 0xff);
      FrameResult result;
      result.new_template = map.AddTemplate(cells, 1.0, 2.0, 3.0);
      cursor_.Integrate(Odometry{1.0, 0.01}, 0.2);
      std::optional<uint32_t> link;
      result.new_experience =
          CreateExperienceAtCursor(map.mutable_graph(), cursor_, *result.new_template, 1, 2, 3, &link);
      map.AttachExperience(*result.new_template, *result.new_experience);
      result.new_link = link;
      writer.Record(session, frame_++, result);
    }
  }

 private:
  ExperienceCursor cursor_;
  std::mt19937 rng_{1};
  uint64_t frame_ = 0;
};

// The stored map's size: templates, experiences, links.
std::tuple<size_t, size_t, size_t> Sizes(const Map& map) {
  return {map.templates().size(), map.graph().size(), map.graph().links().size()};
}

// A TCP relay to the test's PostgreSQL that holds every byte for `delay` each way, as a
// database a network away would: a commit's round trips show in how long it takes.
class DelayProxy {
 public:
  DelayProxy(int target_port, absl::Duration delay) : target_port_(target_port), delay_(delay) {
    listener_ = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t length = sizeof(address);
    if (bind(listener_, reinterpret_cast<sockaddr*>(&address), length) != 0 || listen(listener_, 16) != 0 ||
        getsockname(listener_, reinterpret_cast<sockaddr*>(&address), &length) != 0) {
      ADD_FAILURE() << "the proxy cannot listen";
      return;
    }
    port_ = ntohs(address.sin_port);
    accepter_ = std::thread([this] { Accept(); });
  }
  ~DelayProxy() {
    stop_ = true;
    if (accepter_.joinable()) accepter_.join();
    for (std::thread& t : pumps_) t.join();
    for (int fd : fds_) close(fd);
    close(listener_);
  }
  int port() const { return port_; }

 private:
  void Accept() {
    while (!stop_) {
      pollfd p{listener_, POLLIN, 0};
      if (poll(&p, 1, 20) <= 0) continue;
      const int client = accept(listener_, nullptr, nullptr);
      if (client < 0) continue;
      const int server = socket(AF_INET, SOCK_STREAM, 0);
      sockaddr_in address{};
      address.sin_family = AF_INET;
      address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
      address.sin_port = htons(static_cast<uint16_t>(target_port_));
      if (connect(server, reinterpret_cast<sockaddr*>(&address), sizeof(address)) != 0) {
        close(client);
        close(server);
        continue;
      }
      fds_.push_back(client);
      fds_.push_back(server);
      pumps_.emplace_back([this, client, server] { Pump(client, server); });
      pumps_.emplace_back([this, client, server] { Pump(server, client); });
    }
  }

  // Bytes read from `from` are written to `to` `delay_` later, in order.
  void Pump(int from, int to) {
    std::deque<std::pair<absl::Time, std::string>> held;
    std::vector<char> buffer(1 << 16);
    bool open = true;
    while (!stop_ && (open || !held.empty())) {
      int wait_ms = 20;
      if (!held.empty()) {
        wait_ms = static_cast<int>(
            std::clamp<int64_t>(absl::ToInt64Milliseconds(held.front().first - absl::Now()) + 1, 0, 20));
      }
      pollfd p{from, POLLIN, 0};
      if (open && poll(&p, 1, wait_ms) > 0) {
        const ssize_t n = read(from, buffer.data(), buffer.size());
        if (n <= 0) {
          open = false;
        } else {
          held.emplace_back(absl::Now() + delay_, std::string(buffer.data(), static_cast<size_t>(n)));
        }
      } else if (!open) {
        absl::SleepFor(absl::Milliseconds(wait_ms));
      }
      while (!held.empty() && held.front().first <= absl::Now()) {
        const std::string& bytes = held.front().second;
        for (size_t sent = 0; sent < bytes.size();) {
          const ssize_t n = send(to, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
          if (n <= 0) return;
          sent += static_cast<size_t>(n);
        }
        held.pop_front();
      }
    }
    shutdown(to, SHUT_WR);
  }

  const int target_port_;
  const absl::Duration delay_;
  int listener_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::thread accepter_;
  // The accepting thread's, then (once it is joined) the destructor's.
  std::vector<int> fds_;
  std::vector<std::thread> pumps_;
};

// A commit is one round trip, its lease check included, however many rows it writes:
// through a relay 50 ms each way, 16 frames (49 statements and BEGIN and COMMIT, which
// took one round trip each before) commit in one round trip's time, not two.
TEST_F(PostgresMapStoreTest, ACommitIsOneRoundTripHoweverManyRowsItWrites) {
  constexpr absl::Duration kDelay = absl::Milliseconds(50);
  DelayProxy proxy(ratslam::testing::SharedPostgres()->port(), kDelay);
  v1::PostgresqlOptions far = options_;
  const std::string direct = absl::StrCat(":", ratslam::testing::SharedPostgres()->port(), "/");
  std::string uri = far.uri();
  ASSERT_NE(uri.find(direct), std::string::npos) << uri;
  uri.replace(uri.find(direct), direct.size(), absl::StrCat(":", proxy.port(), "/"));
  far.set_uri(uri);
  far.set_writer_lease_ms(10000);  // renewals a network away keep well ahead of it
  absl::StatusOr<std::unique_ptr<MapStore>> store = OpenPostgresMapStore(far, "far");
  ASSERT_THAT(store, IsOk());
  ASSERT_THAT((*store)->CreateMap("far", LoopOptions()), IsOk());
  absl::StatusOr<OpenedSession> session = (*store)->OpenSession("far", "robot", SessionMode::kMapping, false, true);
  ASSERT_THAT(session, IsOk());
  Map map(LoopOptions());
  absl::StatusOr<std::unique_ptr<MapWriter>> writer = (*store)->OpenWriter("far", map);
  ASSERT_THAT(writer, IsOk());
  NewGround ground;
  absl::Duration fastest = absl::InfiniteDuration();
  for (int commit = 0; commit < 3; ++commit) {
    ground.Grow(map, **writer, session->session.id, 16);
    const absl::Time start = absl::Now();
    ASSERT_THAT((*writer)->Commit(map), IsOk());
    fastest = std::min(fastest, absl::Now() - start);
  }
  EXPECT_GE(fastest, 2 * kDelay) << "the relay did not hold the bytes";
  EXPECT_LT(fastest, 4 * kDelay) << "a commit took more than one round trip";
  writer->reset();
  absl::StatusOr<std::unique_ptr<Map>> stored = Open()->LoadMap("far");
  ASSERT_THAT(stored, IsOk());
  EXPECT_EQ(Sizes(**stored), std::make_tuple(48u, 48u, 47u));
}

// A statement that fails in the middle of a commit (a row someone else wrote where the
// commit's own goes) leaves nothing of the commit in the database and the connection fit
// for the next one, which writes everything, the rows of the failed commit included.
TEST_F(PostgresMapStoreTest, AFailureMidCommitWritesNothingAndTheNextCommitWritesItAll) {
  auto store = Open("writer");
  ASSERT_THAT(store->CreateMap("loop", LoopOptions()), IsOk());
  absl::StatusOr<OpenedSession> session = store->OpenSession("loop", "robot", SessionMode::kMapping, false, true);
  ASSERT_THAT(session, IsOk());
  const uint32_t session_id = session->session.id;
  Map map(LoopOptions());
  absl::StatusOr<std::unique_ptr<MapWriter>> writer = store->OpenWriter("loop", map);
  ASSERT_THAT(writer, IsOk());
  NewGround ground;
  ground.Grow(map, **writer, session_id, 4);
  ASSERT_THAT((*writer)->Commit(map), IsOk());

  absl::StatusOr<std::unique_ptr<pg::Connection>> raw = pg::Connection::Open(options_.uri(), {});
  ASSERT_THAT(raw, IsOk());
  pg::Connection& sql = **raw;
  auto count = [&](const std::string& query) {
    absl::StatusOr<int64_t> n = sql.QueryInt(query);
    EXPECT_THAT(n, IsOk());
    return n.ok() ? *n : -1;
  };
  auto stuck = [&] {
    return count(
        "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database() AND state LIKE 'idle in "
        "transaction%'");
  };
  // Template 6 is the third of the next commit's four templates, its rows the first after
  // the lease check.
  ASSERT_THAT(sql.Exec("INSERT INTO templates (map_id, id, width, height, mean, cells, pc_x, pc_y, pc_th) SELECT "
                       "map_id, 6, width, height, mean, cells, pc_x, pc_y, pc_th FROM templates WHERE id = 0"),
              IsOk());
  ground.Grow(map, **writer, session_id, 4);
  EXPECT_THAT((*writer)->Commit(map),
              StatusIs(absl::StatusCode::kAlreadyExists, HasSubstr("storing templates 4 to 7")));
  EXPECT_EQ(count("SELECT count(*) FROM templates"), 5);  // the first commit's and the intruder
  EXPECT_EQ(count("SELECT count(*) FROM experiences"), 4);
  EXPECT_EQ(count("SELECT count(*) FROM links"), 3);
  EXPECT_EQ(stuck(), 0) << "a connection was left in the failed transaction";

  // The last statements of a commit fail it as well: an agent state for a session that
  // does not exist, after the rows.
  ASSERT_THAT(sql.Exec("DELETE FROM templates WHERE id = 6"), IsOk());
  const v1::AgentState state;
  const SessionCheckpoint nobody{session_id + 7, &state};
  EXPECT_THAT((*writer)->SaveStates(map, std::span(&nobody, 1)),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr(absl::StrCat("saving the agent state of session ", session_id + 7))));
  EXPECT_EQ(count("SELECT count(*) FROM templates"), 4);
  EXPECT_EQ(count("SELECT count(*) FROM agent_states"), 0);
  EXPECT_EQ(stuck(), 0);

  const SessionCheckpoint robot{session_id, &state};
  ASSERT_THAT((*writer)->SaveStates(map, std::span(&robot, 1)), IsOk());
  EXPECT_EQ(count("SELECT count(*) FROM templates"), 8);
  EXPECT_EQ(count("SELECT count(*) FROM agent_states"), 1);
  writer->reset();
  absl::StatusOr<std::unique_ptr<Map>> stored = Open()->LoadMap("loop");
  ASSERT_THAT(stored, IsOk());
  EXPECT_EQ(Sizes(**stored), Sizes(map));
  EXPECT_EQ(Sizes(map), std::make_tuple(8u, 8u, 7u));
}

}  // namespace
}  // namespace ratslam::storage
