#!/usr/bin/env bash
# The Docker image, really built and run, with Debian's podman (no Docker engine needed):
# docker/Dockerfile and docker/compose.yaml are used unchanged. Our machines have no
# Docker engine and no registry, so reading the files was all a test could do; this
# builds the image and runs it as its users would, and fails on any step:
#   1. the base image docker.io/library/debian:12, made once with mmdebstrap from the
#      machine's Debian mirror and kept (the tarball in $RATSLAM_DOCKER_CACHE, the image
#      in podman's storage);
#   2. the image, `podman build --format docker` (the OCI format drops HEALTHCHECK);
#   3. the server in a container: its HEALTHCHECK turns healthy, a second container maps
#      a short stretch of the built-in simulated loop through it with ratslam-client,
#      SIGTERM stops it cleanly (exit 0, every map committed), ratslam-map reads the
#      database on the volume, and a new container on the same volume has the same map;
#   4. TLS and an access token on, on another port (a self-signed certificate): the
#      HEALTHCHECK follows them, a verified client with the token maps, plaintext fails;
#   5. compose: up reuses the image built in 2 (no second build), a client maps through
#      the port it publishes, and the map survives down and up; down -v removes it all.
#   6. docker/compose.postgres.yaml: PostgreSQL (its image built from debian:12,
#      docker/postgres.Dockerfile) and two servers on it; one is made to write a map, a
#      client streams through the other, which forwards, and either reports the writer.
# The containers and volumes it makes are removed on exit, failed or not; the images stay
# (the next run's build is cached). About 20 minutes from nothing on 2 cores, a few
# minutes when the image is cached. Needs root, podman, runc, mmdebstrap, podman-compose
# and openssl (scripts/debian-packages-docker.txt; .ci/run installs it).
#
# Environment: RATSLAM_DOCKER_CACHE (default /var/cache/ratslam-docker) holds the base
# tarball and the containers.conf; RATSLAM_DOCKER_FRESH_BASE=1 makes the base image
# again; CONTAINERS_CONF, when set, is used instead of the one written here;
# RATSLAM_DOCKER_MAX_MB (default 1000) is the most the image may weigh.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cache="${RATSLAM_DOCKER_CACHE:-/var/cache/ratslam-docker}"
image=ratslam-server  # the name docker/compose.yaml uses (localhost/ratslam-server:latest)
run_id="ratslam-dt-$$"
server="$run_id-server" maps="$run_id-maps" tls_maps="$run_id-tls-maps" project="$run_id"
tmp="$(mktemp -d)"
step_name="setup" step_start=$SECONDS start=$SECONDS
timings=()

say() { echo "docker-test: $*"; }
step() {
  step_name=$1 step_start=$SECONDS
  say "$step_name ..."
}
step_done() {
  timings+=("$(printf '%-46s %5d s' "$step_name" $((SECONDS - step_start)))")
  say "$step_name: done in $((SECONDS - step_start)) s"
}
fail() {
  echo "docker-test: FAILED in step '$step_name': $*" >&2
  exit 1
}
# The logs of the containers still there, to see why a step failed.
show_logs() {
  local c
  for c in $(podman ps -a --format '{{.Names}}' | grep "^$run_id" || true); do
    echo "--- podman logs $c" >&2
    podman logs "$c" 2>&1 | tail -n 40 >&2 || true
  done
}
cleanup() {
  local status=$?
  if [ "$status" != 0 ]; then
    echo "docker-test: FAILED (exit $status) in step '$step_name'" >&2
    show_logs
  fi
  if [ -f "$tmp/compose-started" ]; then
    compose down -t 20 -v > /dev/null 2>&1 || true
  fi
  if [ -f "$tmp/pg-compose-started" ]; then
    pg_compose down -t 20 -v > /dev/null 2>&1 || true
  fi
  local c
  for c in $(podman ps -a --format '{{.Names}}' 2>/dev/null | grep "^$run_id" || true); do
    podman rm -f -t 0 "$c" > /dev/null 2>&1 || true
  done
  local n
  for n in $(podman network ls --format '{{.Name}}' 2>/dev/null | grep "^$run_id" || true); do
    podman network rm -f "$n" > /dev/null 2>&1 || true
  done
  local v
  for v in $(podman volume ls --format '{{.Name}}' 2>/dev/null | grep "^$run_id" || true); do
    podman volume rm -f "$v" > /dev/null 2>&1 || true
  done
  rm -rf "$tmp"
  exit "$status"
}
trap cleanup EXIT
# shellcheck source-path=SCRIPTDIR
. "$root/scripts/lib/podman.sh"

# --- What it needs
[ "$(id -u)" = 0 ] || fail "run as root (rootful podman; CI runs as root)"
for tool in podman runc mmdebstrap podman-compose openssl; do
  command -v "$tool" > /dev/null || fail "$tool is missing: apt-get install $(grep -v '^\s*#' "$root/scripts/debian-packages-docker.txt" | xargs)"
done
mkdir -p "$cache"
podman_configure "$cache"

# podman without the noise of machines without systemd: podman run and rm report, as
# errors, that they cannot add or remove the health check's systemd timer (podman
# healthcheck run below runs the check itself).
pod() { podman "$@" 2> >(grep -v 'unable to get systemd connection' >&2); }
# Runs podman-compose on docker/compose.yaml as project $project, on port $port.
compose() {
  RATSLAM_PORT="$port" podman-compose -p "$project" -f "$root/docker/compose.yaml" "$@"
}
# The same on docker/compose.postgres.yaml, as project $project-pg, on $port and $port2.
# The two servers' shared secret (cluster_key_file), new for each run.
cluster_key=$(od -An -tx1 -N32 /dev/urandom | tr -d ' \n')
pg_compose() {
  RATSLAM_PORT="$port" RATSLAM_PORT2="$port2" RATSLAM_DB_PASSWORD="$run_id" RATSLAM_CLUSTER_KEY="$cluster_key" \
    podman-compose -p "$project-pg" -f "$root/docker/compose.postgres.yaml" "$@"
}
# The container of service $1 of the $project-pg project.
pg_container() {
  podman ps --filter "label=io.podman.compose.project=$project-pg" \
    --filter "label=com.docker.compose.service=$1" --format '{{.Names}}' | head -n 1
}
# Runs the image's HEALTHCHECK (podman healthcheck run) until it passes: at most 60 s.
wait_healthy() {
  local c=$1
  for _ in $(seq 120); do
    if podman healthcheck run "$c" > /dev/null 2>&1; then
      [ "$(podman inspect -f '{{.State.Health.Status}}' "$c")" = healthy ] ||
        fail "$c: its health check passed, but podman says $(podman inspect -f '{{.State.Health.Status}}' "$c")"
      return 0
    fi
    [ "$(podman inspect -f '{{.State.Running}}' "$c")" = true ] || fail "$c exited: $(podman logs "$c" 2>&1 | tail -n 5)"
    sleep 0.5
  done
  fail "$c did not turn healthy in 60 s: $(podman healthcheck run "$c" 2>&1)"
}
# ratslam-client in a container of its own, on the network of container $1 (its
# localhost is the server's); the rest are ratslam-client's arguments.
client_of() {
  local c=$1
  shift
  pod run --rm --network "container:$c" "$image" ratslam-client "$@"
}
landmarks() { sed -n 's/^  landmarks *\([0-9][0-9]*\).*/\1/p'; }

# --- 1. The base image
step "base image"
podman_debian_base "$cache"
step_done

# --- 2. The image
step "build (podman build, docker/Dockerfile)"
before_id=$(podman image inspect -f '{{.Id}}' "$image" 2>/dev/null || true)
# The build's steps as they start, with the seconds since the build began; the whole log
# when it fails.
podman build --pull=never --format docker -f "$root/docker/Dockerfile" -t "$image" "$root" 2>&1 |
  tee "$tmp/build.log" | while IFS= read -r line; do
    case "$line" in
      "["*"] STEP "* | "STEP "*) say "$(printf '%5d s' $((SECONDS - step_start)))  ${line:0:110}" ;;
    esac
  done || { tail -n 40 "$tmp/build.log" >&2; fail "podman build (the log's end is above)"; }
say "$(grep -c -- '--> Using cache' "$tmp/build.log" || true) build steps from the cache"
image_id=$(podman image inspect -f '{{.Id}}' "$image")
[ "$image_id" = "$before_id" ] && say "the image is unchanged"
size=$(podman image inspect -f '{{.Size}}' "$image")
say "image size $((size / 1000000)) MB"
# 775 MB with the runtime list (most of it OpenCV's codecs: GDAL, FFmpeg); the build and
# test list in the runtime stage made it 2.87 GB.
[ "$size" -le $((${RATSLAM_DOCKER_MAX_MB:-1000} * 1000000)) ] ||
  fail "the image is over ${RATSLAM_DOCKER_MAX_MB:-1000} MB: does the runtime stage install more than scripts/debian-packages-runtime.txt?"
podman image inspect -f '{{json .Config.Healthcheck}}' "$image" | grep -q -- '--server-config' ||
  fail "the image has no HEALTHCHECK through ratslam-client health --server-config"
[ "$(podman image inspect -f '{{.Config.User}}' "$image")" = ratslam ] || fail "the image does not run as ratslam"
step_done

# --- 3. The server, a client in a second container, SIGTERM, a restart on the volume
step "run: health, a stream from a second container"
podman volume create "$maps" > /dev/null
pod run -d --name "$server" -v "$maps:/data" "$image" > /dev/null || fail "podman run"
wait_healthy "$server"
[ "$(podman exec "$server" id -u):$(podman exec "$server" id -g)" = 10001:10001 ] || fail "the server does not run as 10001:10001"
out=$(client_of "$server" stream --map loop --create --count 200 --quiet) || fail "stream: $out"
echo "$out" | grep -q "200 of 200 answered" || fail "not every frame answered: $out"
stats=$(client_of "$server" stats loop) || fail "stats: $stats"
before=$(echo "$stats" | landmarks)
[ -n "$before" ] && [ "$before" -gt 0 ] || fail "the map has no landmarks: $stats"
say "mapped 200 frames: $before landmarks"
step_done

step "SIGTERM, ratslam-map, a new container"
pod stop -t 30 "$server" > /dev/null || fail "podman stop"
code=$(podman inspect -f '{{.State.ExitCode}}' "$server")
[ "$code" = 0 ] || fail "the server exited $code on SIGTERM: $(podman logs "$server" 2>&1 | tail -n 5)"
podman logs "$server" 2>&1 | grep -q "every map is committed" || fail "no clean shutdown in the log"
pod rm "$server" > /dev/null
# The entrypoint runs the image's other programs: ratslam-map on the database it left.
info=$(pod run --rm -v "$maps:/data" "$image" ratslam-map --db /data/maps.db info loop) || fail "ratslam-map: $info"
echo "$info" | grep -q "(not clean)" && fail "ratslam-map: a session did not end cleanly: $info"
pod run -d --name "$server" -v "$maps:/data" "$image" > /dev/null || fail "podman run (again)"
wait_healthy "$server"
after=$(client_of "$server" stats loop | landmarks)
[ "$after" = "$before" ] || fail "the map did not survive a new container: $before landmarks, then $after"
pod rm -f -t 30 "$server" > /dev/null
step_done

# --- 4. TLS and a token, on another port: the health check follows the config
step "TLS and a token on port 50443"
mkdir -p "$tmp/secrets"
openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=localhost \
  -addext "subjectAltName=DNS:localhost,IP:127.0.0.1" \
  -keyout "$tmp/secrets/server.key" -out "$tmp/secrets/server.crt" > /dev/null 2>&1 || fail "openssl"
echo "token-$$-$RANDOM" > "$tmp/secrets/token"
chown -R 10001:10001 "$tmp/secrets" && chmod 600 "$tmp/secrets/server.key" "$tmp/secrets/token"
cat > "$tmp/server.pbtxt" <<'EOF'
listen: "0.0.0.0:50443"
db: "/data/maps.db"
access_token_file: "/run/secrets/token"
tls { cert_file: "/run/secrets/server.crt" key_file: "/run/secrets/server.key" }
EOF
chmod 644 "$tmp/server.pbtxt"
secrets=(-v "$tmp/secrets:/run/secrets:ro")
pod run -d --name "$server-tls" -v "$tls_maps:/data" "${secrets[@]}" \
  -v "$tmp/server.pbtxt:/etc/ratslam/server.pbtxt:ro" "$image" > /dev/null || fail "podman run (TLS)"
wait_healthy "$server-tls"
podman logs "$server-tls" 2>&1 | grep -q "listening on 0.0.0.0:50443" || fail "the TLS server is not on 50443"
if pod run --rm --network "container:$server-tls" "$image" \
  ratslam-client --server 127.0.0.1:50443 health > /dev/null 2>&1; then
  fail "a plaintext health check passed: TLS is not on"
fi
tls=(--server localhost:50443 --ca /run/secrets/server.crt)
out=$(pod run --rm --network "container:$server-tls" "${secrets[@]}" "$image" \
  ratslam-client "${tls[@]}" maps list 2>&1) && fail "a call without the token passed: $out"
echo "$out" | grep -q UNAUTHENTICATED || fail "a call without the token: $out"
out=$(pod run --rm --network "container:$server-tls" "${secrets[@]}" "$image" \
  ratslam-client "${tls[@]}" --token-file /run/secrets/token stream --map tls --create --count 50 --quiet) ||
  fail "stream over TLS: $out"
echo "$out" | grep -q "50 of 50 answered" || fail "not every frame answered over TLS: $out"
pod stop -t 30 "$server-tls" > /dev/null
[ "$(podman inspect -f '{{.State.ExitCode}}' "$server-tls")" = 0 ] || fail "the TLS server did not exit 0 on SIGTERM"
step_done

# --- 5. compose
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
step "compose: up, stream, down, up, down -v"
say "publishing on 127.0.0.1:$port"
touch "$tmp/compose-started"
compose up -d > "$tmp/compose.log" 2>&1 || { cat "$tmp/compose.log" >&2; fail "compose up"; }
grep -q "STEP 1/" "$tmp/compose.log" && fail "compose built the image again"
[ "$(podman image inspect -f '{{.Id}}' "$image")" = "$image_id" ] || fail "compose changed the image"
container=$(podman ps --filter "label=io.podman.compose.project=$project" --format '{{.Names}}' | head -n 1)
[ -n "$container" ] || fail "compose started no container"
wait_healthy "$container"
# Through the port compose publishes on the host's loopback.
host_client() { pod run --rm --network host "$image" ratslam-client --server "127.0.0.1:$port" "$@"; }
out=$(host_client stream --map compose --create --count 100 --quiet) || fail "stream through the published port: $out"
echo "$out" | grep -q "100 of 100 answered" || fail "not every frame answered through compose: $out"
before=$(host_client stats compose | landmarks)
compose down -t 20 > "$tmp/compose.log" 2>&1 || { cat "$tmp/compose.log" >&2; fail "compose down"; }
podman volume exists "${project}_ratslam-maps" || fail "compose down removed the volume"
compose up -d > "$tmp/compose.log" 2>&1 || { cat "$tmp/compose.log" >&2; fail "compose up (again)"; }
container=$(podman ps --filter "label=io.podman.compose.project=$project" --format '{{.Names}}' | head -n 1)
wait_healthy "$container"
after=$(host_client stats compose | landmarks)
[ -n "$before" ] && [ "$after" = "$before" ] || fail "the map did not survive compose down and up: $before, then $after"
compose down -t 20 -v > "$tmp/compose.log" 2>&1 || { cat "$tmp/compose.log" >&2; fail "compose down -v"; }
rm -f "$tmp/compose-started"
podman volume exists "${project}_ratslam-maps" && fail "compose down -v left the volume"
step_done

# --- 6. PostgreSQL and two servers
port2=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
step "compose.postgres: PostgreSQL, two servers, a stream forwarded"
# Built here, in the docker format (compose would build the OCI format, which drops the
# HEALTHCHECK); compose then uses it.
podman build --pull=never --format docker -f "$root/docker/postgres.Dockerfile" -t ratslam-postgres "$root" \
  > "$tmp/pg-build.log" 2>&1 || { tail -n 40 "$tmp/pg-build.log" >&2; fail "podman build docker/postgres.Dockerfile"; }
touch "$tmp/pg-compose-started"
# PostgreSQL first, so that the servers find it accepting connections.
pg_compose up -d postgres > "$tmp/pg-compose.log" 2>&1 || { cat "$tmp/pg-compose.log" >&2; fail "compose up postgres"; }
say "the database image: $(( $(podman image inspect -f '{{.Size}}' ratslam-postgres) / 1000000 )) MB"
wait_healthy "$(pg_container postgres)"
pg_compose up -d > "$tmp/pg-compose.log" 2>&1 || { cat "$tmp/pg-compose.log" >&2; fail "compose up"; }
[ "$(podman image inspect -f '{{.Id}}' "$image")" = "$image_id" ] || fail "compose changed the server image"
one=$(pg_container replica-1) two=$(pg_container replica-2)
[ -n "$one" ] && [ -n "$two" ] || fail "compose did not start both servers"
wait_healthy "$one"
wait_healthy "$two"
client_at() { local p=$1; shift; pod run --rm --network host "$image" ratslam-client --server "127.0.0.1:$p" "$@"; }
client_at "$port" maps create shared > /dev/null || fail "maps create through server 1"
client_at "$port" graph shared --out /dev/null || fail "graph through server 1 (which then writes the map)"
out=$(client_at "$port2" stream --map shared --count 100 --quiet) || fail "stream through server 2: $out"
echo "$out" | grep -q "100 of 100 answered" || fail "not every frame answered through server 2: $out"
listed=$(client_at "$port2" maps list) || fail "maps list through server 2: $listed"
echo "$listed" | grep -q "written by replica-1:50051" || fail "server 2 does not say server 1 writes the map: $listed"
podman logs "$two" 2>&1 | grep -q "forwarded to replica-1:50051" || fail "server 2 did not forward the stream"
landmarks_there=$(client_at "$port2" stats shared | landmarks)
[ -n "$landmarks_there" ] && [ "$landmarks_there" -gt 0 ] || fail "the shared map has no landmarks"
say "100 frames through server 2, forwarded to server 1: $landmarks_there landmarks"
pg_compose down -t 20 -v > "$tmp/pg-compose.log" 2>&1 || { cat "$tmp/pg-compose.log" >&2; fail "compose down -v"; }
rm -f "$tmp/pg-compose-started"
step_done

say "steps:"
printf '  %s\n' "${timings[@]}"
say "the image $image: $((size / 1000000)) MB"
say "passed in $((SECONDS - start)) s"
