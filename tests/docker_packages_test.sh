#!/bin/sh
# The Docker files, read (scripts/docker-test.sh builds and runs the image with podman;
# this runs everywhere, in a second): the build stage installs the list .ci/run installs
# (scripts/debian-packages.txt), the runtime stage only scripts/debian-packages-runtime.txt
# (runtime_packages_test.sh checks that list against the programs); the image runs the
# server as a non-root user of fixed uid and gid, through the dispatching entrypoint, with
# a health check that reads the server's config; compose reuses the image and mounts a
# named volume at /data; nothing is published beyond the host's loopback; CI runs the
# Docker test.
set -eu
root=$1
fail() { echo "FAILED: $*"; exit 1; }
df=$root/docker/Dockerfile
[ "$(grep -c '^FROM ' "$df")" -ge 2 ] || fail "the Dockerfile is not multi-stage"
grep -q '^FROM debian:12 AS build' "$df" || fail "the build stage is not Debian 12"
[ "$(grep '^FROM ' "$df" | tail -n 1)" = "FROM debian:12" ] || fail "the runtime stage is not Debian 12"
# The build stage: install-deps.sh without arguments, the CI list.
build_stage=$(sed -n '/^FROM .* AS build/,/^FROM debian:12$/p' "$df")
runtime_stage=$(sed -n "$(grep -n '^FROM ' "$df" | tail -n 1 | cut -d: -f1),\$p" "$df")
echo "$build_stage" | grep -q 'RUN ./scripts/install-deps.sh &&' || fail "the build stage does not install scripts/debian-packages.txt"
grep -q 'debian-packages.txt' "$root/scripts/install-deps.sh" || fail "install-deps.sh does not read debian-packages.txt"
grep -q 'scripts/debian-packages.txt' "$root/.ci/run" || fail ".ci/run does not install scripts/debian-packages.txt"
echo "$runtime_stage" | grep -q 'install-deps.sh debian-packages-runtime.txt' ||
  fail "the runtime stage does not install scripts/debian-packages-runtime.txt"
echo "$runtime_stage" | grep -q 'install-deps.sh &&' && fail "the runtime stage installs the whole build list"
[ -s "$root/scripts/debian-packages-runtime.txt" ] || fail "no scripts/debian-packages-runtime.txt"
# The user: a fixed uid and gid, not a system account (useradd --system warns at 10001).
grep -q 'groupadd --gid 10001 ratslam' "$df" || fail "the ratslam group has no fixed gid"
grep -q 'useradd --uid 10001 --gid ratslam' "$df" || fail "the ratslam user has no fixed uid and group"
grep -q '^USER ratslam' "$df" || fail "no non-root user"
grep -q '^ENTRYPOINT \["ratslam-entrypoint"\]' "$df" || fail "the entrypoint is not docker/entrypoint.sh"
grep -q 'COPY docker/entrypoint.sh /usr/local/bin/ratslam-entrypoint' "$df" || fail "the image lacks the entrypoint"
grep -q 'exec ratslam-server --config /etc/ratslam/server.pbtxt' "$root/docker/entrypoint.sh" ||
  fail "the entrypoint does not run the server on the image's config"
grep -q '^HEALTHCHECK' "$df" || fail "no health check"
grep -q 'CMD \["ratslam-client", "health", "--server-config", "/etc/ratslam/server.pbtxt"\]' "$df" ||
  fail "the health check does not read the server's config (its port and TLS)"
grep -q 'COPY docker/server.pbtxt /etc/ratslam/server.pbtxt' "$df" || fail "the image's config is not docker/server.pbtxt"
grep -q 'VOLUME /data' "$df" || fail "no /data volume"
# Publishing: the loopback only, in the header's example and in compose.
grep -q 'docker run .*-p 127\.0\.0\.1:50051:50051' "$df" || fail "the header's docker run does not publish on 127.0.0.1"
grep -E -q -- '-p (0\.0\.0\.0:)?50051:' "$df" && fail "the header publishes the port on every interface"
grep -q '"127\.0\.0\.1:\${RATSLAM_PORT:-50051}:50051"' "$root/docker/compose.yaml" || fail "compose publishes beyond the loopback"
grep -q 'image: ratslam-server' "$root/docker/compose.yaml" || fail "compose does not name (and so reuse) the image"
grep -q 'ratslam-maps:/data' "$root/docker/compose.yaml" || fail "compose has no named volume at /data"
grep -q 'db: "/data/' "$root/docker/server.pbtxt" || fail "the container's database is not on the volume"
for d in build/ 'build-\*/' results/ out/ .cache/ .git/; do
  grep -qx "$d" "$root/.dockerignore" || fail ".dockerignore misses $d"
done
# CI: the Docker stage, run because .ci/run installs podman before the README's test command.
grep -q 'scripts/debian-packages-docker.txt' "$root/.ci/run" || fail ".ci/run does not install scripts/debian-packages-docker.txt"
grep -qx './scripts/test.sh' "$root/.ci/run" || fail ".ci/run does not run the README's test command as it is"
grep -q 'scripts/docker-test.sh' "$root/scripts/test.sh" || fail "scripts/test.sh does not run scripts/docker-test.sh"
for p in podman runc mmdebstrap podman-compose; do
  grep -qx "$p" "$root/scripts/debian-packages-docker.txt" || fail "scripts/debian-packages-docker.txt lacks $p"
done
echo "docker files agree"
