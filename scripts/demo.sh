#!/usr/bin/env bash
# The main job end to end on the built-in sample: builds, starts ratslam-server on a fresh
# local SQLite map database (build/demo.db, a free port on 127.0.0.1), creates a map and
# streams the simulated loop route to it with ratslam-client (two laps of a procedural
# town, biased odometry), printing a pose every 50 frames, the summary (landmarks, loop
# closures, position error, latency) and the map's statistics from the server; then stops
# the server with SIGTERM, which commits everything. Extra arguments go to
# `ratslam-client stream` (e.g. --laps 3, --out trajectory.tum, --dataset PATH).
#
# `demo.sh --replicas N` (N >= 2) runs the same on N servers sharing one PostgreSQL
# (docs/scale-out.md), which it starts for the demo (Debian's postgresql-15,
# scripts/debian-packages-postgres.txt; the logs in build/demo-replicas): the first server
# comes to write the map, and the stream goes through the second, which forwards it.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
replicas=1
if [ "${1:-}" = "--replicas" ]; then
  replicas="${2:-}"
  shift 2 || true
  [[ "$replicas" =~ ^[0-9]+$ ]] && [ "$replicas" -ge 2 ] && [ "$replicas" -le 8 ] ||
    { echo "demo: --replicas takes a number of servers from 2 to 8" >&2; exit 2; }
fi
"$root/scripts/build.sh" --target ratslam-server --target ratslam-client --target ratslam-map
bin="$root/build"
[ "$replicas" -gt 1 ] && exec "$root/scripts/demo-replicas.sh" "$replicas" "$@"
db="$bin/demo.db"
log="$bin/demo-server.log"
rm -f "$db" "$db-wal" "$db-shm"

"$bin/server/ratslam-server" --listen 127.0.0.1:0 --http-listen 127.0.0.1:0 --db "$db" > "$log" 2>&1 &
server=$!
trap 'kill -TERM $server 2>/dev/null || true' EXIT
source "$root/scripts/wait-for-server.sh"
addr=$(wait_for_server "$log") || { echo "demo: the server did not start" >&2; exit 1; }
echo "ratslam-server listening on $addr, maps in $db"
echo "the live viewer: open $(sed -n 's/^viewer on //p' "$log")?map=demo (add --realtime 1 to watch the robot drive)"

client=("$bin/client/ratslam-client" --server "$addr")
"${client[@]}" maps create demo --config "$root/config/sim_loop.pbtxt"
"${client[@]}" stream --map demo --every 50 "$@"
echo
"${client[@]}" stats demo

kill -TERM "$server"
wait "$server"
trap - EXIT
echo
echo "server log:"
sed 's/^/  /' "$log"
echo
"$bin/storage/ratslam-map" --db "$db" info demo
