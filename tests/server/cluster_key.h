// A cluster key (ServerConfig.cluster_key_file) for tests of several servers on one store.
#ifndef RATSLAM_TESTS_SERVER_CLUSTER_KEY_H_
#define RATSLAM_TESTS_SERVER_CLUSTER_KEY_H_

#include <sys/stat.h>

#include <fstream>
#include <string>

namespace ratslam::server::testing {

// Writes a key to `path`, private to this user as a server requires, and returns `path`.
inline std::string WriteClusterKey(const std::string& path,
                                   const std::string& secret = "0f1e2d3c4b5a69788796a5b4c3d2e1f00f1e2d3c4b5a6978") {
  std::ofstream(path) << secret << "\n";
  chmod(path.c_str(), 0600);
  return path;
}

}  // namespace ratslam::server::testing

#endif  // RATSLAM_TESTS_SERVER_CLUSTER_KEY_H_
