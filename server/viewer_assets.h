// The web viewer's files (server/viewer/), compiled into the binary: it needs no network
// and no build step of its own.
#ifndef RATSLAM_SERVER_VIEWER_ASSETS_H_
#define RATSLAM_SERVER_VIEWER_ASSETS_H_

#include <span>
#include <string_view>

namespace ratslam::server {

struct ViewerAsset {
  const char* path;          // as served: "/", "/viewer.js", ...
  const char* content_type;  // with its charset
  std::string_view body;
};

std::span<const ViewerAsset> ViewerAssets();

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_VIEWER_ASSETS_H_
