// Early returns on error, the two every fallible function needs.
#ifndef RATSLAM_COMMON_STATUS_MACROS_H_
#define RATSLAM_COMMON_STATUS_MACROS_H_

#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

// Returns the status of `expr` (an absl::Status) from the enclosing function unless it is OK.
#define RATSLAM_RETURN_IF_ERROR(expr)                                     \
  do {                                                                    \
    if (::absl::Status ratslam_status_ = (expr); !ratslam_status_.ok()) { \
      return ratslam_status_;                                             \
    }                                                                     \
  } while (false)

// `lhs = *expr` for an absl::StatusOr<T> `expr`, or returns its status. `lhs` may declare
// a variable (`auto x`).
#define RATSLAM_ASSIGN_OR_RETURN(lhs, expr) \
  RATSLAM_ASSIGN_OR_RETURN_IMPL_(RATSLAM_STATUS_CONCAT_(ratslam_statusor_, __LINE__), lhs, expr)

#define RATSLAM_ASSIGN_OR_RETURN_IMPL_(statusor, lhs, expr) \
  auto statusor = (expr);                                   \
  if (!statusor.ok()) return std::move(statusor).status();  \
  lhs = *std::move(statusor)

#define RATSLAM_STATUS_CONCAT_INNER_(a, b) a##b
#define RATSLAM_STATUS_CONCAT_(a, b) RATSLAM_STATUS_CONCAT_INNER_(a, b)

#endif  // RATSLAM_COMMON_STATUS_MACROS_H_
