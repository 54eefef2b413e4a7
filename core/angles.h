// Angle helpers: every angle the engine stores is wrapped into (-pi, pi].
#ifndef RATSLAM_CORE_ANGLES_H_
#define RATSLAM_CORE_ANGLES_H_

#include <cmath>
#include <numbers>

namespace ratslam {

inline constexpr double kPi = std::numbers::pi;
inline constexpr double kTwoPi = 2.0 * std::numbers::pi;

// Wraps into (-pi, pi]. Unlike OpenRatSLAM's while-loops it takes constant time for any
// finite input; angles within a turn of the range (the common case) take the fast path.
inline double WrapToPi(double angle) {
  if (angle > -kPi && angle <= kPi) return angle;
  if (angle > kPi && angle <= 3 * kPi) return angle - kTwoPi;
  if (angle <= -kPi && angle > -3 * kPi) return angle + kTwoPi;
  double wrapped = std::remainder(angle, kTwoPi);  // [-pi, pi]
  if (wrapped <= -kPi) wrapped += kTwoPi;
  return wrapped;
}

// The signed angle that turns `from` into `to`, in (-pi, pi].
inline double SignedDeltaAngle(double from, double to) { return WrapToPi(to - from); }

// Wraps a cell coordinate into [0, n).
inline double WrapCell(double value, int n) {
  double wrapped = std::fmod(value, static_cast<double>(n));
  if (wrapped < 0) wrapped += n;
  if (wrapped >= n) wrapped -= n;  // fmod of a tiny negative number plus n can round to n
  return wrapped;
}

// Shortest distance between two cell coordinates on a ring of n cells.
inline double RingDistance(double a, double b, int n) {
  double d = std::fabs(a - b);
  return std::fmin(d, n - d);
}

}  // namespace ratslam

#endif  // RATSLAM_CORE_ANGLES_H_
