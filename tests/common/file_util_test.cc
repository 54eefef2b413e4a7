#include "common/file_util.h"

#include <filesystem>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

std::string TempPath(const std::string& name) { return (std::filesystem::path(::testing::TempDir()) / name).string(); }

TEST(FileUtilTest, WhatIsWrittenIsReadBackByteForByte) {
  const std::string path = TempPath("file_util_round_trip");
  const std::string bytes("a\0b\xff\n", 5);
  ASSERT_THAT(WriteStringToFile(path, bytes), IsOk());
  EXPECT_EQ(ReadFileToString(path).value_or("unreadable"), bytes);
  // Writing again replaces, it does not append.
  ASSERT_THAT(WriteStringToFile(path, "x"), IsOk());
  EXPECT_EQ(ReadFileToString(path).value_or("unreadable"), "x");
}

TEST(FileUtilTest, ErrorsNameThePathAndTheReason) {
  const std::string missing = TempPath("no_such_folder/file");
  EXPECT_THAT(ReadFileToString(missing), StatusIs(absl::StatusCode::kNotFound, HasSubstr(missing)));
  EXPECT_THAT(WriteStringToFile(missing, "x"), StatusIs(absl::StatusCode::kNotFound, HasSubstr("cannot write")));
  EXPECT_THAT(WriteStringToFile(::testing::TempDir(), "x"),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("is a directory")));
}

TEST(FileUtilTest, AnAtomicWriteKeepsAFileInTheWayUnlessToldToReplaceIt) {
  const std::string path = ::testing::TempDir() + "/atomic_write";
  std::remove(path.c_str());
  EXPECT_TRUE(WriteFileAtomically(path, "first", false).ok());
  EXPECT_EQ(*ReadFileToString(path), "first");
  const absl::Status kept = WriteFileAtomically(path, "second", false);
  EXPECT_EQ(kept.code(), absl::StatusCode::kAlreadyExists) << kept;
  EXPECT_EQ(*ReadFileToString(path), "first");
  EXPECT_TRUE(WriteFileAtomically(path, "third", true).ok());
  EXPECT_EQ(*ReadFileToString(path), "third");
  // Nothing of the attempts is left beside it.
  int entries = 0;
  for (const auto& entry : std::filesystem::directory_iterator(::testing::TempDir())) {
    if (entry.path().filename().string().rfind(".atomic_write.", 0) == 0) ++entries;
  }
  EXPECT_EQ(entries, 0);
  EXPECT_EQ(WriteFileAtomically(::testing::TempDir() + "/no/such/folder/f", "x", false).code(),
            absl::StatusCode::kNotFound);
  std::remove(path.c_str());
}

TEST(FileUtilTest, AFullDiskIsDataLossNotSuccess) {
  if (!std::filesystem::exists("/dev/full")) GTEST_SKIP() << "no /dev/full here";
  EXPECT_THAT(WriteStringToFile("/dev/full", std::string(1 << 20, 'x')),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("/dev/full")));
}

}  // namespace
}  // namespace ratslam
