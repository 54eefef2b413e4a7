#!/usr/bin/env bash
# Configures and builds the project in build/ (Release, warnings as errors).
# Extra arguments go to `cmake --build` (for example `--target ratslam-eval`).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/install-deps.sh"
cmake -S "$root" -B "$root/build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DRATSLAM_WERROR=ON >/dev/null
cmake --build "$root/build" --parallel "$(nproc)" "$@"
