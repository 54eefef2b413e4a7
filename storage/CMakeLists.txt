# ratslam_storage: the map store interface with its SQLite, PostgreSQL and in-memory implementations,
# LiveMap over any of them, and the ratslam-map command line tool.
add_library(ratslam_storage
  live_map.cc
  map_delta.cc
  map_store.cc
  memory_map_store.cc
  open_map_store.cc
  schema.cc
  sql.cc
  sql_map_rows.cc
  sqlite.cc
  sqlite_map_check.cc
  sqlite_map_store.cc
  sqlite_map_transfer.cc
  sqlite_map_writer.cc
)
target_link_libraries(ratslam_storage PUBLIC ratslam_core SQLite::SQLite3 absl::flat_hash_map absl::flat_hash_set)
# PostgreSQL, or the stand-in that says how to build it (-DRATSLAM_WITH_POSTGRESQL=OFF).
if(RATSLAM_WITH_POSTGRESQL)
  target_sources(ratslam_storage PRIVATE postgres.cc postgres_map_check.cc postgres_map_store.cc postgres_map_transfer.cc
                                         postgres_map_writer.cc postgres_schema.cc)
  target_link_libraries(ratslam_storage PUBLIC PostgreSQL::PostgreSQL)
else()
  target_sources(ratslam_storage PRIVATE postgres_map_store_missing.cc)
endif()
ratslam_warnings(ratslam_storage)

add_executable(ratslam-map ratslam_map_main.cc)
target_link_libraries(ratslam-map PRIVATE ratslam_storage CLI11::CLI11)
ratslam_warnings(ratslam-map)
