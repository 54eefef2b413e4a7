// Reading the whitespace- or comma-separated text files datasets come with, with errors
// that name the file and line.
#ifndef RATSLAM_DATASET_TEXT_FILE_H_
#define RATSLAM_DATASET_TEXT_FILE_H_

#include <functional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace ratslam::dataset {

// Calls `fn(line_number, fields)` for every line of `path` that is neither blank nor a
// comment ('#'). Fields are separated by spaces, tabs or commas. A non-OK status from `fn`
// stops the reading and is returned, except Cancelled, which just stops it.
absl::Status ForEachRecord(
    const std::string& path,
    const std::function<absl::Status(int line, const std::vector<absl::string_view>& fields)>& fn);

// Parses a finite number; InvalidArgument "path:line: "field" is not a finite number".
absl::StatusOr<double> ParseNumber(const std::string& path, int line, absl::string_view field);

// Parses every field of a line as a number, requiring `expected` of them (`what` describes
// the expected layout in the error).
absl::StatusOr<std::vector<double>> ParseNumbers(const std::string& path, int line,
                                                 const std::vector<absl::string_view>& fields, size_t expected,
                                                 absl::string_view what);

}  // namespace ratslam::dataset

#endif  // RATSLAM_DATASET_TEXT_FILE_H_
