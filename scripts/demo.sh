#!/usr/bin/env bash
# The main job end to end on the built-in sample: builds, then drives the engine around
# the simulated loop route (two laps, biased odometry), mapping into a fresh SQLite map
# database (build/demo.db) with every frame committed, printing poses as it goes and the
# map's statistics and errors at the end, then what the database holds (ratslam-map info).
# Extra arguments go to `ratslam-eval run` (e.g. --out DIR to keep the trajectories and
# summary.json).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/build.sh" --target ratslam-eval --target ratslam-map
db="$root/build/demo.db"
rm -f "$db" "$db-wal" "$db-shm"
"$root/build/eval/ratslam-eval" run --config "$root/config/sim_loop.pbtxt" --db "$db" --map demo "$@"
echo
"$root/build/storage/ratslam-map" --db "$db" info demo
