#include "tests/postgres_server.h"

#include <netinet/in.h>
#include <pwd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"

namespace ratslam::testing {
namespace {

namespace fs = std::filesystem;

// Where Debian puts the server programs; RATSLAM_PG_BINDIR overrides.
std::string FindBindir() {
  if (const char* dir = std::getenv("RATSLAM_PG_BINDIR"); dir != nullptr && *dir != '\0') return dir;
  std::error_code ec;
  std::string best;
  for (const auto& entry : fs::directory_iterator("/usr/lib/postgresql", ec)) {
    const fs::path bin = entry.path() / "bin";
    if (fs::exists(bin / "initdb", ec) && fs::exists(bin / "pg_ctl", ec) && bin.string() > best) best = bin.string();
  }
  return best;
}

int FreePort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return 0;
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(addr);
  int port = 0;
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
      getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    port = ntohs(addr.sin_port);
  }
  close(fd);
  return port;
}

// Single-quoted for sh.
std::string Quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

}  // namespace

absl::StatusOr<std::unique_ptr<PostgresServer>> PostgresServer::Start() {
  std::unique_ptr<PostgresServer> server(new PostgresServer());
  server->bindir_ = FindBindir();
  if (server->bindir_.empty()) {
    return absl::UnavailableError("PostgreSQL's server programs are not installed (Debian package postgresql-15)");
  }
  std::string dir = (fs::temp_directory_path() / "ratslam-pg-XXXXXX").string();
  if (mkdtemp(dir.data()) == nullptr) return absl::InternalError("mkdtemp failed");
  server->dir_ = dir;
  if (geteuid() == 0) {
    const passwd* user = getpwnam("postgres");
    if (user == nullptr) return absl::UnavailableError("running as root and there is no 'postgres' user to run as");
    if (chown(dir.c_str(), user->pw_uid, user->pw_gid) != 0) return absl::InternalError("chown failed");
  }
  // --no-sync and fsync=off: a test's server need not survive a power cut, and CI's disk
  // is slow. Commits still wait for the server (synchronous_commit stays on).
  if (absl::Status s = server->Run(absl::StrCat(Quote(server->bindir_ + "/initdb"), " --no-sync -A trust -U ratslam",
                                                " -E UTF8 --locale=C -D ", Quote(dir + "/data"), " > ",
                                                Quote(dir + "/initdb.log"), " 2>&1"));
      !s.ok()) {
    return s;
  }
  for (int attempt = 0; attempt < 5; ++attempt) {
    server->port_ = FreePort();
    if (server->StartAgain().ok()) return server;
  }
  return absl::InternalError(absl::StrCat("pg_ctl start failed; see ", dir, "/server.log"));
}

PostgresServer::~PostgresServer() {
  if (running_) {
    (void)Run(
        absl::StrCat(Quote(bindir_ + "/pg_ctl"), " stop -m immediate -D ", Quote(dir_ + "/data"), " > /dev/null 2>&1"));
  }
  std::error_code ec;
  if (!dir_.empty()) fs::remove_all(dir_, ec);
}

absl::Status PostgresServer::Run(const std::string& command) const {
  std::string line = command;
  if (geteuid() == 0) line = absl::StrCat("runuser -u postgres -- sh -c ", Quote(command));
  const int status = std::system(line.c_str());
  if (status != 0) return absl::InternalError(absl::StrCat("`", command, "` failed (", status, ")"));
  return absl::OkStatus();
}

absl::Status PostgresServer::Stop() {
  absl::Status s = Run(absl::StrCat(Quote(bindir_ + "/pg_ctl"), " stop -w -m fast -D ", Quote(dir_ + "/data"), " >> ",
                                    Quote(dir_ + "/pg_ctl.log"), " 2>&1"));
  if (s.ok()) running_ = false;
  return s;
}

absl::Status PostgresServer::StartAgain() {
  const std::string options =
      absl::StrCat("-p ", port_, " -k ", dir_, " -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200");
  absl::Status s =
      Run(absl::StrCat(Quote(bindir_ + "/pg_ctl"), " start -w -t 60 -D ", Quote(dir_ + "/data"), " -o ", Quote(options),
                       " -l ", Quote(dir_ + "/server.log"), " >> ", Quote(dir_ + "/pg_ctl.log"), " 2>&1"));
  if (s.ok()) running_ = true;
  return s;
}

std::string PostgresServer::Uri(const std::string& database) const {
  return absl::StrCat("postgresql://ratslam@127.0.0.1:", port_, "/", database);
}

absl::StatusOr<std::string> PostgresServer::CreateDatabase() {
  const std::string name = absl::StrCat("test_", getpid(), "_", ++databases_);
  absl::Status s = Run(absl::StrCat(Quote(bindir_ + "/createdb"), " -h 127.0.0.1 -p ", port_, " -U ratslam ", name,
                                    " >> ", Quote(dir_ + "/pg_ctl.log"), " 2>&1"));
  if (!s.ok()) return s;
  return Uri(name);
}

PostgresServer* SharedPostgres() {
  static PostgresServer* server = [] {
    absl::StatusOr<std::unique_ptr<PostgresServer>> started = PostgresServer::Start();
    if (!started.ok()) {
      std::cerr << "no PostgreSQL for this test: " << started.status() << "\n";
      return static_cast<PostgresServer*>(nullptr);
    }
    PostgresServer* s = started->release();
    // Stopped when the test process exits.
    std::atexit([] { delete SharedPostgres(); });
    return s;
  }();
  return server;
}

bool RequirePostgres() {
  if (SharedPostgres() != nullptr) return true;
  const char* ci = std::getenv("CI");
  if (ci != nullptr && std::string(ci) == "true") {
    ADD_FAILURE() << "PostgreSQL is needed under CI (scripts/debian-packages-postgres.txt)";
  }
  return false;
}

}  // namespace ratslam::testing
