// A real PostgreSQL server for tests, from Debian's postgresql-15: initdb in a temporary
// folder and pg_ctl on a free port on 127.0.0.1. PostgreSQL refuses to run as root, and
// CI runs as root, so there its programs run as the unprivileged `postgres` user (which
// the package creates) and the folder is that user's.
//
// Without the server programs a test that needs one is skipped on a developer's machine
// and fails under CI (CI=true), as with the shared datasets.
#ifndef RATSLAM_TESTS_POSTGRES_SERVER_H_
#define RATSLAM_TESTS_POSTGRES_SERVER_H_

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace ratslam::testing {

class PostgresServer {
 public:
  // initdb and start; Unavailable when the programs are missing (see Shared()).
  static absl::StatusOr<std::unique_ptr<PostgresServer>> Start();
  // Stops the server (immediate) and removes its folder.
  ~PostgresServer();
  PostgresServer(const PostgresServer&) = delete;
  PostgresServer& operator=(const PostgresServer&) = delete;

  // A new, empty database; its connection URI.
  absl::StatusOr<std::string> CreateDatabase();
  std::string Uri(const std::string& database) const;
  int port() const { return port_; }

  // pg_ctl stop (fast: connections are ended) and start again on the same port.
  absl::Status Stop();
  absl::Status StartAgain();

 private:
  PostgresServer() = default;
  absl::Status Run(const std::string& command) const;  // as the server's user
  std::string bindir_, dir_;
  int port_ = 0;
  int databases_ = 0;
  bool running_ = false;
};

// One server for the whole test process, started on first use; nullptr when PostgreSQL is
// not installed (the caller skips with GTEST_SKIP, or fails under CI).
PostgresServer* SharedPostgres();
// True when a PostgreSQL server can run here; otherwise records why (a failure under CI).
bool RequirePostgres();

}  // namespace ratslam::testing

#endif  // RATSLAM_TESTS_POSTGRES_SERVER_H_
