// The configuration parsers: protobuf text (engine options and the server's config) and
// OpenRatSLAM's INI files, each followed by validation.
#include <cstddef>
#include <cstdint>

#include "absl/strings/string_view.h"
#include "core/options.h"
#include "server/config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const absl::string_view text(reinterpret_cast<const char*>(data), size);
  ratslam::ParseOptionsText(text, "fuzz").IgnoreError();
  ratslam::ParseOpenRatSlamIni(text, "fuzz").IgnoreError();
  ratslam::v1::ServerConfig config;
  if (ratslam::ParseTextStrict(text, "fuzz", &config).ok()) {
    ratslam::server::ValidateServerConfig(config).IgnoreError();
  }
  return 0;
}
