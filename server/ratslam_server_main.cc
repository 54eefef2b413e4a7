// ratslam-server: the RatSLAM map server.
//
//   ratslam-server [--config FILE] [--listen HOST:PORT] [--db PATH] [--http-listen HOST:PORT]
//
// Flags override the config file (config/server.pbtxt documents every key). A port of 0
// picks a free one; the address it listens on is printed as "listening on HOST:PORT".
// SIGTERM or SIGINT: open streams answer their queued frames and close their sessions,
// maps checkpoint, and the server exits 0.
#include <signal.h>

#include <cstdio>
#include <string>

#include "CLI/CLI.hpp"
#include "absl/strings/str_cat.h"
#include "server/server.h"
#include "spdlog/spdlog.h"
#include "storage/open_map_store.h"

namespace ratslam::server {
namespace {

int Main(int argc, char** argv) {
  CLI::App app("RatSLAM map server: stream frames, get poses, keep maps in SQLite.", "ratslam-server");
  app.set_version_flag("--version", "ratslam-server " RATSLAM_VERSION);
  std::string config_path, listen, db, http_listen, advertise;
  app.add_option("--config", config_path, "server config (protobuf text format)")->check(CLI::ExistingFile);
  app.add_option("--listen", listen, "HOST:PORT to listen on (port 0: any free port)");
  app.add_option("--db", db, "the SQLite map database (created if missing)");
  app.add_option("--http-listen", http_listen, "HOST:PORT of the web viewer (port 0: any free port; default: none)");
  app.add_option("--advertise", advertise,
                 "HOST:PORT where the other servers sharing its PostgreSQL reach this one (advertise_address)");
  CLI11_PARSE(app, argc, argv);

  ServerConfig config;
  if (!config_path.empty()) {
    absl::StatusOr<ServerConfig> loaded = LoadServerConfig(config_path);
    if (!loaded.ok()) {
      std::fprintf(stderr, "ratslam-server: %s\n", std::string(loaded.status().message()).c_str());
      return 2;
    }
    config = *loaded;
  }
  if (!listen.empty()) config.set_listen(listen);
  if (!db.empty()) config.set_db(db);
  if (!http_listen.empty()) config.set_http_listen(http_listen);
  if (!advertise.empty()) config.set_advertise_address(advertise);

  // Signals are taken by sigwait below, never by whichever thread they land on.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  absl::StatusOr<std::unique_ptr<Server>> server = Server::Start(config);
  if (!server.ok()) {
    std::fprintf(stderr, "ratslam-server: %s\n", std::string(server.status().message()).c_str());
    return 2;
  }
  spdlog::info("maps in {}; {}",
               config.store().has_postgresql()
                   ? absl::StrCat("PostgreSQL at ", storage::RedactUri(config.store().postgresql().uri()))
                   : config.db(),
               config.has_access_token_file() ? "access token required" : "no access token (trusted network only)");
  // Scripts and tests read this line for the port.
  std::printf("listening on %s\n", (*server)->address().c_str());
  if (!(*server)->viewer_url().empty()) std::printf("viewer on %s\n", (*server)->viewer_url().c_str());
  std::fflush(stdout);

  int received = 0;
  sigwait(&signals, &received);
  spdlog::info("{}: finishing open streams, then stopping", received == SIGTERM ? "SIGTERM" : "SIGINT");
  (*server)->Shutdown();
  spdlog::info("stopped; every map is committed");
  return 0;
}

}  // namespace
}  // namespace ratslam::server

int main(int argc, char** argv) { return ratslam::server::Main(argc, argv); }
