#!/usr/bin/env bash
# The main job end to end on the built-in sample: builds, then drives the engine around
# the simulated loop route (two laps, biased odometry), printing poses as it goes and the
# map's statistics and errors at the end. Extra arguments go to `ratslam-eval run`
# (e.g. --out DIR to keep the trajectories and summary.json).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/build.sh" --target ratslam-eval
exec "$root/build/eval/ratslam-eval" run --config "$root/config/sim_loop.pbtxt" "$@"
