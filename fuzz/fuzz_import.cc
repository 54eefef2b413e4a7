// ImportMap on an upload: any bytes as the file a client sends, imported into a store that
// already holds a map. Whatever the bytes, an error or a map that passes every check, the
// store left usable and its own map untouched, and never a crash or a hang (each step is
// bounded, as the server bounds it).
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "storage/sqlite_map_store.h"

namespace {

std::string Temp(const char* what) {
  return "/tmp/ratslam_fuzz_import_" + std::to_string(getpid()) + "_" + what + ".db";
}

void RemoveDatabase(const std::string& path) {
  for (const char* suffix : {"", "-wal", "-shm", "-journal"}) std::remove((path + suffix).c_str());
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string upload = Temp("upload"), target = Temp("target");
  RemoveDatabase(upload);
  FILE* f = std::fopen(upload.c_str(), "wb");
  if (f == nullptr) return 0;
  std::fwrite(data, 1, size, f);
  std::fclose(f);
  RemoveDatabase(target);
  auto store = ratslam::storage::OpenSqliteMapStore(target, {});
  if (!store.ok()) std::abort();
  if (!(*store)->CreateMap("resident", ratslam::RatSlamOptions()).ok()) std::abort();
  ratslam::storage::ImportOptions options;
  options.as_name = "upload";
  options.timeout = absl::Seconds(2);
  if ((*store)->ImportMap(upload, options).ok()) {
    // What got in must be a map that passes every check.
    auto report = (*store)->Check();
    if (!report.ok() || !report->ok()) std::abort();
    if (!(*store)->LoadMap("upload").ok()) std::abort();
  }
  // The resident map and the store are as they were.
  if (!(*store)->LoadMap("resident").ok()) std::abort();
  auto maps = (*store)->ListMaps();
  if (!maps.ok() || maps->empty()) std::abort();
  return 0;
}
