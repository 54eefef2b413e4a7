#!/bin/sh
# The load test: 16 concurrent streams on 4 maps (two map and two localise on each; one
# stream sends without pause and reads slowly) against the ratslam-server program for a
# bounded time. Fails on any error, lost reply, starved stream, streams slowed by sharing a
# map with the slow one, a server over its memory bound, an unclean stop, or a database
# that does not check.
# Usage: load_test.sh RATSLAM_SERVER RATSLAM_LOAD RATSLAM_MAP CONFIG WORKDIR [SECONDS]
set -eu
server=$1 load=$2 map_tool=$3 config=$4 dir=$5 seconds=${6:-8}
rm -rf "$dir" && mkdir -p "$dir"
fail() { echo "FAILED: $*"; tail -20 "$dir/server.log"; exit 1; }

"$server" --listen 127.0.0.1:0 --db "$dir/maps.db" > "$dir/server.log" 2>&1 &
pid=$!
addr=
for _ in $(seq 100); do
  addr=$(sed -n 's/^listening on //p' "$dir/server.log")
  [ -n "$addr" ] && break
  sleep 0.1
done
[ -n "$addr" ] || fail "the server did not say where it listens"

# A deadlock shows as the load running far past its time.
timeout $((seconds * 6 + 60)) "$load" --server "$addr" --config "$config" --streams 16 --maps 4 --slow 1 \
  --seconds "$seconds" > "$dir/load.txt" 2>&1 || { cat "$dir/load.txt"; fail "ratslam-load failed or hung"; }
cat "$dir/load.txt"
peak_kb=$(sed -n 's/^VmHWM:[^0-9]*\([0-9]*\) kB/\1/p' "/proc/$pid/status")
echo "server peak memory: $((peak_kb / 1024)) MiB"
[ "$peak_kb" -lt 1048576 ] || fail "the server's peak memory passed 1 GiB"
threads=$(ls "/proc/$pid/task" | wc -l)
echo "server threads after the load: $threads"

kill -TERM "$pid"
set +e; wait "$pid"; code=$?; set -e
[ "$code" = 0 ] || fail "the server exited $code on SIGTERM"
"$map_tool" --db "$dir/maps.db" check > "$dir/check.txt" 2>&1 || { cat "$dir/check.txt"; fail "ratslam-map check"; }
echo "load held"
