#!/usr/bin/env bash
# The Debian packages, installed and run as a deployer would, in a clean Debian 12 with
# systemd running (a podman container of the Docker test's base image, systemd as its
# first process); fails on any step:
#   1. cpack makes the packages from the build (cmake/RatslamPackage.cmake);
#   2. without systemd running (a chroot, a container's build): apt installs them, the
#      service is enabled for the next boot, and the server runs by hand as ratslam;
#   3. with systemd: apt installs ratslam-server and ratslam-tools from the files (dpkg -i,
#      with what they depend on from the Debian mirror); the postinst makes the ratslam
#      system user and a token and starts the service; systemd-analyze verify passes on
#      the unit, and libratslam-dev's dependencies resolve;
#   4. the service runs as ratslam, with no capabilities (bounding set included), no new
#      privileges, a seccomp filter, /usr and /etc read-only, and every namespace its
#      hardening asks for (the journal says none was skipped), in /var/lib/ratslam;
#      systemd-analyze security rates it OK; a call without the token is refused;
#   5. ratslam-client streams the demo's simulated loop to it;
#   6. systemctl stop (SIGTERM) ends it cleanly, every map committed; started again it has
#      the same map; the package installed again (an upgrade) restarts it; removed, it
#      stops, and installed again it runs on the same map;
#   7. purge stops it and removes the unit, /etc/ratslam and the token, and keeps the maps.
# The container is removed on exit, failed or not. About two minutes with the base image and
# Debian's packages cached (the host's apt cache is the container's). Needs root, podman,
# runc and mmdebstrap (scripts/debian-packages-docker.txt).
#
# Environment: RATSLAM_BUILD_DIR (default build/) is the build packaged; RATSLAM_DOCKER_CACHE
# as for scripts/docker-test.sh.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${RATSLAM_BUILD_DIR:-$root/build}"
cache="${RATSLAM_DOCKER_CACHE:-/var/cache/ratslam-docker}"
image=ratslam-deb-test-systemd
machine="ratslam-deb-$$"
tmp="$(mktemp -d)"
step_name="setup" step_start=$SECONDS start=$SECONDS

say() { echo "deb-test: $*"; }
step() {
  step_name=$1 step_start=$SECONDS
  say "$step_name ..."
}
step_done() { say "$step_name: done in $((SECONDS - step_start)) s"; }
fail() {
  echo "deb-test: FAILED in step '$step_name': $*" >&2
  exit 1
}
cleanup() {
  local status=$?
  if [ "$status" != 0 ] && podman container exists "$machine" 2> /dev/null; then
    echo "--- the service's journal" >&2
    podman exec "$machine" journalctl -u ratslam-server --no-pager 2>&1 | tail -n 30 >&2 || true
  fi
  podman rm -f -t 0 "$machine" > /dev/null 2>&1 || true
  rm -rf "$tmp"
  exit "$status"
}
trap cleanup EXIT
# shellcheck source-path=SCRIPTDIR
. "$root/scripts/lib/podman.sh"

[ "$(id -u)" = 0 ] || fail "run as root (rootful podman; CI runs as root)"
for tool in podman runc mmdebstrap cpack; do
  command -v "$tool" > /dev/null || fail "$tool is missing: apt-get install $(grep -v '^\s*#' "$root/scripts/debian-packages-docker.txt" | xargs)"
done
[ -f "$build/CPackConfig.cmake" ] || fail "no CPackConfig.cmake in $build: build first (scripts/build.sh)"
mkdir -p "$cache"
podman_configure "$cache"
# A command in the machine, as root.
on() { podman exec "$machine" "$@"; }

# --- 1. The packages
step "cpack"
(cd "$build" && cpack -G DEB -B "$tmp/debs") > "$tmp/cpack.log" 2>&1 || { tail -n 20 "$tmp/cpack.log" >&2; fail "cpack"; }
rm -rf "$tmp/debs/_CPack_Packages"
server_deb=$(cd "$tmp/debs" && ls ratslam-server_*.deb)
tools_deb=$(cd "$tmp/debs" && ls ratslam-tools_*.deb)
dev_deb=$(cd "$tmp/debs" && ls libratslam-dev_*.deb)
say "$(cd "$tmp/debs" && ls -s --block-size=K ./*.deb | tr '\n' ' ')"
step_done

# --- 2. Without systemd
step "install where systemd does not run"
podman_debian_base "$cache"
# systemd is in every Debian installation but not in the minimal base image.
cat > "$tmp/Containerfile" <<'CONTAINERFILE'
FROM docker.io/library/debian:12
RUN apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends systemd \
    > /dev/null && rm -rf /var/lib/apt/lists/*
CONTAINERFILE
podman build --pull=never -q -v /var/cache/apt/archives:/var/cache/apt/archives -t "$image" -f "$tmp/Containerfile" \
  "$tmp" > "$tmp/build.log" 2>&1 || { tail -n 20 "$tmp/build.log" >&2; fail "podman build (systemd)"; }
apt_install="apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends"
# The same image, its first process a shell: dpkg configures, systemctl has nothing to talk to.
podman run --rm -v /var/cache/apt/archives:/var/cache/apt/archives -v "$tmp/debs:/debs:ro" "$image" bash -c "
  set -e
  $apt_install /debs/$server_deb /debs/$tools_deb > /tmp/apt.log 2>&1 || { tail -n 30 /tmp/apt.log; exit 1; }
  test -L /etc/systemd/system/multi-user.target.wants/ratslam-server.service || { echo 'not enabled'; exit 1; }
  runuser -u ratslam -- ratslam-server --config /etc/ratslam/server.pbtxt > /tmp/server.log 2>&1 &
  for _ in \$(seq 100); do ratslam-client health --server-config /etc/ratslam/server.pbtxt > /dev/null 2>&1 && break; sleep 0.1; done
  ratslam-client --token-file /etc/ratslam/token stream --map loop --create --count 50 --quiet | grep -q '50 of 50 answered' ||
    { cat /tmp/server.log; exit 1; }
  test -s /var/lib/ratslam/maps.db
" > "$tmp/nosystemd.log" 2>&1 || { cat "$tmp/nosystemd.log" >&2; fail "installed and run without systemd"; }
step_done

# --- 3. A clean Debian 12 with systemd, and the packages installed in it
step "install into a clean Debian 12 with systemd"
# --privileged: systemd as on a machine of its own, so that the unit's namespaces and
# filters are really set up (a container's defaults refuse some, and systemd skips them).
podman run -d --name "$machine" --privileged --systemd=always -v /var/cache/apt/archives:/var/cache/apt/archives \
  -v "$tmp/debs:/debs:ro" "$image" /lib/systemd/systemd > /dev/null || fail "podman run"
for _ in $(seq 60); do
  state=$(on systemctl is-system-running 2> /dev/null || true)
  case "$state" in running | degraded) break ;; esac
  sleep 0.5
done
case "$state" in running | degraded) ;; *) fail "systemd did not start: $state" ;; esac
on bash -c "$apt_install /debs/$server_deb /debs/$tools_deb" > "$tmp/apt.log" 2>&1 ||
  { tail -n 30 "$tmp/apt.log" >&2; fail "apt-get install"; }
for package in ratslam-server ratslam-tools; do
  on dpkg-query -W -f '${Status}' "$package" | grep -q "install ok installed" || fail "$package is not installed"
done
say "installed with $(grep -c '^Setting up' "$tmp/apt.log") packages set up"
on apt-get install -s -y --no-install-recommends "/debs/$dev_deb" > "$tmp/apt-dev.log" 2>&1 ||
  { tail -n 20 "$tmp/apt-dev.log" >&2; fail "libratslam-dev's dependencies do not resolve"; }
out=$(on systemd-analyze verify ratslam-server.service 2>&1) || fail "systemd-analyze verify: $out"
[ -z "$out" ] || fail "systemd-analyze verify has something to say: $out"
step_done

# --- 4. The service as the unit says
step "the service, hardened"
for _ in $(seq 60); do
  on ratslam-client health --server-config /etc/ratslam/server.pbtxt > /dev/null 2>&1 && break
  sleep 0.5
done
on ratslam-client health --server-config /etc/ratslam/server.pbtxt > /dev/null || fail "the service is not serving"
[ "$(on systemctl is-enabled ratslam-server)" = enabled ] || fail "the service is not enabled"
user=$(on getent passwd ratslam) || fail "no ratslam user"
uid=$(echo "$user" | cut -d: -f3)
[ "$uid" -lt 1000 ] || fail "ratslam is not a system user: $user"
[ "$(on stat -c '%U:%G %a' /etc/ratslam)" = "root:ratslam 750" ] || fail "/etc/ratslam: $(on stat -c '%U:%G %a' /etc/ratslam)"
[ "$(on stat -c '%U:%G %a' /var/lib/ratslam)" = "ratslam:ratslam 750" ] ||
  fail "/var/lib/ratslam: $(on stat -c '%U:%G %a' /var/lib/ratslam)"
pid=$(on systemctl show -p MainPID --value ratslam-server)
status=$(on cat "/proc/$pid/status")
echo "$status" | grep -qx "Uid:\s*$uid\s*$uid\s*$uid\s*$uid" || fail "the server does not run as ratslam: $(echo "$status" | grep Uid)"
for set in CapInh CapPrm CapEff CapBnd CapAmb; do
  echo "$status" | grep -qx "$set:\s*0*" || fail "the server has capabilities: $(echo "$status" | grep Cap)"
done
echo "$status" | grep -qx 'NoNewPrivs:\s*1' || fail "the server may gain privileges"
echo "$status" | grep -qx 'Seccomp:\s*2' || fail "the server has no seccomp filter"
journal=$(on journalctl -u ratslam-server --no-pager)
if echo "$journal" | grep -i -e 'ignoring' -e 'failed'; then
  fail "systemd skipped part of the unit's hardening (above)"
fi
# The service's own view: its filesystem is read-only but for its state directory (root's
# view from outside it is not).
on touch /etc/ratslam/x && on rm /etc/ratslam/x || fail "root cannot write /etc/ratslam"
for dir in /usr/bin /etc/ratslam /var/lib; do
  out=$(on nsenter -t "$pid" -m touch "$dir/x" 2>&1 || true)
  echo "$out" | grep -q "Read-only file system" || fail "the service can write $dir: $out"
done
out=$(on nsenter -t "$pid" -m sh -c 'touch /var/lib/ratslam/x && rm /var/lib/ratslam/x' 2>&1) ||
  fail "the service cannot write its state directory: $out"
[ "$(on stat -c '%U:%G %a' /etc/ratslam/token)" = "root:ratslam 640" ] ||
  fail "/etc/ratslam/token: $(on stat -c '%U:%G %a' /etc/ratslam/token)"
out=$(on ratslam-client maps list 2>&1) && fail "a call without the token passed: $out"
echo "$out" | grep -q UNAUTHENTICATED || fail "a call without the token: $out"
exposure=$(on systemd-analyze security ratslam-server --no-pager 2>&1 | sed -n 's/.*Overall exposure level for ratslam-server.service: \([0-9.]*\) \([A-Z]*\).*/\1 \2/p')
say "systemd-analyze security: exposure $exposure"
case "$exposure" in *" OK" | *" SAFE") ;; *) fail "systemd-analyze security rates the unit '$exposure', not OK" ;; esac
step_done

# --- 5. The demo's stream
landmarks() { sed -n 's/^  landmarks *\([0-9][0-9]*\).*/\1/p'; }
client() { on ratslam-client --token-file /etc/ratslam/token "$@"; }
step "stream the simulated loop"
out=$(client stream --map loop --create --count 200 --quiet) || fail "stream: $out"
echo "$out" | grep -q "200 of 200 answered" || fail "not every frame answered: $out"
before=$(client stats loop | landmarks)
[ -n "$before" ] && [ "$before" -gt 0 ] || fail "the map has no landmarks"
say "mapped 200 frames: $before landmarks"
step_done

# --- 6. Stop, start, upgrade, remove
step "stop (SIGTERM), start, reinstall, remove, install"
on systemctl stop ratslam-server || fail "systemctl stop"
[ "$(on systemctl show -p Result --value ratslam-server)" = success ] || fail "the stop was not clean"
[ "$(on systemctl show -p ExecMainStatus --value ratslam-server)" = 0 ] || fail "the server did not exit 0"
journal=$(on journalctl -u ratslam-server --no-pager)
echo "$journal" | grep -q "every map is committed" || fail "no clean shutdown in the journal"
info=$(on ratslam-map --db /var/lib/ratslam/maps.db info loop) || fail "ratslam-map: $info"
echo "$info" | grep -q "(not clean)" && fail "a session did not end cleanly: $info"
on systemctl start ratslam-server || fail "systemctl start"
wait_serving() {
  for _ in $(seq 60); do
    on ratslam-client health --server-config /etc/ratslam/server.pbtxt > /dev/null 2>&1 && return 0
    sleep 0.5
  done
  fail "the service is not serving again"
}
wait_serving
[ "$(client stats loop | landmarks)" = "$before" ] || fail "the map changed across a restart"
old_pid=$(on systemctl show -p MainPID --value ratslam-server)
on bash -c "DEBIAN_FRONTEND=noninteractive apt-get install -y --reinstall /debs/$server_deb" > "$tmp/apt.log" 2>&1 ||
  { tail -n 20 "$tmp/apt.log" >&2; fail "apt-get install --reinstall"; }
wait_serving
[ "$(on systemctl show -p MainPID --value ratslam-server)" != "$old_pid" ] || fail "the upgrade did not restart the service"
[ "$(client stats loop | landmarks)" = "$before" ] || fail "the map changed across an upgrade"
on bash -c "DEBIAN_FRONTEND=noninteractive apt-get remove -y ratslam-server" > "$tmp/apt.log" 2>&1 ||
  { tail -n 20 "$tmp/apt.log" >&2; fail "apt-get remove"; }
on systemctl is-active ratslam-server > /dev/null 2>&1 && fail "the service runs after a remove"
on test -s /etc/ratslam/token || fail "remove took the token (only purge should)"
on bash -c "$apt_install /debs/$server_deb" > "$tmp/apt.log" 2>&1 || { tail -n 20 "$tmp/apt.log" >&2; fail "apt-get install (again)"; }
wait_serving
[ "$(client stats loop | landmarks)" = "$before" ] || fail "the map changed across a remove and install"
step_done

# --- 7. Purge
step "purge"
on bash -c "DEBIAN_FRONTEND=noninteractive apt-get purge -y ratslam-server" > "$tmp/apt.log" 2>&1 ||
  { tail -n 20 "$tmp/apt.log" >&2; fail "apt-get purge"; }
on systemctl is-active ratslam-server > /dev/null 2>&1 && fail "the service runs after a purge"
on test -e /lib/systemd/system/ratslam-server.service && fail "the purge left the unit"
on test -e /etc/ratslam && fail "the purge left /etc/ratslam: $(on ls -la /etc/ratslam)"
on test -s /var/lib/ratslam/maps.db || fail "the purge removed the maps"
step_done

say "passed in $((SECONDS - start)) s"
