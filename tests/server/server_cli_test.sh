#!/bin/sh
# ratslam-server and ratslam-client as programs: start on port 0, health, reflection,
# maps, a short stream, localize, a client killed mid-stream, SIGTERM -> exit 0, restart
# on the same database, an access token, TLS and the health check that reads the config.
# Usage: server_cli_test.sh RATSLAM_SERVER RATSLAM_CLIENT RATSLAM_MAP REFLECTION_PROBE RATSLAM_SIM CONFIG WORKDIR
set -eu
server=$1 client=$2 map_tool=$3 probe=$4 sim=$5 config=$6 dir=$7
rm -rf "$dir" && mkdir -p "$dir"
fail() { echo "FAILED: $*"; [ -f "$dir/server.log" ] && cat "$dir/server.log"; exit 1; }

start() {
  "$server" --listen 127.0.0.1:0 --db "$dir/maps.db" "$@" > "$dir/server.log" 2>&1 &
  pid=$!
  for _ in $(seq 100); do
    addr=$(sed -n 's/^listening on //p' "$dir/server.log")
    [ -n "$addr" ] && return 0
    sleep 0.1
  done
  fail "the server did not say where it listens"
}
stop() {
  kill -TERM "$pid"
  set +e; wait "$pid"; code=$?; set -e
  [ "$code" = 0 ] || fail "the server exited $code on SIGTERM"
  grep -q "every map is committed" "$dir/server.log" || fail "no shutdown message"
}

start
"$client" --server "$addr" health | grep -q SERVING || fail "health"
services=$("$probe" "$addr") || fail "reflection"
for s in ratslam.v1.SlamService ratslam.v1.MapService grpc.health.v1.Health; do
  echo "$services" | grep -qx "$s" || fail "reflection does not list $s: $services"
done
"$client" --server "$addr" maps create loop --config "$config" | grep -q "created map 'loop'" || fail "create"
# A watcher sees the stream below as it happens: the session open, experiences, poses.
"$client" --server "$addr" watch loop --events 30 > "$dir/watch.log" 2>&1 &
watcher=$!
for _ in $(seq 100); do grep -q "resync" "$dir/watch.log" && break; sleep 0.1; done
out=$("$client" --server "$addr" stream --map loop --quiet --out "$dir/traj.tum") || fail "stream: $out"
wait "$watcher" || fail "watch: $(cat "$dir/watch.log")"
grep -q "^v0 resync" "$dir/watch.log" || fail "watch began without a resync: $(cat "$dir/watch.log")"
grep -q "session 1 (ratslam-client@[0-9]*) opened" "$dir/watch.log" || fail "watch missed the session: $(cat "$dir/watch.log")"
grep -q "+[0-9]* experiences.* at (" "$dir/watch.log" || fail "watch showed no experience or pose: $(cat "$dir/watch.log")"
echo "$out" | grep -q "749 of 749 answered" || fail "not every frame answered: $out"
echo "$out" | grep -q "42 created" || fail "unexpected landmarks: $out"
[ "$(grep -vc '^#' "$dir/traj.tum")" = 749 ] || fail "trajectory has not 749 poses"
# Each pose carries its own frame's timestamp (the simulated loop's 0.2 s apart), and the
# poses are scored against the route's truth.
grep -v '^#' "$dir/traj.tum" | awk 'NR > 1 && ($1 - last < 0.19 || $1 - last > 0.21) { exit 1 } { last = $1 }' ||
  fail "trajectory timestamps are not the frames' own"
echo "$out" | grep -q "position error  rmse" || fail "no position error against the truth: $out"
echo "$out" | grep -q "SE(2) aligned" || fail "the error does not say how it was aligned: $out"
# A localisation stream of part of the loop: pose lines under a header, the error as asked
# for, and no loop closures claimed on a map it never changes.
out=$("$client" --server "$addr" stream --map loop --mode localize --count 60 --every 20 --align sim3 --quiet) ||
  fail "localize stream: $out"
echo "$out" | grep -q "^  frame .*landmark .*experience" || fail "no header over the pose lines: $out"
echo "$out" | grep -q "Sim(2) aligned" || fail "--align sim3 was not used: $out"
echo "$out" | grep -q "loop closures" && fail "a localisation stream claims loop closures: $out"
echo "$out" | grep -q "places          localised on [1-9]" || fail "the stream was never localised by its places: $out"
# One PNG of the route, sent as a file: the landmark it shows and where it was seen.
"$sim" --route loop --out "$dir/sim" --count 80 --quiet > /dev/null || fail "ratslam-sim"
out=$("$client" --server "$addr" localize --map loop --image "$dir/sim/000060.png") || fail "localize: $out"
echo "$out" | grep -q "^landmarks: FOUND: landmark" || fail "localize did not find frame 60: $out"
echo "$out" | grep -q "experience .* at (" || fail "localize gave no experiences: $out"
echo "$out" | grep -q "^places: TENTATIVE\|^places: LOST" || fail "one image claimed to be sure of its place: $out"
# With the ten frames before it, the place is known.
prev=""
for i in 50 51 52 53 54 55 56 57 58 59; do prev="$prev $dir/sim/0000$i.png"; done
# shellcheck disable=SC2086
out=$("$client" --server "$addr" localize --map loop --image "$dir/sim/000060.png" --previous $prev --travelled 0.4) ||
  fail "localize a sequence: $out"
echo "$out" | grep -q "^places: LOCALISED, confidence .* from 10 frames" || fail "the sequence was not localised: $out"
echo "$out" | grep -q "^     1 " || fail "no ranked candidates: $out"
# The map's content: the graph as JSON, a landmark as a PNG.
out=$("$client" --server "$addr" graph loop --out "$dir/graph.json") || fail "graph: $out"
echo "$out" | grep -q "links, 42 landmarks written to" || fail "graph: $out"
python3 -c "import json, sys; g = json.load(open(sys.argv[1])); assert len(g['landmarks']) == 42, len(g['landmarks'])" \
  "$dir/graph.json" || fail "graph.json does not hold 42 landmarks"
# The map named by --map as well as by position; an unknown one gets a hint.
"$client" --server "$addr" stats --map loop > /dev/null || fail "stats --map"
out=$("$client" --server "$addr" metrics) || fail "metrics: $out"
echo "$out" | grep -q '^ratslam_frames_received_total{map="loop",mode="mapping"} [1-9]' ||
  fail "metrics did not count the stream's frames: $out"
out=$("$client" --server "$addr" stats no-such-map 2>&1) && fail "stats of a map that does not exist succeeded"
echo "$out" | grep -q "maps create NAME" || fail "no hint for a map that does not exist: $out"
# Experience 0 and landmark 0 keep their ids (a protobuf default would be left out).
python3 -c "import json, sys; g = json.load(open(sys.argv[1]))
assert g['experiences'][0]['id'] in ('0', 0), g['experiences'][0]
assert any(l['id'] in ('0', 0) for l in g['landmarks']), g['landmarks'][0]" \
  "$dir/graph.json" || fail "graph.json leaves out the ids that are 0"
out=$("$client" --server "$addr" landmark loop 41 --out "$dir/landmark.png") || fail "landmark: $out"
[ "$(head -c 8 "$dir/landmark.png" | od -An -tx1 | tr -d ' ')" = 89504e470d0a1a0a ] || fail "landmark.png is no PNG"
# A client killed in the middle of its stream: its session ends, not cleanly.
"$client" --server "$addr" stream --map loop --client doomed --laps 50 --quiet > /dev/null 2>&1 &
doomed=$!
# Killed once its session is open and a few frames in (a loaded machine or a sanitizer
# build can take seconds to get there).
for _ in $(seq 300); do
  grep -q "opened by 'doomed'" "$dir/server.log" && break
  sleep 0.1
done
grep -q "opened by 'doomed'" "$dir/server.log" || fail "the doomed client never opened its session"
sleep 0.5
kill -KILL "$doomed"
wait "$doomed" 2>/dev/null || true
set +e; out=$("$client" --server "$addr" stream --map nope --quiet 2>&1); code=$?; set -e
[ "$code" = 1 ] && echo "$out" | grep -q "NOT_FOUND" || fail "unknown map: exit $code: $out"
stop

"$map_tool" --db "$dir/maps.db" info loop | grep "doomed" | grep -q "(not clean)" ||
  fail "the killed client's session is not marked unclean: $("$map_tool" --db "$dir/maps.db" info loop)"
# The session table lines up however long the client names ("ratslam-client@PID") and
# end times ("... (not clean)"): every row's frame count ends under the header's "frames".
"$map_tool" --db "$dir/maps.db" info loop | awk '
  / id client / { end = index($0, "frames") + 5; next }
  end && NF >= 7 { rows++; if (substr($0, end, 1) !~ /[0-9]/ || substr($0, end + 1, 2) != "  ") bad = 1 }
  END { exit !(rows >= 2 && !bad) }' ||
  fail "the session table does not line up: $("$map_tool" --db "$dir/maps.db" info loop)"
start  # the same database, a new process
"$client" --server "$addr" stats loop | grep -q "landmarks       42" || fail "the map did not survive a restart"
"$client" --server "$addr" maps export loop "$dir/loop.db" | grep -q "exported" || fail "export"
(cd "$dir" && sha256sum -c loop.db.sha256 > /dev/null) || fail "the export's .sha256 does not check with sha256sum"
# An export never writes over a file, unless told to.
echo "another map" > "$dir/taken.db"
set +e; out=$("$client" --server "$addr" maps export loop "$dir/taken.db" 2>&1); code=$?; set -e
[ "$code" = 2 ] && echo "$out" | grep -q "taken.db exists.*--force" && [ "$(cat "$dir/taken.db")" = "another map" ] &&
  [ ! -e "$dir/taken.db.sha256" ] || fail "export wrote over a file ($code): $out"
"$client" --server "$addr" maps export loop "$dir/taken.db" --force | grep -q "exported" &&
  cmp -s "$dir/taken.db" "$dir/loop.db" || fail "export --force"
"$client" --server "$addr" maps import "$dir/loop.db" --as copy | grep -q "imported map 'copy' (checked against" ||
  fail "import"
# A damaged copy of the file, with the export's digest beside it, is refused.
cp "$dir/loop.db" "$dir/damaged.db" && sed "s/loop.db/damaged.db/" "$dir/loop.db.sha256" > "$dir/damaged.db.sha256"
printf '\001' | dd of="$dir/damaged.db" bs=1 seek=5000 conv=notrunc 2>/dev/null
set +e; out=$("$client" --server "$addr" maps import "$dir/damaged.db" --as damaged 2>&1); code=$?; set -e
[ "$code" != 0 ] && echo "$out" | grep -q "DATA_LOSS" || fail "a damaged file was imported: $out"
"$client" --server "$addr" maps list | grep -q "^copy" || fail "list"
stop
# With an access token, health stays open (as load balancers expect) and reflection,
# which would describe the API to anyone, is not served.
echo "tok-$$" > "$dir/token"
echo "access_token_file: \"$dir/token\"" > "$dir/token.pbtxt"
start --config "$dir/token.pbtxt"
"$client" --server "$addr" health | grep -q SERVING || fail "health with a token"
if "$probe" "$addr" > /dev/null 2>&1; then fail "reflection is served without the token"; fi
stop
# TLS: `health --server-config` (the Docker image's HEALTHCHECK) reads the server's config
# and follows its port (a wildcard listen address asked on loopback) and its TLS, where a
# plaintext health check fails.
openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost -addext "subjectAltName=DNS:localhost,IP:127.0.0.1" \
  -keyout "$dir/tls.key" -out "$dir/tls.crt" > /dev/null 2>&1 || fail "openssl could not make a certificate"
echo "tls { cert_file: \"$dir/tls.crt\" key_file: \"$dir/tls.key\" }" > "$dir/tls.pbtxt"
start --config "$dir/tls.pbtxt"
{ echo "listen: \"0.0.0.0:${addr##*:}\""; cat "$dir/tls.pbtxt"; } > "$dir/tls_health.pbtxt"
"$client" health --server-config "$dir/tls_health.pbtxt" | grep -q SERVING || fail "health --server-config over TLS"
if "$client" --server "$addr" health > /dev/null 2>&1; then fail "a plaintext health check passed over TLS"; fi
"$client" --server "localhost:${addr##*:}" --ca "$dir/tls.crt" health | grep -q SERVING || fail "verified health over TLS"
stop
echo "ratslam-server works"
