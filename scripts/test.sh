#!/usr/bin/env bash
# Builds everything and runs the whole test suite (GoogleTest through CTest), then the same
# suite under AddressSanitizer and UndefinedBehaviorSanitizer with the fuzz targets, then
# the server tests under ThreadSanitizer (scripts/sanitize.sh; RATSLAM_SANITIZERS=0 skips
# both, which take about 20 minutes on 2 cores). Tests read the shared datasets from
# ../shared/data beside the checkout.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/build.sh"
(cd "$root/build" && ctest --output-on-failure --parallel "$(nproc)" "$@")
if [ "${RATSLAM_SANITIZERS:-1}" != 0 ]; then
  "$root/scripts/sanitize.sh" "$@"
  "$root/scripts/sanitize.sh" thread "$@"
fi
