// Opening a database file: any bytes as a map database, opened read-only, listed, every map
// loaded and the whole file checked. Whatever the bytes, an error and never a crash.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>

#include "storage/sqlite_map_store.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string path = "/tmp/ratslam_fuzz_database_" + std::to_string(getpid()) + ".db";
  std::remove((path + "-wal").c_str());
  std::remove((path + "-shm").c_str());
  FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return 0;
  std::fwrite(data, 1, size, f);
  std::fclose(f);
  ratslam::storage::OpenOptions options;
  options.read_only = true;
  auto store = ratslam::storage::OpenSqliteMapStore(path, options);
  if (!store.ok()) return 0;
  if (auto maps = (*store)->ListMaps(); maps.ok()) {
    for (const auto& info : *maps) {
      (*store)->LoadMap(info.name).IgnoreError();
      (*store)->ListSessions(info.name).IgnoreError();
    }
  }
  (*store)->Check().IgnoreError();
  return 0;
}
