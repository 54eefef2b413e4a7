// Invariants the code relies on and that no input can break. A failed check is a bug in
// this program: it is reported with where it is and what failed, and the process aborts
// rather than run on with its state corrupt (as Abseil's CHECK, which Debian 12's Abseil
// predates, and LevelDB's assertions do). Checked in every build type; bad input is never
// a check: it gets an absl::Status.
#ifndef RATSLAM_COMMON_CHECK_H_
#define RATSLAM_COMMON_CHECK_H_

#include <cstdio>
#include <cstdlib>

#define RATSLAM_CHECK(condition)                                                                                   \
  do {                                                                                                             \
    if (!(condition)) [[unlikely]] {                                                                               \
      std::fprintf(stderr, "%s:%d: check failed: %s (a bug: please report it)\n", __FILE__, __LINE__, #condition); \
      std::abort();                                                                                                \
    }                                                                                                              \
  } while (false)

#endif  // RATSLAM_COMMON_CHECK_H_
