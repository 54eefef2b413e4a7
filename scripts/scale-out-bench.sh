#!/usr/bin/env bash
# Measures the PostgreSQL store against SQLite, and 1, 2 and 3 servers sharing one
# PostgreSQL (docs/scale-out.md, docs/performance.md): ratslam-load's frames per second and
# reply latency, and PostgreSQL's commits and WAL bytes per frame. Starts its own
# PostgreSQL (Debian's postgresql-15; fsync on, as in production) in a temporary folder,
# as the postgres user when run as root.
# Usage: scripts/scale-out-bench.sh [SECONDS]   (after scripts/build.sh)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
seconds=${1:-10}
build="$root/build"
source "$root/scripts/local-postgres.sh"
source "$root/scripts/wait-for-server.sh"
work=$(mktemp -d /tmp/ratslam-scale-XXXXXX)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  stop_local_postgres
  rm -rf "$work"
}
trap cleanup EXIT
start_local_postgres "$work"
psql() { pg_psql "$@"; }
uri() { pg_uri "$1"; }

started=
start_server() {  # CONFIG LOG; sets $started to its address
  "$build/server/ratslam-server" --listen 127.0.0.1:0 --config "$1" --db "$work/$(basename "$2" .log).db" > "$2" 2>&1 &
  pids+=($!)
  started=$(wait_for_server "$2") || { echo "scale-out-bench: the server did not start" >&2; exit 1; }
}
load() {  # ADDRESS PREFIX STREAMS -> JSON
  "$build/client/ratslam-load" --server "$1" --map-prefix "$2" --streams "$3" --maps "$3" --slow 0 \
    --seconds "$seconds" --config "$root/config/sim_loop.pbtxt" --json || true  # a starved stream still reports
}
field() { python3 -c "import json,sys; print(json.loads(sys.argv[1])[sys.argv[2]])" "$1" "$2"; }

# What one commit of new ground costs: a frame's landmark, experience and link, alone or
# 16 frames together, against SQLite's on the same machine.
psql -d postgres -c "CREATE DATABASE commits"
RATSLAM_BENCH_POSTGRES_URI="$(uri commits)" "$build/bench/ratslam-bench" \
  --benchmark_filter='BM_StoreCommitFrame' --benchmark_min_time=2 2>&1 | grep -E "^BM_"
echo
echo "| store | servers | streams | frames/s | p50 ms | p99 ms | commits/frame | WAL bytes/frame |"
echo "|---|---|---|---|---|---|---|---|"
# Every stream maps a map of its own (6 in all). First one server on SQLite.
echo "db: \"$work/sqlite.db\"" > "$work/sqlite.pbtxt"
start_server "$work/sqlite.pbtxt" "$work/sqlite.log"
json=$(load "$started" s- 6)
echo "| SQLite | 1 | 6 | $(field "$json" frames_per_second) | $(field "$json" p50_ms) | $(field "$json" p99_ms) | | |"
kill "${pids[@]}"; wait "${pids[@]}" 2>/dev/null || true
pids=()

(umask 077 && od -An -tx1 -N32 /dev/urandom | tr -d ' \n' > "$work/cluster.key")
for servers in 1 2 3; do
  db="bench$servers"
  psql -d postgres -c "CREATE DATABASE $db"
  cat > "$work/pg$servers.pbtxt" <<PBTXT
store { postgresql { uri: "$(uri "$db")" } }
cluster_key_file: "$work/cluster.key"
PBTXT
  addrs=()
  for s in $(seq "$servers"); do
    start_server "$work/pg$servers.pbtxt" "$work/pg$servers-$s.log"
    addrs+=("$started")
  done
  commits0=$(psql -d "$db" -c "SELECT xact_commit FROM pg_stat_database WHERE datname = '$db'")
  wal0=$(psql -d "$db" -c "SELECT pg_current_wal_lsn() - '0/0'::pg_lsn")
  # 6 streams in all, split over the servers, each server writing maps of its own.
  per=$((6 / servers))
  loads=()
  for s in $(seq "$servers"); do
    load "${addrs[$((s - 1))]}" "r$s-" "$per" > "$work/load$servers-$s.json" &
    loads+=($!)
  done
  wait "${loads[@]}"
  sleep 1
  commits1=$(psql -d "$db" -c "SELECT xact_commit FROM pg_stat_database WHERE datname = '$db'")
  wal1=$(psql -d "$db" -c "SELECT pg_current_wal_lsn() - '0/0'::pg_lsn")
  python3 - "$servers" "$per" "$((commits1 - commits0))" "$(python3 -c "print(int($wal1 - $wal0))")" "$work"/load"$servers"-*.json <<'PY'
import json, sys
servers, per, commits, wal = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
runs = [json.load(open(p)) for p in sys.argv[5:]]
frames = sum(r["frames"] for r in runs)
fps = sum(r["frames_per_second"] for r in runs)
p50 = max(r["p50_ms"] for r in runs)
p99 = max(r["p99_ms"] for r in runs)
print(f"| PostgreSQL | {servers} | {servers * per} | {fps:.0f} | {p50:.2f} | {p99:.2f} | "
      f"{commits / max(frames, 1):.2f} | {wal / max(frames, 1):.0f} |")
PY
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
  pids=()
done
