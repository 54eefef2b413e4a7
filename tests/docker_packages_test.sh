#!/bin/sh
# There is no Docker engine on our machines, so the image is checked by reading it: every
# stage of docker/Dockerfile installs the package list through scripts/install-deps.sh
# (scripts/debian-packages.txt), the same list .ci/run installs; the image runs the server
# as a non-root user with a health check; compose mounts a named volume at /data.
set -eu
root=$1
fail() { echo "FAILED: $*"; exit 1; }
df=$root/docker/Dockerfile
stages=$(grep -c '^FROM ' "$df")
installs=$(grep -c 'scripts/install-deps.sh' "$df")
[ "$stages" -ge 2 ] || fail "the Dockerfile is not multi-stage"
[ "$installs" = "$stages" ] || fail "$installs of $stages stages install scripts/debian-packages.txt"
grep -q 'debian-packages.txt' "$root/scripts/install-deps.sh" || fail "install-deps.sh does not read debian-packages.txt"
grep -q 'scripts/debian-packages.txt' "$root/.ci/run" || fail ".ci/run does not install scripts/debian-packages.txt"
grep -q '^FROM debian:12' "$df" || fail "not Debian 12"
grep -q '^USER ratslam' "$df" || fail "no non-root user"
grep -q '^HEALTHCHECK' "$df" && grep -q 'health' "$df" || fail "no health check through the health service"
grep -q 'VOLUME /data' "$df" || fail "no /data volume"
grep -q 'ratslam-maps:/data' "$root/docker/compose.yaml" || fail "compose has no named volume at /data"
grep -q 'db: "/data/' "$root/docker/server.pbtxt" || fail "the container's database is not on the volume"
echo "docker files agree"
