// Every file shipped in config/ must load: a config that does not is a bug.
#include <filesystem>
#include <string>
#include <vector>

#include "core/options.h"
#include "google/protobuf/util/message_differencer.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

using ::ratslam::testing::IsOk;

// The engine's option files (server*.pbtxt are ServerConfig files: ServerConfigTest loads them).
std::vector<std::string> ConfigFiles() {
  std::vector<std::string> files;
  for (const auto& entry : std::filesystem::recursive_directory_iterator(testing::SourcePath("config"))) {
    if (entry.is_regular_file() && !entry.path().filename().string().starts_with("server")) {
      files.push_back(entry.path().string());
    }
  }
  return files;
}

TEST(ConfigFilesTest, EveryShippedConfigLoads) {
  const std::vector<std::string> files = ConfigFiles();
  ASSERT_GE(files.size(), 9u);
  for (const std::string& file : files) {
    absl::StatusOr<RatSlamOptions> options = LoadOptionsFile(file);
    EXPECT_TRUE(options.ok()) << file << ": " << options.status();
  }
}

RatSlamOptions Load(const std::string& relative) {
  absl::StatusOr<RatSlamOptions> options = LoadOptionsFile(testing::SourcePath(relative));
  EXPECT_THAT(options, IsOk());
  return options.ok() ? *options : RatSlamOptions();
}

TEST(ConfigFilesTest, OpenRatSlamIniFilesMeanTheSameAsTheirTextFormatTwins) {
  for (const char* name : {"stlucia", "oxford_newcollege", "irat"}) {
    const RatSlamOptions ini = Load(std::string("config/openratslam/") + name + ".ini");
    const RatSlamOptions text = Load(std::string("config/") + name + ".pbtxt");
    EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equivalent(ini, text)) << name << "\nINI:\n"
                                                                                   << ini.DebugString() << "\ntext:\n"
                                                                                   << text.DebugString();
  }
}

TEST(ConfigFilesTest, OpenRatSlamIniFilesNameTheirTopicRoot) {
  const std::pair<const char*, const char*> roots[] = {
      {"stlucia", "stlucia"}, {"oxford_newcollege", "/newcollege/"}, {"irat", "irat_red"}};
  for (const auto& [name, root] : roots) {
    absl::StatusOr<std::optional<std::string>> read =
        ReadOpenRatSlamTopicRoot(testing::SourcePath(std::string("config/openratslam/") + name + ".ini"));
    ASSERT_THAT(read, IsOk());
    EXPECT_EQ(read->value_or("(none)"), root) << name;
  }
  absl::StatusOr<std::optional<std::string>> text = ReadOpenRatSlamTopicRoot(testing::SourcePath("config/irat.pbtxt"));
  ASSERT_THAT(text, IsOk());
  EXPECT_FALSE(text->has_value());  // protobuf text names no topics
}

TEST(ConfigFilesTest, PaperConfigsCarryThePapersThresholds) {
  EXPECT_DOUBLE_EQ(Load("config/kitti_one_threshold.pbtxt").local_view().vt_match_threshold(), 0.075);
  const LocalViewOptions kitti = Load("config/kitti_two_threshold.pbtxt").local_view();
  EXPECT_DOUBLE_EQ(kitti.vt_create_threshold(), 0.15);
  EXPECT_DOUBLE_EQ(kitti.vt_recognize_threshold(), 0.085);
  EXPECT_DOUBLE_EQ(Load("config/tum_one_threshold.pbtxt").local_view().vt_match_threshold(), 0.03);
  const LocalViewOptions tum = Load("config/tum_two_threshold.pbtxt").local_view();
  EXPECT_DOUBLE_EQ(tum.vt_create_threshold(), 0.05);
  EXPECT_DOUBLE_EQ(tum.vt_recognize_threshold(), 0.03);
}

}  // namespace
}  // namespace ratslam
