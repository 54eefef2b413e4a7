#include "dataset/text_file.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>

#include "absl/strings/str_cat.h"

namespace ratslam::dataset {

absl::Status ForEachRecord(
    const std::string& path,
    const std::function<absl::Status(int line, const std::vector<absl::string_view>& fields)>& fn) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read ", path));
  std::string line;
  std::vector<absl::string_view> fields;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    fields.clear();
    size_t i = 0;
    while (i < line.size()) {
      while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == ',' || line[i] == '\r')) ++i;
      const size_t start = i;
      while (i < line.size() && line[i] != ' ' && line[i] != '\t' && line[i] != ',' && line[i] != '\r') ++i;
      if (i > start) fields.emplace_back(line.data() + start, i - start);
    }
    if (fields.empty() || fields[0][0] == '#') continue;
    absl::Status s = fn(number, fields);
    if (absl::IsCancelled(s)) return absl::OkStatus();
    if (!s.ok()) return s;
  }
  return absl::OkStatus();
}

absl::StatusOr<double> ParseNumber(const std::string& path, int line, absl::string_view field) {
  const std::string text(field);
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
    return absl::InvalidArgumentError(absl::StrCat(path, ":", line, ": \"", field, "\" is not a finite number"));
  }
  return v;
}

absl::StatusOr<std::vector<double>> ParseNumbers(const std::string& path, int line,
                                                 const std::vector<absl::string_view>& fields, size_t expected,
                                                 absl::string_view what) {
  if (fields.size() != expected) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ":", line, ": expected ", expected, " values (", what, "), got ", fields.size()));
  }
  std::vector<double> values;
  values.reserve(fields.size());
  for (absl::string_view f : fields) {
    absl::StatusOr<double> v = ParseNumber(path, line, f);
    if (!v.ok()) return v.status();
    values.push_back(*v);
  }
  return values;
}

}  // namespace ratslam::dataset
