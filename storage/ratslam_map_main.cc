// ratslam-map: inspects and maintains a map database: a SQLite file, or PostgreSQL when
// --db is a postgresql:// URI.
//
//   ratslam-map --db FILE list
//   ratslam-map --db FILE info MAP [--options]
//   ratslam-map --db FILE check
//   ratslam-map --db FILE export MAP OUT.db
//   ratslam-map --db FILE import IN.db [--map NAME] [--as NAME] [--replace]
//   ratslam-map --db FILE delete MAP
//   ratslam-map --db FILE vacuum
//   ratslam-map --db FILE rebuild-places MAP
//
// list, info, check and export open the database read-only and never change it. Exit
// status: 0 done, 1 check found problems, 2 an error (printed on stderr).
#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/strings/str_format.h"
#include "core/adaptive_thresholds.h"
#include "google/protobuf/text_format.h"
#include "storage/open_map_store.h"

namespace ratslam::storage {
namespace {

int Fail(const absl::Status& status) {
  std::fprintf(stderr, "ratslam-map: %s\n", std::string(status.message()).c_str());
  return 2;
}

absl::StatusOr<std::unique_ptr<MapStore>> OpenStore(const std::string& path, bool read_only, bool create) {
  OpenOptions options;
  options.read_only = read_only;
  options.create = create;
  return OpenMapStore(path, options);
}

int List(MapStore& store) {
  absl::StatusOr<std::vector<MapInfo>> maps = store.ListMaps();
  if (!maps.ok()) return Fail(maps.status());
  if (maps->empty()) {
    std::printf("no maps\n");
    return 0;
  }
  std::printf("%-24s %10s %12s %8s %10s  %s\n", "map", "landmarks", "experiences", "links", "size", "updated");
  for (const MapInfo& info : *maps) {
    absl::StatusOr<MapStats> stats = store.GetStats(info.name);
    if (!stats.ok()) return Fail(stats.status());
    std::printf("%-24s %10llu %12llu %8llu %10s  %s\n", info.name.c_str(),
                static_cast<unsigned long long>(stats->templates), static_cast<unsigned long long>(stats->experiences),
                static_cast<unsigned long long>(stats->links), FormatBytes(stats->map_bytes).c_str(),
                info.updated_at.c_str());
  }
  return 0;
}

int Info(MapStore& store, const std::string& name, bool show_options) {
  absl::StatusOr<MapInfo> info = store.GetMap(name);
  if (!info.ok()) return Fail(info.status());
  absl::StatusOr<MapStats> stats = store.GetStats(name);
  if (!stats.ok()) return Fail(stats.status());
  absl::StatusOr<std::vector<SessionInfo>> sessions = store.ListSessions(name);
  if (!sessions.ok()) return Fail(sessions.status());
  const auto& lv = info->options.local_view();
  std::printf("map %s\n", info->name.c_str());
  std::printf("  created       %s\n  updated       %s\n", info->created_at.c_str(), info->updated_at.c_str());
  if (!info->writer_address.empty()) std::printf("  written by    the server at %s\n", info->writer_address.c_str());
  std::printf("  templates     %dx%d\n", lv.template_x_size(), lv.template_y_size());
  std::printf("  thresholds    %s%s\n",
              DescribeThresholds(stats->thresholds, stats->adaptive_thresholds, stats->threshold_samples).c_str(),
              stats->adaptive_thresholds ? ", as of the last checkpoint" : "");
  std::printf("  landmarks     %llu (%s)\n", static_cast<unsigned long long>(stats->templates),
              FormatBytes(stats->template_bytes).c_str());
  std::printf("  experiences   %llu, links %llu (%s)\n", static_cast<unsigned long long>(stats->experiences),
              static_cast<unsigned long long>(stats->links), FormatBytes(stats->graph_bytes).c_str());
  if (stats->places > 0) {
    std::printf("  places        %llu (%s)\n", static_cast<unsigned long long>(stats->places),
                FormatBytes(stats->place_bytes).c_str());
  } else if (stats->experiences > 0) {
    const bool gap = ThresholdsLeaveAGap(stats->thresholds, stats->adaptive_thresholds);
    const char* why = !info->options.place_recognition().enabled()
                          ? "place_recognition.enabled false; localised by its landmarks alone"
                      : gap ? "mapped before there were places; localised by its landmarks until mapped again"
                            : "mapped before there were places (ratslam-map rebuild-places gives it some)";
    std::printf("  places        none: %s (docs/localisation.md)\n", why);
  }
  std::printf("  sessions      %llu, %llu open (%s)\n", static_cast<unsigned long long>(stats->sessions),
              static_cast<unsigned long long>(stats->open_sessions), FormatBytes(stats->session_bytes).c_str());
  std::printf("  on disk       %s of the database's %s\n", FormatBytes(stats->map_bytes).c_str(),
              FormatBytes(stats->database_bytes).c_str());
  if (!sessions->empty()) {
    // Columns as wide as their longest entry (client names are the clients' own).
    std::vector<std::string> ended(sessions->size());
    int client_width = 6, ended_width = 5;
    for (size_t i = 0; i < sessions->size(); ++i) {
      const SessionInfo& s = (*sessions)[i];
      ended[i] = s.ended_at ? *s.ended_at + (s.closed_cleanly ? "" : " (not clean)") : "open";
      client_width = std::max(client_width, static_cast<int>(s.client_name.size()));
      ended_width = std::max(ended_width, static_cast<int>(ended[i].size()));
    }
    std::printf("\n  %4s %-*s %-12s %-24s %-*s %8s  %s\n", "id", client_width, "client", "mode", "started", ended_width,
                "ended", "frames", "state");
    for (size_t i = 0; i < sessions->size(); ++i) {
      const SessionInfo& s = (*sessions)[i];
      std::string state = s.has_agent_state ? "saved" : "-";
      if (s.resumed_from) state += absl::StrFormat(", resumed %d", *s.resumed_from);
      // The agent's count goes on across a resume: a session's own frames are what it
      // added to the count of the session it resumed.
      uint64_t frames = s.frames;
      if (s.resumed_from) {
        for (const SessionInfo& before : *sessions) {
          if (before.id == *s.resumed_from && before.frames <= frames) frames -= before.frames;
        }
      }
      std::printf("  %4u %-*s %-12s %-24s %-*s %8llu  %s\n", s.id, client_width, s.client_name.c_str(),
                  SessionModeName(s.mode), s.started_at.c_str(), ended_width, ended[i].c_str(),
                  static_cast<unsigned long long>(frames), state.c_str());
    }
  }
  if (show_options) {
    std::string text;
    google::protobuf::TextFormat::PrintToString(info->options, &text);
    std::printf("\noptions (protobuf text format, as stored with the map):\n%s", text.c_str());
  }
  return 0;
}

int Check(MapStore& store, const std::string& path) {
  absl::StatusOr<CheckReport> report = store.Check();
  if (!report.ok()) return Fail(report.status());
  if (report->ok()) {
    std::printf("%s: ok (%d maps; integrity, foreign keys and map invariants hold)\n", path.c_str(), report->maps);
    return 0;
  }
  for (const std::string& problem : report->problems) std::printf("%s\n", problem.c_str());
  std::printf("%s: %zu problems\n", path.c_str(), report->problems.size());
  return 1;
}

int Main(int argc, char** argv) {
  CLI::App app("Inspect and maintain a RatSLAM map database (a SQLite file, or PostgreSQL by a postgresql:// URI).",
               "ratslam-map");
  app.set_version_flag("--version", "ratslam-map " RATSLAM_VERSION);
  app.require_subcommand(1);
  std::string db;
  app.add_option("--db", db, "the map database file")->required();

  std::string map, file, source_map, as_name;
  bool show_options = false, replace = false;
  CLI::App* list = app.add_subcommand("list", "the maps, with their sizes");
  CLI::App* info = app.add_subcommand("info", "one map: counts, sizes, sessions (and options)");
  info->add_option("map", map, "map name")->required();
  info->add_flag("--options", show_options, "also print the options the map was built with");
  CLI::App* check = app.add_subcommand("check", "integrity check and map invariants of every map");
  CLI::App* exp = app.add_subcommand("export", "write one map as a standalone database file");
  exp->add_option("map", map, "map name")->required();
  exp->add_option("out", file, "the file to write (must not exist)")->required();
  CLI::App* imp = app.add_subcommand("import", "copy a map from another database file into this one");
  imp->add_option("file", file, "the database to import from")->required()->check(CLI::ExistingFile);
  imp->add_option("--map", source_map, "which map of FILE (needed when it holds several)");
  imp->add_option("--as", as_name, "the name it gets here (default: its own)");
  imp->add_flag("--replace", replace, "replace a map of that name here");
  CLI::App* del = app.add_subcommand("delete", "delete a map and everything of it");
  del->add_option("map", map, "map name")->required();
  CLI::App* vacuum = app.add_subcommand("vacuum", "rebuild the file without free space");
  CLI::App* rebuild = app.add_subcommand(
      "rebuild-places", "give a map mapped before places existed the place index its graph can rebuild");
  rebuild->add_option("map", map, "map name")->required();
  CLI11_PARSE(app, argc, argv);

  const bool read_only = !(imp->parsed() || del->parsed() || vacuum->parsed() || rebuild->parsed());
  // Only an import may start a new database: elsewhere a mistyped path must not turn into
  // a new, empty one.
  absl::StatusOr<std::unique_ptr<MapStore>> store = OpenStore(db, read_only, imp->parsed());
  if (!store.ok()) return Fail(store.status());
  MapStore& s = **store;
  if (list->parsed()) return List(s);
  if (info->parsed()) return Info(s, map, show_options);
  if (check->parsed()) return Check(s, db);
  if (exp->parsed()) {
    if (absl::Status status = s.ExportMap(map, file); !status.ok()) return Fail(status);
    std::printf("exported map '%s' to %s\n", map.c_str(), file.c_str());
    return 0;
  }
  if (imp->parsed()) {
    absl::StatusOr<MapInfo> imported =
        s.ImportMap(file, {.source_map = source_map, .as_name = as_name, .replace = replace});
    if (!imported.ok()) return Fail(imported.status());
    std::printf("imported map '%s' from %s\n", imported->name.c_str(), file.c_str());
    return 0;
  }
  if (del->parsed()) {
    if (absl::Status status = s.DeleteMap(map); !status.ok()) return Fail(status);
    std::printf("deleted map '%s'\n", map.c_str());
    return 0;
  }
  if (rebuild->parsed()) {
    absl::StatusOr<uint32_t> rebuilt = RebuildPlaceIndex(s, map);
    if (!rebuilt.ok()) return Fail(rebuilt.status());
    std::printf(
        "rebuilt %u places for map '%s' from its experiences (one each, but none where an experience is no "
        "distance from the last). They localise less surely than the places mapping lays "
        "(docs/localisation.md); map the route again for those\n",
        *rebuilt, map.c_str());
    return 0;
  }
  if (absl::Status status = s.Vacuum(); !status.ok()) return Fail(status);
  std::printf("vacuumed %s\n", db.c_str());
  return 0;
}

}  // namespace
}  // namespace ratslam::storage

int main(int argc, char** argv) { return ratslam::storage::Main(argc, argv); }
