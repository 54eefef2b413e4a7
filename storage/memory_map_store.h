// A MapStore held in memory, gone with the process: for tests of what runs on a store
// (LiveMap, the server's map workers and handlers) without a database file, as LevelDB's
// in-memory Env serves its tests. It keeps the store's contract (docs/storage.md): a
// commit holds what the recorded frames created, poses and agent states move at
// checkpoints only, and LoadMap gives the map as last committed. Each map is kept as a
// v1::MapSnapshot, so a commit costs a copy of the whole map: not for large maps.
//
// Not kept: frame provenance (MapWriter::Record). Not supported (Unimplemented): ExportMap
// and ImportMap, whose file format is SQLite's.
//
// Thread safety: every method may be called from any thread.
#ifndef RATSLAM_STORAGE_MEMORY_MAP_STORE_H_
#define RATSLAM_STORAGE_MEMORY_MAP_STORE_H_

#include <memory>

#include "storage/map_store.h"

namespace ratslam::storage {

std::unique_ptr<MapStore> NewMemoryMapStore();

}  // namespace ratslam::storage

#endif  // RATSLAM_STORAGE_MEMORY_MAP_STORE_H_
