#!/usr/bin/env bash
# scripts/demo.sh --replicas N, after its build: N ratslam-servers on one PostgreSQL of the
# demo's own (its logs in build/demo-replicas), the map written by the first and streamed through the
# second. Extra arguments go to `ratslam-client stream`. RATSLAM_BUILD_DIR (default build/)
# is where the programs are (the test suite runs it on its own build).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
replicas="$1"
shift
bin="${RATSLAM_BUILD_DIR:-$root/build}"
work="$bin/demo-replicas"
source "$root/scripts/local-postgres.sh"
source "$root/scripts/wait-for-server.sh"
# The database's files in a folder of their own under /tmp: as root, PostgreSQL runs as
# the postgres user, who may not be able to reach the build folder.
pg_work=$(mktemp -d /tmp/ratslam-demo-pg.XXXXXX)
servers=()
cleanup() {
  for p in "${servers[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  for p in "${servers[@]}"; do wait "$p" 2>/dev/null || true; done
  stop_local_postgres
  rm -rf "$pg_work"
}
trap cleanup EXIT
rm -rf "$work"
mkdir -p "$work"
start_local_postgres "$pg_work"
pg_psql -d postgres -c "CREATE DATABASE maps"
uri=$(pg_uri maps)
# The servers' shared secret: each proves itself with it before a call is forwarded.
(umask 077 && od -An -tx1 -N32 /dev/urandom | tr -d ' \n' > "$work/cluster.key")
cat > "$work/server.pbtxt" <<PBTXT
listen: "127.0.0.1:0"
store { postgresql { uri: "$uri" } }
cluster_key_file: "$work/cluster.key"
PBTXT
echo "PostgreSQL on 127.0.0.1:$pg_port, maps in $uri"

addrs=()
for i in $(seq "$replicas"); do
  log="$work/server-$i.log"
  # --db: with the maps in PostgreSQL, only where this server's uploads wait to be imported.
  "$bin/server/ratslam-server" --config "$work/server.pbtxt" --db "$work/server-$i.db" > "$log" 2>&1 &
  servers+=($!)
  addr=$(wait_for_server "$log") || { echo "demo: server $i did not start" >&2; exit 1; }
  addrs+=("$addr")
  echo "ratslam-server $i listening on $addr"
done

first=("$bin/client/ratslam-client" --server "${addrs[0]}")
second=("$bin/client/ratslam-client" --server "${addrs[1]}")
"${first[@]}" maps create demo --config "$root/config/sim_loop.pbtxt"
"${first[@]}" graph demo --out /dev/null  # loads the map there: server 1 writes it from now on
echo "through server 2: $("${second[@]}" maps list)"
echo "streaming through server 2 (${addrs[1]}), which forwards to server 1 (${addrs[0]})"
"${second[@]}" stream --map demo --every 50 "$@"
echo
"${second[@]}" stats demo

for p in "${servers[@]}"; do kill -TERM "$p"; done
for p in "${servers[@]}"; do wait "$p"; done
servers=()
for i in $(seq "$replicas"); do
  echo
  echo "server $i log:"
  sed 's/^/  /' "$work/server-$i.log"
done
echo
"$bin/storage/ratslam-map" --db "$uri" info demo
grep -q "forwarded to ${addrs[0]}" "$work/server-2.log" ||
  { echo "demo: server 2 did not forward the stream to server 1" >&2; exit 1; }
echo
echo "the stream went through server 2, which forwarded it to server 1, the map's writer"

