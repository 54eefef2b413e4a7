// ratslam-client: talks to a ratslam-server.
//
//   ratslam-client --server ADDR stream --map NAME [DATASET] [--mode map|localize] [--out trajectory.tum]
//   ratslam-client --server ADDR maps list | create NAME [--config FILE] | delete NAME
//                                    | export NAME FILE | import FILE [--as NAME] [--replace]
//   ratslam-client --server ADDR stats MAP
//   ratslam-client --server ADDR graph MAP [--out graph.json]
//   ratslam-client --server ADDR landmark MAP ID --out landmark.png
//   ratslam-client --server ADDR watch MAP [--events N] [--json]
//   ratslam-client --server ADDR localize --map NAME --image FILE [--previous FILE... --travelled M]
//   ratslam-client --server ADDR health | health --server-config SERVER_CONFIG
//
// DATASET is --dataset PATH with the options of `ratslam-eval run`, or the built-in
// simulated loop. Exit status: 0 done, 1 the server said no (its message is printed), 2 a
// usage or local error.
#include <unistd.h>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "CLI/CLI.hpp"
#include "absl/algorithm/container.h"
#include "absl/strings/ascii.h"
#include "absl/strings/escaping.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "cli/dataset_args.h"
#include "client/map_client.h"
#include "common/file_digest.h"
#include "common/file_util.h"
#include "common/frame_memory.h"
#include "common/mutex.h"
#include "core/adaptive_thresholds.h"
#include "core/options.h"
#include "eval/ate.h"
#include "google/protobuf/text_format.h"
#include "google/protobuf/util/json_util.h"
#include "ratslam/v1/server.pb.h"

namespace ratslam::client {
namespace {

namespace fs = std::filesystem;

using Clock = std::chrono::steady_clock;

// How this client was asked to reach the server, for the hints of Fail.
struct Reach {
  bool tls = false;
  bool token = false;
};
Reach g_reach;

// What a person can do about `status`, when this client can tell.
std::string Hint(const absl::Status& status) {
  const absl::string_view message = status.message();
  if (absl::IsUnavailable(status) && !g_reach.tls &&
      (absl::StrContains(message, "Socket closed") || absl::StrContains(message, "Connection reset") ||
       absl::StrContains(message, "handshake"))) {
    return "; if the server speaks TLS, pass --ca FILE (and --server-name NAME when the address is not the "
           "certificate's name)";
  }
  if (absl::IsUnavailable(status) && g_reach.tls && absl::StrContains(message, "andshake failed")) {
    return "; if the server speaks plaintext (no tls in its config), leave out --ca";
  }
  if (absl::IsUnauthenticated(status) && !g_reach.token) return "; pass the server's token with --token-file FILE";
  if (absl::IsPermissionDenied(status) && absl::StrContains(message, "MODE_LOCALIZATION")) {
    return "; with ratslam-client: stream --mode localize";
  }
  if (absl::IsNotFound(status) && absl::StrContains(message, "no map")) {
    return "; `ratslam-client maps list` shows the maps, `maps create NAME` makes one (or stream --create)";
  }
  return "";
}

// `code` 1: the server said no; 2: a local problem (usage, files, the dataset).
int Fail(const absl::Status& status, int code = 1) {
  std::fprintf(stderr, "ratslam-client: %s%s\n", StatusText(status).c_str(), Hint(status).c_str());
  return code;
}

struct StreamArgs {
  cli::DatasetArgs dataset;
  std::string map;
  std::string mode = "map";
  std::string align = "se2";  // how the poses meet the ground truth for the error
  std::string client_name;
  bool resume = false;
  bool create = false;
  std::string out;
  int every = 0;
  bool quiet = false;
  double realtime = 0;  // 0: as fast as the server takes frames
};

// The frame's image as raw pixels: GRAY8 for grey, BGR8 for colour (no encoding cost on
// either side).
void SetImage(const dataset::DatasetFrame& frame, v1::Image* image) {
  const cv::Mat& m = frame.image;
  const size_t row = static_cast<size_t>(m.cols) * static_cast<size_t>(m.channels());
  std::string* data = image->mutable_data();
  data->resize(row * static_cast<size_t>(m.rows));
  for (int y = 0; y < m.rows; ++y) std::memcpy(data->data() + row * static_cast<size_t>(y), m.ptr(y), row);
  image->set_encoding(m.channels() == 1 ? v1::Image::ENCODING_GRAY8 : v1::Image::ENCODING_BGR8);
  image->set_width(static_cast<uint32_t>(m.cols));
  image->set_height(static_cast<uint32_t>(m.rows));
}

int Stream(MapClient& client, const StreamArgs& args) {
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> dataset = cli::OpenDatasetFromArgs(args.dataset);
  if (!dataset.ok()) return Fail(dataset.status(), 2);
  dataset::Dataset& data = **dataset;
  v1::OpenSession open;
  open.set_map(args.map);
  open.set_mode(args.mode == "localize" ? v1::OpenSession::MODE_LOCALIZATION : v1::OpenSession::MODE_MAPPING);
  open.set_client_name(args.client_name.empty() ? absl::StrCat("ratslam-client@", getpid()) : args.client_name);
  open.set_resume(args.resume);
  open.set_create_if_missing(args.create);
  absl::StatusOr<std::unique_ptr<Session>> session = client.OpenSession(open);
  if (!session.ok()) return Fail(session.status());
  const v1::SessionOpened& opened = (*session)->opened();
  const std::string resumed =
      opened.resumed_from() ? absl::StrFormat(", resuming session %d", opened.resumed_from()) : std::string();
  std::printf("session %llu on map '%s' (%s): %llu landmarks, %llu experiences%s\n",
              static_cast<unsigned long long>(opened.session_id()), args.map.c_str(), args.mode.c_str(),
              static_cast<unsigned long long>(opened.landmarks()),
              static_cast<unsigned long long>(opened.experiences()), resumed.c_str());
  std::printf("streaming %s\n", data.description().c_str());

  // Frames go out on their own thread, so that several are in flight (the server bounds
  // how many, and pushes back through flow control).
  const size_t total = data.size();
  // What the receiver needs of each frame sent. The sender fills an entry before sending
  // the frame, the receiver reads it after the frame's reply; only the lock orders the
  // two in C++'s memory model (the round trip through the server does not).
  struct SentFrame {
    Clock::time_point at;
    double timestamp = 0;
    std::optional<Pose2D> truth;
  };
  std::vector<SentFrame> sent(total);
  Mutex sent_mu;
  std::atomic<bool> send_failed{false};
  absl::Status read_error;
  std::thread sender([&] {
    dataset::DatasetFrame frame;
    v1::Frame out;
    const auto begin = Clock::now();
    double first_timestamp = 0;
    for (size_t i = 0; i < total; ++i) {
      if (absl::Status s = data.Read(i, &frame); !s.ok()) {
        read_error = s;
        break;
      }
      if (i == 0) first_timestamp = frame.timestamp;
      // --realtime: each frame waits for its timestamp (scaled), as a robot's camera would.
      if (args.realtime > 0) {
        std::this_thread::sleep_until(begin + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(
                                                  (frame.timestamp - first_timestamp) / args.realtime)));
      }
      out.Clear();
      out.set_seq(i);
      out.set_timestamp(frame.timestamp);
      SetImage(frame, out.mutable_image());
      if (frame.odometry) {
        out.mutable_odometry()->set_v_trans(frame.odometry->v_trans);
        out.mutable_odometry()->set_v_rot(frame.odometry->v_rot);
      }
      {
        MutexLock lock(&sent_mu);
        sent[i] = {Clock::now(), frame.timestamp, frame.truth};
      }
      if (!(*session)->Send(&out)) {
        send_failed = true;
        break;
      }
    }
    (*session)->CloseSend();
  });

  std::ofstream tum;
  if (!args.out.empty()) {
    tum.open(args.out);
    tum << "# timestamp x y z qx qy qz qw (ratslam-client, experience-map frame)\n";
  }
  const auto start = Clock::now();
  v1::PoseUpdate pose;
  size_t received = 0, created = 0, matched = 0, none = 0, loops = 0;
  size_t localised = 0, tentative = 0, lost = 0, relocalised = 0;
  bool header_printed = false;
  std::vector<double> latency_ms;
  std::vector<Pose2D> est, gt;
  const bool tty = isatty(STDERR_FILENO);
  while ((*session)->Receive(&pose)) {
    const size_t i = static_cast<size_t>(pose.seq());
    SentFrame what_was_sent;
    if (i < total) {
      {
        MutexLock lock(&sent_mu);
        what_was_sent = sent[i];
      }
      latency_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - what_was_sent.at).count());
    }
    ++received;
    switch (pose.landmark().kind()) {
      case v1::LandmarkEvent::KIND_CREATED:
        ++created;
        break;
      case v1::LandmarkEvent::KIND_MATCHED:
        ++matched;
        break;
      default:
        ++none;
        break;
    }
    loops += pose.loop_closure();
    localised += pose.localisation() == v1::LOCALISATION_LOCALISED;
    tentative += pose.localisation() == v1::LOCALISATION_TENTATIVE;
    lost += pose.localisation() == v1::LOCALISATION_LOST;
    relocalised += pose.relocalised();
    const Pose2D p{pose.pose().x(), pose.pose().y(), pose.pose().theta()};
    if (tum.is_open() && i < total) {
      tum << absl::StrFormat("%.6f %.6f %.6f 0 0 0 %.9f %.9f\n", what_was_sent.timestamp, p.x, p.y,
                             std::sin(p.theta / 2), std::cos(p.theta / 2));
    }
    if (i < total && what_was_sent.truth) {
      gt.push_back(*what_was_sent.truth);
      est.push_back(p);
    }
    if (args.every > 0 && i % static_cast<size_t>(args.every) == 0) {
      if (!header_printed) {
        // NONE: the frame neither matched nor made a landmark; the id is the nearest one.
        std::printf("%7s %9s %9s %7s  %-8s %6s  %s\n", "frame", "x (m)", "y (m)", "theta", "landmark", "id",
                    "experience (NONE: the nearest landmark's id)");
        header_printed = true;
      }
      std::printf("%7zu %9.3f %9.3f %7.3f  %-8s %6lld  exp %lld%s", i, p.x, p.y, p.theta,
                  v1::LandmarkEvent::Kind_Name(pose.landmark().kind()).c_str() + 5,
                  static_cast<long long>(pose.landmark().id()),
                  pose.has_experience_id() ? static_cast<long long>(pose.experience_id()) : -1LL,
                  pose.loop_closure() ? "  loop closure" : "");
      if (pose.localisation() != v1::LOCALISATION_UNSPECIFIED) {
        std::printf("  %s %.2f at place %lld%s", v1::Localisation_Name(pose.localisation()).c_str() + 13,
                    pose.confidence(), pose.has_place_id() ? static_cast<long long>(pose.place_id()) : -1LL,
                    pose.relocalised() ? ", moved there" : "");
      }
      std::printf("\n");
    } else if (!args.quiet && args.every == 0 && (received % 50 == 0 || received == total)) {
      const double fps = static_cast<double>(received) / std::chrono::duration<double>(Clock::now() - start).count();
      std::fprintf(stderr, tty ? "\r%zu/%zu frames, %.0f frames/s" : "%zu/%zu frames, %.0f frames/s\n", received, total,
                   fps);
      if (tty && received == total) std::fprintf(stderr, "\n");
    }
  }
  sender.join();
  const absl::Status status = (*session)->Finish();
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  std::sort(latency_ms.begin(), latency_ms.end());
  auto percentile = [&](double q) {
    return latency_ms.empty() ? 0.0
                              : latency_ms[std::min(latency_ms.size() - 1, static_cast<size_t>(q * latency_ms.size()))];
  };
  std::printf("\nsummary\n");
  std::printf("  frames          %zu of %zu answered, %.0f frames/s; reply latency p50 %.2f ms, p99 %.2f ms\n",
              received, total, static_cast<double>(received) / std::max(seconds, 1e-9), percentile(0.5),
              percentile(0.99));
  if (args.mode == "localize") {
    // A localisation session changes nothing: a move to a known experience is where the
    // robot was placed, not a loop the map closed.
    std::printf("  landmarks       %zu matched, %zu frames with none; %zu moves to a known experience\n", matched, none,
                loops);
    if (localised + tentative + lost > 0) {
      std::printf(
          "  places          localised on %zu frames, tentative on %zu, lost on %zu; moved to a place %zu times\n",
          localised, tentative, lost, relocalised);
    } else {
      std::printf(
          "  places          none: the map has no place index (mapped before places existed, or with "
          "place_recognition.enabled false); "
          "localised by its landmarks alone\n");
    }
  } else {
    std::printf("  landmarks       %zu created, %zu matched, %zu frames with none; %zu loop closures\n", created,
                matched, none, loops);
  }
  if (!gt.empty() && !data.truth_is_position()) {
    std::printf("  position error  none: this dataset's truth is each frame's place along the route, not a position\n");
  } else if (gt.size() >= 3) {
    const eval::Alignment alignment = args.align == "sim3"   ? eval::Alignment::kSim3
                                      : args.align == "none" ? eval::Alignment::kNone
                                                             : eval::Alignment::kSe3;
    // Visual odometry (the dataset has none of its own) knows no scale: say how to allow for it.
    const char* how = args.align == "sim3"      ? "Sim(2) aligned: rotation, translation and scale"
                      : args.align == "none"    ? "not aligned"
                      : data.odometry().empty() ? "SE(2) aligned; --align sim3 for visual odometry's unknown scale"
                                                : "SE(2) aligned";
    absl::StatusOr<eval::AteResult> ate = eval::ComputePlanarAte(gt, est, alignment);
    if (ate.ok()) {
      std::printf("  position error  rmse %.3f m, mean %.3f, median %.3f, max %.3f (%s, %zu poses)\n", ate->rmse,
                  ate->mean, ate->median, ate->max, how, ate->n);
    }
  }
  absl::StatusOr<v1::MapStats> stats = client.GetMapStats(args.map);
  if (stats.ok()) {
    std::printf("  map '%s'       %llu landmarks, %llu experiences, %llu links, %llu places, %llu bytes on disk\n",
                args.map.c_str(), static_cast<unsigned long long>(stats->landmarks()),
                static_cast<unsigned long long>(stats->experiences()), static_cast<unsigned long long>(stats->links()),
                static_cast<unsigned long long>(stats->places()),
                static_cast<unsigned long long>(stats->bytes_on_disk()));
  }
  if (!args.out.empty()) std::printf("  trajectory      %s (TUM format)\n", args.out.c_str());
  if (!read_error.ok()) return Fail(read_error, 2);
  if (!status.ok()) return Fail(status);
  return 0;
}

void PrintStats(const std::string& map, const v1::MapStats& s) {
  std::printf("map %s\n", map.c_str());
  std::printf("  landmarks       %llu (%llu bytes)\n", static_cast<unsigned long long>(s.landmarks()),
              static_cast<unsigned long long>(s.template_bytes()));
  std::printf("  thresholds      %s\n",
              DescribeThresholds({.recognize = s.recognize_threshold(), .create = s.create_threshold()},
                                 s.adaptive_thresholds(), s.threshold_samples())
                  .c_str());
  std::printf("  experiences     %llu, links %llu (%llu bytes)\n", static_cast<unsigned long long>(s.experiences()),
              static_cast<unsigned long long>(s.links()), static_cast<unsigned long long>(s.graph_bytes()));
  std::printf("  sessions        %llu, %llu open\n", static_cast<unsigned long long>(s.sessions()),
              static_cast<unsigned long long>(s.open_sessions()));
  std::printf("  on disk         %llu bytes (database %llu)\n", static_cast<unsigned long long>(s.bytes_on_disk()),
              static_cast<unsigned long long>(s.database_bytes()));
  std::printf("  last update     %s\n", s.last_update().c_str());
}

// One line for a watch event: what changed, and where each streaming session is.
std::string DescribeEvent(const v1::MapEvent& event) {
  std::string line = absl::StrFormat("v%llu", static_cast<unsigned long long>(event.map_version()));
  if (event.resync()) absl::StrAppend(&line, " resync (fetch the graph)");
  for (const auto& [n, what] : {std::pair{event.new_experiences_size(), "experiences"},
                                {event.new_links_size(), "links"},
                                {event.new_landmarks_size(), "landmarks"},
                                {event.moved_ids_size(), "moved"}}) {
    if (n > 0)
      absl::StrAppend(&line, absl::StrFormat(" %s%d %s", std::string_view(what) == "moved" ? "" : "+", n, what));
  }
  for (const v1::SessionChange& c : event.session_changes()) {
    absl::StrAppend(&line, absl::StrFormat(" | session %llu (%s) %s", static_cast<unsigned long long>(c.session_id()),
                                           c.client_name(), c.opened() ? "opened" : "ended"));
  }
  for (const v1::SessionPose& p : event.sessions()) {
    absl::StrAppend(&line, absl::StrFormat(" | %s at (%.2f, %.2f, %.2f)", p.client_name(), p.pose().x(), p.pose().y(),
                                           p.pose().theta()));
    if (p.has_experience_id()) absl::StrAppend(&line, " exp ", p.experience_id());
    if (p.loop_closure()) absl::StrAppend(&line, " LOOP CLOSURE");
  }
  if (event.has_stats()) {
    const v1::MapStats& s = event.stats();
    absl::StrAppend(&line, absl::StrFormat(" | map %llu landmarks, %llu experiences, %llu links",
                                           static_cast<unsigned long long>(s.landmarks()),
                                           static_cast<unsigned long long>(s.experiences()),
                                           static_cast<unsigned long long>(s.links())));
  }
  return line;
}

int WatchMap(MapClient& client, const std::string& map, uint64_t max_events, bool json) {
  absl::StatusOr<std::unique_ptr<Watch>> watch = client.WatchMap(map);
  if (!watch.ok()) return Fail(watch.status());
  v1::MapEvent event;
  uint64_t events = 0;
  google::protobuf::util::JsonPrintOptions print;
  print.always_print_primitive_fields = true;  // an id or a count of 0 is written, not left out
  while ((max_events == 0 || events < max_events) && (*watch)->Next(&event)) {
    ++events;
    if (json) {
      std::string line;
      (void)google::protobuf::util::MessageToJsonString(event, &line, print);
      std::printf("%s\n", line.c_str());
    } else {
      std::printf("%s\n", DescribeEvent(event).c_str());
    }
    std::fflush(stdout);
  }
  if (max_events != 0 && events == max_events) return 0;
  if (absl::Status s = (*watch)->Finish(); !s.ok()) return Fail(s);
  return 0;
}

// `health --server-config FILE`: the address and credentials that reach the server this
// config describes from its own host (its container, in the Docker image): its listen
// port on loopback (on the listen host itself when that is one address, not every
// interface), over TLS when the config has tls. The certificate is not checked: the
// probe sends nothing secret and only asks whether the server serves, and the health
// service needs no token.
absl::Status ReachServerOfConfig(const std::string& path, std::string* server, ClientOptions* options) {
  absl::StatusOr<std::string> text = ReadFileToString(path);
  if (!text.ok()) return text.status();
  v1::ServerConfig config;
  if (absl::Status s = ParseTextStrict(*text, path, &config); !s.ok()) return s;
  const std::string& listen = config.listen();
  const size_t colon = listen.rfind(':');
  std::string host = colon == std::string::npos ? "" : listen.substr(0, colon);
  const std::string port = colon == std::string::npos ? "" : listen.substr(colon + 1);
  if (host.empty() || port.empty() || !absl::c_all_of(port, absl::ascii_isdigit)) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": listen must be HOST:PORT, not '", listen, "'"));
  }
  if (port == "0") {
    return absl::InvalidArgumentError(absl::StrCat(path, ": listen picks a free port (0); give --server instead"));
  }
  if (host == "0.0.0.0") host = "127.0.0.1";
  if (host == "[::]" || host == "::") host = "[::1]";
  *server = absl::StrCat(host, ":", port);
  options->tls_without_verification = config.tls().has_cert_file();
  return absl::OkStatus();
}

// How to reach the server, as the global options say.
struct ConnectArgs {
  std::string server = "127.0.0.1:50051";
  std::string token_file;
  std::string server_config;  // health --server-config: in place of --server, --ca and --server-name
  ClientOptions options;
};

// The options of every subcommand but stream; one subcommand runs, so they share a map's
// name and an output path.
struct CommandArgs {
  std::string name, file, config, as_name, out_path;
  bool replace = false;
  bool force = false;
  uint64_t landmark_id = 0;
  uint32_t scale = 0;
  uint64_t max_events = 0;
  bool watch_json = false;
  std::string image_path;
  std::vector<std::string> previous_paths;
  std::vector<double> travelled;
  uint32_t candidates = 0;
};

// The subcommands, to tell which one was given.
struct Commands {
  CLI::App* stream = nullptr;
  CLI::App* list = nullptr;
  CLI::App* create = nullptr;
  CLI::App* remove = nullptr;
  CLI::App* exports = nullptr;
  CLI::App* imports = nullptr;
  CLI::App* stats = nullptr;
  CLI::App* graph = nullptr;
  CLI::App* landmark = nullptr;
  CLI::App* watch = nullptr;
  CLI::App* localize = nullptr;
  CLI::App* health = nullptr;
  CLI::App* metrics = nullptr;
};

void AddConnectOptions(CLI::App& app, ConnectArgs& connect) {
  app.add_option("--server", connect.server, "the server, HOST:PORT (or gRPC's ipv4:A,B list)")->capture_default_str();
  app.add_option("--token-file", connect.token_file, "a file holding the server's access token")
      ->check(CLI::ExistingFile);
  app.add_option("--ca", connect.options.tls_ca_file, "TLS: the CA certificate (PEM) to verify the server with")
      ->check(CLI::ExistingFile);
  app.add_option("--server-name", connect.options.tls_server_name, "TLS: the name in the server's certificate");
}

CLI::App* AddStreamCommand(CLI::App& app, StreamArgs& stream) {
  CLI::App* stream_cmd = app.add_subcommand("stream", "stream a dataset to a map and print the poses that come back");
  stream_cmd->add_option("--map,map", stream.map, "the map's name")->required();
  cli::AddDatasetOptions(stream_cmd, stream.dataset);
  stream_cmd->add_option("--mode", stream.mode, "map (add to the map) or localize (read it only)")
      ->check(CLI::IsMember({"map", "localize"}));
  stream_cmd->add_option("--client", stream.client_name, "the client name sessions are kept under");
  stream_cmd->add_flag("--resume", stream.resume, "continue this client's last session on the map");
  stream_cmd->add_flag("--create", stream.create, "create the map (server defaults) if it does not exist");
  stream_cmd->add_option("--out", stream.out, "write the poses as a TUM trajectory");
  stream_cmd->add_option("--every", stream.every, "print every Nth pose (0: progress only)")
      ->check(CLI::NonNegativeNumber);
  stream_cmd->add_flag("--quiet", stream.quiet, "no progress output");
  stream_cmd
      ->add_option("--align", stream.align,
                   "how the poses are aligned to the ground truth for the position error: se2 (rotation and "
                   "translation), sim3 (and scale: for visual odometry) or none")
      ->check(CLI::IsMember({"se2", "sim3", "none"}))
      ->capture_default_str();
  stream_cmd
      ->add_option("--realtime", stream.realtime,
                   "send frames at their timestamps' pace, this many times faster (1: real time; 0: as fast as "
                   "the server takes them)")
      ->check(CLI::NonNegativeNumber);
  return stream_cmd;
}

void AddMapsCommands(CLI::App& app, CommandArgs& args, Commands& commands) {
  CLI::App* maps_cmd = app.add_subcommand("maps", "list, create, delete, export or import maps");
  maps_cmd->require_subcommand(1);
  commands.list = maps_cmd->add_subcommand("list", "the server's maps");
  CLI::App* create_cmd = commands.create = maps_cmd->add_subcommand("create", "a new map");
  create_cmd->add_option("--map,name", args.name, "the new map's name")->required();
  create_cmd
      ->add_option("--config", args.config, "its options (protobuf text or OpenRatSLAM INI); default: the server's")
      ->check(CLI::ExistingFile);
  CLI::App* delete_cmd = commands.remove = maps_cmd->add_subcommand("delete", "delete a map");
  delete_cmd->add_option("--map,name", args.name, "the map's name")->required();
  CLI::App* export_cmd = commands.exports = maps_cmd->add_subcommand("export", "download a map as a map database file");
  export_cmd->add_option("--map,name", args.name, "the map's name")->required();
  export_cmd->add_option("file", args.file, "the map database file to write (its digest goes to FILE.sha256)")
      ->required();
  export_cmd->add_flag("--force", args.force, "write over FILE (and FILE.sha256) if they exist");
  CLI::App* import_cmd = commands.imports = maps_cmd->add_subcommand("import", "upload a map database file");
  import_cmd->add_option("file", args.file, "a map database file (an export, or ratslam-eval run --db)")
      ->required()
      ->check(CLI::ExistingFile);
  import_cmd->add_option("--as", args.as_name, "the name it gets on the server");
  import_cmd->add_flag("--replace", args.replace, "replace a map of that name");
}

// stats, graph, landmark and watch: what one map holds.
void AddMapReadCommands(CLI::App& app, CommandArgs& args, Commands& commands) {
  CLI::App* stats_cmd = commands.stats = app.add_subcommand("stats", "a map's size");
  stats_cmd->add_option("--map,map", args.name, "the map's name")->required();
  CLI::App* graph_cmd = commands.graph =
      app.add_subcommand("graph", "a map's experiences, links and landmarks, as JSON");
  graph_cmd->add_option("--map,map", args.name, "the map's name")->required();
  graph_cmd->add_option("--out", args.out_path, "write the JSON here (default: print it)");
  CLI::App* landmark_cmd = commands.landmark =
      app.add_subcommand("landmark", "one landmark's template as a PNG, and its statistics");
  landmark_cmd->add_option("--map,map", args.name, "the map's name")->required();
  landmark_cmd->add_option("id", args.landmark_id, "the landmark's id (from stream, graph or localize)")->required();
  landmark_cmd->add_option("--out", args.out_path, "the PNG file to write")->required();
  landmark_cmd->add_option("--scale", args.scale, "pixels per template cell (0: at least 240 pixels wide)")
      ->check(CLI::Range(0, 32));
  CLI::App* watch_cmd = commands.watch =
      app.add_subcommand("watch", "print a map's changes as they happen, until interrupted");
  watch_cmd->add_option("--map,map", args.name, "the map's name")->required();
  watch_cmd->add_option("--events", args.max_events, "stop after this many events (0: never)");
  watch_cmd->add_flag("--json", args.watch_json, "one JSON object per event (protobuf's JSON form)");
}

CLI::App* AddLocalizeCommand(CLI::App& app, CommandArgs& args) {
  CLI::App* localize_cmd = app.add_subcommand(
      "localize", "which places one image (or the last few frames) shows, ranked, and which landmark it matches");
  localize_cmd->add_option("--map,map", args.name, "the map's name")->required();
  localize_cmd
      ->add_option("--previous", args.previous_paths,
                   "the frames before the image, oldest first (PNG or JPEG): a sequence is recognised far more surely "
                   "than one image")
      ->check(CLI::ExistingFile);
  localize_cmd->add_option(
      "--travelled", args.travelled,
      "metres travelled from each previous frame to the next (one value: the same for every step)");
  localize_cmd->add_option("--candidates", args.candidates, "how many ranked places to print (0: the server's 5)")
      ->check(CLI::Range(0, 50));
  localize_cmd->add_option("--image", args.image_path, "a PNG or JPEG file")->required()->check(CLI::ExistingFile);
  return localize_cmd;
}

CLI::App* AddHealthCommand(CLI::App& app, ConnectArgs& connect) {
  CLI::App* health_cmd = app.add_subcommand("health", "exit 0 when the server is serving");
  health_cmd
      ->add_option("--server-config", connect.server_config,
                   "ask the server this config file describes, from its own host: its listen port on loopback, "
                   "TLS (the certificate unchecked) when it has tls; in place of --server, --ca and --server-name")
      ->check(CLI::ExistingFile);
  return health_cmd;
}

// The client the options ask for; also what Fail's hints know of how it reaches the server.
absl::StatusOr<std::unique_ptr<MapClient>> ConnectAsAsked(ConnectArgs& connect) {
  ClientOptions& options = connect.options;
  if (!connect.server_config.empty()) {
    if (absl::Status s = ReachServerOfConfig(connect.server_config, &connect.server, &options); !s.ok()) return s;
  }
  if (!connect.token_file.empty()) {
    absl::StatusOr<std::string> token = ReadFileToString(connect.token_file);
    if (!token.ok()) return token.status();
    options.access_token = std::string(absl::StripTrailingAsciiWhitespace(*token));
  }
  g_reach.tls = !options.tls_ca_file.empty() || options.tls_without_verification;
  g_reach.token = !options.access_token.empty();
  return MapClient::Connect(connect.server, options);
}

int ListMaps(MapClient& client) {
  absl::StatusOr<std::vector<v1::MapInfo>> maps = client.ListMaps();
  if (!maps.ok()) return Fail(maps.status());
  if (maps->empty()) std::printf("no maps\n");
  for (const v1::MapInfo& m : *maps) {
    std::printf("%-24s created %s, updated %s, %llu sessions open%s\n", m.name().c_str(), m.created_at().c_str(),
                m.updated_at().c_str(), static_cast<unsigned long long>(m.open_session_count()),
                m.writer_address().empty() ? "" : absl::StrCat(", written by ", m.writer_address()).c_str());
  }
  return 0;
}

int CreateMap(MapClient& client, const std::string& name, const std::string& config) {
  RatSlamOptions map_options;
  if (!config.empty()) {
    absl::StatusOr<RatSlamOptions> loaded = LoadOptionsFile(config);
    if (!loaded.ok()) return Fail(loaded.status(), 2);
    map_options = *loaded;
  }
  absl::StatusOr<v1::MapInfo> info = client.CreateMap(name, map_options);
  if (!info.ok()) return Fail(info.status());
  std::printf("created map '%s'\n", info->name().c_str());
  return 0;
}

int DeleteMap(MapClient& client, const std::string& name) {
  if (absl::Status s = client.DeleteMap(name); !s.ok()) return Fail(s);
  std::printf("deleted map '%s'\n", name.c_str());
  return 0;
}

int ExportMap(MapClient& client, const std::string& name, const std::string& file, bool force) {
  // Asked before the download: a file in the way is found before the map is fetched.
  for (const std::string& path : {file, file + ".sha256"}) {
    std::error_code ec;
    if (!force && fs::exists(path, ec)) {
      return Fail(absl::AlreadyExistsError(absl::StrCat(path,
                                                        " exists; export writes no file over another (pass "
                                                        "--force to replace it)")),
                  2);
    }
  }
  if (const fs::path folder = fs::path(file).parent_path(); !folder.empty()) {
    std::error_code ec;
    if (!fs::is_directory(folder, ec)) {
      return Fail(absl::NotFoundError(absl::StrCat("the folder ", folder.string(), " does not exist; make it first")),
                  2);
    }
  }
  std::string sha256;
  absl::StatusOr<std::string> bytes = client.ExportMap(name, &sha256);
  if (!bytes.ok()) return Fail(bytes.status());
  if (absl::Status s = WriteFileAtomically(file, *bytes, force); !s.ok()) {
    return Fail(absl::IsAlreadyExists(s) ? absl::AlreadyExistsError(absl::StrCat(s.message(),
                                                                                 "; pass --force to "
                                                                                 "replace it"))
                                         : s,
                2);
  }
  // Beside it, its digest as sha256sum writes one: an import checks the file against it.
  if (!sha256.empty()) {
    const std::string line = absl::StrCat(Hex(sha256), "  ", fs::path(file).filename().string(), "\n");
    if (absl::Status s = WriteFileAtomically(file + ".sha256", line, force); !s.ok()) return Fail(s, 2);
  }
  std::printf("exported map '%s' to %s (%zu bytes; SHA-256 in %s.sha256)\n", name.c_str(), file.c_str(), bytes->size(),
              file.c_str());
  return 0;
}

int ImportMap(MapClient& client, const std::string& file, const std::string& as_name, bool replace) {
  absl::StatusOr<std::string> bytes = ReadFileToString(file);
  if (!bytes.ok()) return Fail(bytes.status(), 2);
  // The digest its export wrote, when it is there.
  std::string sha256;
  if (absl::StatusOr<std::string> line = ReadFileToString(file + ".sha256"); line.ok()) {
    const std::string hex = line->substr(0, line->find_first_of(" \n"));
    if (hex.size() != 2 * Sha256::kBytes || !absl::c_all_of(hex, absl::ascii_isxdigit)) {
      return Fail(absl::InvalidArgumentError(absl::StrCat(file, ".sha256 does not hold a SHA-256")), 2);
    }
    sha256 = absl::HexStringToBytes(hex);
  }
  absl::StatusOr<v1::MapInfo> info = client.ImportMap(*bytes, as_name, replace, sha256);
  if (!info.ok()) return Fail(info.status());
  std::printf("imported map '%s'%s\n", info->name().c_str(),
              sha256.empty() ? "" : absl::StrCat(" (checked against ", file, ".sha256)").c_str());
  return 0;
}

int ShowStats(MapClient& client, const std::string& name) {
  absl::StatusOr<v1::MapStats> stats = client.GetMapStats(name);
  if (!stats.ok()) return Fail(stats.status());
  PrintStats(name, *stats);
  return 0;
}

int ShowGraph(MapClient& client, const std::string& name, const std::string& out_path) {
  absl::StatusOr<v1::MapGraph> graph = client.GetMapGraph(name);
  if (!graph.ok()) return Fail(graph.status());
  std::string json;
  google::protobuf::util::JsonPrintOptions print;
  print.add_whitespace = out_path.empty();
  // Experience 0 and landmark 0 keep their ids, as the viewer's JSON API writes them.
  print.always_print_primitive_fields = true;
  if (const auto s = google::protobuf::util::MessageToJsonString(*graph, &json, print); !s.ok()) {
    return Fail(absl::InternalError(absl::StrCat("writing the graph as JSON: ", s.ToString())), 2);
  }
  if (out_path.empty()) {
    std::printf("%s\n", json.c_str());
    return 0;
  }
  if (absl::Status s = WriteStringToFile(out_path, json + "\n"); !s.ok()) return Fail(s, 2);
  std::printf("map '%s': %llu experiences, %llu links, %llu landmarks written to %s\n", name.c_str(),
              static_cast<unsigned long long>(graph->total_experiences()),
              static_cast<unsigned long long>(graph->total_links()),
              static_cast<unsigned long long>(graph->total_landmarks()), out_path.c_str());
  return 0;
}

void PrintExperiences(const google::protobuf::RepeatedPtrField<v1::LocalizedExperience>& experiences) {
  for (const v1::LocalizedExperience& e : experiences) {
    std::printf("  experience %llu at (%.3f, %.3f, %.3f)\n", static_cast<unsigned long long>(e.experience_id()),
                e.pose().x(), e.pose().y(), e.pose().theta());
  }
}

int SaveLandmark(MapClient& client, const CommandArgs& args) {
  absl::StatusOr<v1::Landmark> landmark = client.GetLandmark(args.name, args.landmark_id, args.scale);
  if (!landmark.ok()) return Fail(landmark.status());
  if (absl::Status s = WriteStringToFile(args.out_path, landmark->png()); !s.ok()) return Fail(s, 2);
  std::printf("landmark %llu of map '%s': %ux%u cells (scale %u) written to %s; %llu experiences, mean %.3f\n",
              static_cast<unsigned long long>(args.landmark_id), args.name.c_str(), landmark->width(),
              landmark->height(), landmark->scale(), args.out_path.c_str(),
              static_cast<unsigned long long>(landmark->landmark().experiences()),
              landmark->landmark().mean_intensity());
  PrintExperiences(landmark->experience_poses());
  return 0;
}

// The frames before the image, as Localize takes them, each with the distance travelled
// from it to the next.
absl::StatusOr<std::vector<v1::SequenceFrame>> PreviousFrames(const CommandArgs& args) {
  if (!args.previous_paths.empty() && args.travelled.size() != 1 &&
      args.travelled.size() != args.previous_paths.size()) {
    return absl::InvalidArgumentError(absl::StrCat("--travelled: give one distance for every step, or ",
                                                   args.previous_paths.size(), " (one per previous frame); got ",
                                                   args.travelled.size()));
  }
  std::vector<v1::SequenceFrame> previous;
  for (size_t i = 0; i < args.previous_paths.size(); ++i) {
    absl::StatusOr<std::string> frame_bytes = ReadFileToString(args.previous_paths[i]);
    if (!frame_bytes.ok()) return frame_bytes.status();
    v1::SequenceFrame& frame = previous.emplace_back();
    frame.mutable_image()->set_encoding(v1::Image::ENCODING_PNG_OR_JPEG);
    frame.mutable_image()->set_data(*frame_bytes);
    frame.set_travelled_m(args.travelled.size() == 1 ? args.travelled[0] : args.travelled[i]);
  }
  return previous;
}

void PrintPlaces(const v1::LocalizeResponse& found) {
  if (found.localisation() == v1::LOCALISATION_UNSPECIFIED) {
    std::printf(
        "places: none (the map has no place index; the landmarks answer "
        "alone)\n");
    return;
  }
  std::printf("places: %s, confidence %.2f, from %u frame%s\n",
              v1::Localisation_Name(found.localisation()).c_str() + 13, found.confidence(), found.sequence_frames(),
              found.sequence_frames() == 1 ? "" : "s");
  std::printf("  %4s %8s %10s %9s %9s %7s %8s\n", "rank", "place", "experience", "x (m)", "y (m)", "theta", "score");
  int rank = 0;
  for (const v1::PlaceCandidate& c : found.candidates()) {
    std::printf("  %4d %8llu %10llu %9.3f %9.3f %7.3f %8.3f\n", ++rank, static_cast<unsigned long long>(c.place_id()),
                static_cast<unsigned long long>(c.experience_id()), c.pose().x(), c.pose().y(), c.pose().theta(),
                c.score());
  }
  if (found.sequence_frames() < 10 && found.localisation() != v1::LOCALISATION_LOCALISED) {
    std::fputs(found.sequence_frames() <= 1
                   ? "  (one image is rarely enough to be sure: give the frames before it with --previous)\n"
                   : "  (a few frames are rarely enough to be sure: give ten or more with --previous)\n",
               stdout);
  }
}

void PrintLandmarkMatch(const v1::LocalizeResponse& found) {
  std::printf("landmarks: ");
  std::printf("%s", v1::LocalizeResponse::Status_Name(found.status()).c_str() + 7);
  if (found.status() != v1::LocalizeResponse::STATUS_NOT_FOUND) {
    std::printf(": landmark %llu at distance %.4f", static_cast<unsigned long long>(found.landmark_id()),
                found.distance());
  }
  if (found.status() == v1::LocalizeResponse::STATUS_AMBIGUOUS) {
    std::printf("; landmark %lld of another place at %.4f", static_cast<long long>(found.rival_landmark_id()),
                found.rival_distance());
  }
  std::printf("\n");
  PrintExperiences(found.experiences());
}

int Localize(MapClient& client, const CommandArgs& args) {
  absl::StatusOr<std::string> bytes = ReadFileToString(args.image_path);
  if (!bytes.ok()) return Fail(bytes.status());
  v1::Image image;
  image.set_encoding(v1::Image::ENCODING_PNG_OR_JPEG);
  image.set_data(*bytes);
  absl::StatusOr<std::vector<v1::SequenceFrame>> previous = PreviousFrames(args);
  if (!previous.ok()) return Fail(previous.status());
  absl::StatusOr<v1::LocalizeResponse> found = client.Localize(args.name, image, *previous, args.candidates);
  if (!found.ok()) return Fail(found.status());
  PrintPlaces(*found);
  PrintLandmarkMatch(*found);
  return 0;
}

int Health(MapClient& client) {
  absl::StatusOr<bool> healthy = client.Healthy();
  if (!healthy.ok()) return Fail(healthy.status());
  std::printf("%s\n", *healthy ? "SERVING" : "NOT_SERVING");
  return *healthy ? 0 : 1;
}

int ShowMetrics(MapClient& client) {
  absl::StatusOr<std::string> text = client.GetMetrics();
  if (!text.ok()) return Fail(text.status());
  std::fwrite(text->data(), 1, text->size(), stdout);
  return 0;
}

// The subcommand given, run.
int Run(MapClient& client, const Commands& commands, const StreamArgs& stream, const CommandArgs& args) {
  if (commands.stream->parsed()) return Stream(client, stream);
  if (commands.list->parsed()) return ListMaps(client);
  if (commands.create->parsed()) return CreateMap(client, args.name, args.config);
  if (commands.remove->parsed()) return DeleteMap(client, args.name);
  if (commands.exports->parsed()) return ExportMap(client, args.name, args.file, args.force);
  if (commands.imports->parsed()) return ImportMap(client, args.file, args.as_name, args.replace);
  if (commands.stats->parsed()) return ShowStats(client, args.name);
  if (commands.graph->parsed()) return ShowGraph(client, args.name, args.out_path);
  if (commands.watch->parsed()) return WatchMap(client, args.name, args.max_events, args.watch_json);
  if (commands.landmark->parsed()) return SaveLandmark(client, args);
  if (commands.localize->parsed()) return Localize(client, args);
  if (commands.health->parsed()) return Health(client);
  if (commands.metrics->parsed()) return ShowMetrics(client);
  return 2;
}

int Main(int argc, char** argv) {
  CLI::App app("Client of the RatSLAM map server.", "ratslam-client");
  app.set_version_flag("--version", "ratslam-client " RATSLAM_VERSION);
  app.require_subcommand(1);
  ConnectArgs connect;
  StreamArgs stream;
  CommandArgs args;
  Commands commands;
  AddConnectOptions(app, connect);
  commands.stream = AddStreamCommand(app, stream);
  AddMapsCommands(app, args, commands);
  AddMapReadCommands(app, args, commands);
  commands.localize = AddLocalizeCommand(app, args);
  commands.health = AddHealthCommand(app, connect);
  commands.metrics = app.add_subcommand(
      "metrics", "the server's metrics in Prometheus's text format (docs/operations.md; any token will do)");
  CLI11_PARSE(app, argc, argv);

  absl::StatusOr<std::unique_ptr<MapClient>> client = ConnectAsAsked(connect);
  if (!client.ok()) return Fail(client.status(), 2);
  return Run(**client, commands, stream, args);
}

}  // namespace
}  // namespace ratslam::client

int main(int argc, char** argv) {
  ratslam::KeepFrameMemory();
  return ratslam::client::Main(argc, argv);
}
