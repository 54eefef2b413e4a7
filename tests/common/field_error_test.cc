#include "common/field_error.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace ratslam {
namespace {

using ::testing::ElementsAre;
using ::testing::IsEmpty;

TEST(FieldErrorTest, NamesTheField) {
  const absl::Status status = FieldError("image.data", "image.data is not a PNG or JPEG file");
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(status.message(), "image.data is not a PNG or JPEG file");
  EXPECT_THAT(ViolatedFields(status), ElementsAre("image.data"));
}

TEST(FieldErrorTest, APrefixMakesItAPathFromTheRequest) {
  EXPECT_THAT(ViolatedFields(WithFieldPrefix(FieldError("image.data", "bad"), "frame.")),
              ElementsAre("frame.image.data"));
  // A status that names no field, or none at all, is left as it is.
  EXPECT_THAT(ViolatedFields(WithFieldPrefix(absl::NotFoundError("no map"), "frame.")), IsEmpty());
  EXPECT_TRUE(WithFieldPrefix(absl::OkStatus(), "frame.").ok());
}

TEST(FieldErrorTest, NamingFieldNamesOnlyAnInvalidArgumentThatNamesNone) {
  EXPECT_THAT(ViolatedFields(NamingField(absl::InvalidArgumentError("not a map file"), "chunk", "bad")),
              ElementsAre("chunk"));
  EXPECT_THAT(ViolatedFields(NamingField(FieldError("header.map", "bad"), "chunk", "bad")), ElementsAre("header.map"));
  EXPECT_THAT(ViolatedFields(NamingField(absl::DataLossError("damaged"), "chunk", "bad")), IsEmpty());
  EXPECT_EQ(NamingField(absl::InvalidArgumentError("not a map file"), "chunk", "bad").message(), "not a map file");
}

TEST(FieldErrorTest, AMessagePrefixKeepsTheDetail) {
  const absl::Status status = WithMessagePrefix(FieldError("timestamp", "must be finite"), "frame 3: ");
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(status.message(), "frame 3: must be finite");
  EXPECT_THAT(ViolatedFields(status), ElementsAre("timestamp"));
}

}  // namespace
}  // namespace ratslam
