#include "storage/sql.h"

#include "absl/strings/str_cat.h"

namespace ratslam::storage::sql {

absl::StatusOr<int64_t> Connection::Run(absl::string_view sql, std::initializer_list<Value> params) {
  return ForEachRow(sql, params, [](const Row&) { return absl::OkStatus(); });
}

absl::Status Connection::Queue(absl::string_view sql, std::span<const Value> params, absl::string_view context) {
  const absl::Status status = Execute(sql, params, [](const Row&) { return absl::OkStatus(); }).status();
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat(context, ": ", status.message()));
}

absl::StatusOr<int64_t> Connection::SelectInt(absl::string_view sql, std::initializer_list<Value> params) {
  bool found = false;
  int64_t value = 0;
  absl::StatusOr<int64_t> ran = ForEachRow(sql, params, [&](const Row& row) {
    if (found || row.IsNull(0))
      return absl::InternalError(absl::StrCat("`", sql.substr(0, 80), "`: expected one integer"));
    found = true;
    value = row.Int(0);
    return absl::OkStatus();
  });
  if (!ran.ok()) return ran.status();
  if (!found) return absl::InternalError(absl::StrCat("`", sql.substr(0, 80), "` returned no row"));
  return value;
}

std::string Rewrite(absl::string_view sql, char param_prefix, absl::string_view now) {
  constexpr absl::string_view kNow = "{now}";
  std::string out;
  out.reserve(sql.size() + now.size());
  for (size_t i = 0; i < sql.size();) {
    if (sql[i] == '?') {
      out.push_back(param_prefix);
      ++i;
    } else if (sql.substr(i, kNow.size()) == kNow) {
      out.append(now.data(), now.size());
      i += kNow.size();
    } else {
      out.push_back(sql[i++]);
    }
  }
  return out;
}

}  // namespace ratslam::storage::sql
