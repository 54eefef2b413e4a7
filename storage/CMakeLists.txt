# ratslam_storage: the map store interface with its SQLite, PostgreSQL and in-memory implementations,
# LiveMap over any of them, and the ratslam-map command line tool.
# The digest map files travel with (the server and the client library both need it).
add_library(ratslam_file_digest file_digest.cc)
target_include_directories(ratslam_file_digest PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ratslam_file_digest PUBLIC OpenSSL::Crypto absl::strings)
ratslam_warnings(ratslam_file_digest)

add_library(ratslam_storage
  live_map.cc
  map_delta.cc
  map_store.cc
  memory_map_store.cc
  postgres.cc
  postgres_map_store.cc
  schema.cc
  sqlite.cc
  sqlite_map_check.cc
  sqlite_map_store.cc
  sqlite_map_transfer.cc
  sqlite_map_writer.cc
)
target_link_libraries(ratslam_storage PUBLIC ratslam_core SQLite::SQLite3 PostgreSQL::PostgreSQL absl::flat_hash_map
  absl::flat_hash_set)
ratslam_warnings(ratslam_storage)

add_executable(ratslam-map ratslam_map_main.cc)
target_link_libraries(ratslam-map PRIVATE ratslam_storage CLI11::CLI11)
ratslam_warnings(ratslam-map)
