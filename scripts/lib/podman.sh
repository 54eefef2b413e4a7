# shellcheck shell=bash
# What scripts/docker-test.sh and scripts/deb-test.sh share: rootful podman set up for these
# machines, and the Debian 12 base image made from the machine's Debian mirror. Sourced;
# the caller defines say and fail.

# These sandboxed machines (cgroups v1 in hybrid mode, a hard limit on open files) refuse
# podman's defaults: crun does not run on hybrid cgroups, and the default rlimits (nofile
# 1048576) cannot be set. runc with cgroupfs, and limits within the hard ones, work.
# Writes $1/containers.conf and exports CONTAINERS_CONF, unless it is set already.
podman_configure() {
  local cache=$1
  [ -n "${CONTAINERS_CONF:-}" ] && return 0
  local nofile nproc
  nofile=$(ulimit -Hn)
  [ "$nofile" = unlimited ] && nofile=1048576
  nproc=$(ulimit -Hu)
  { [ "$nproc" = unlimited ] || [ "$nproc" -gt 32768 ]; } && nproc=32768
  cat > "$cache/containers.conf" <<CONF
# Written by scripts/lib/podman.sh for this machine.
[containers]
default_ulimits = ["nofile=$nofile:$nofile", "nproc=$nproc:$nproc"]
[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"
CONF
  export CONTAINERS_CONF="$cache/containers.conf"
}

# docker.io/library/debian:12 (and :bookworm), made once with mmdebstrap (minbase) and kept:
# the tarball in $1, the image in podman's storage. RATSLAM_DOCKER_FRESH_BASE=1 makes it again.
podman_debian_base() {
  local cache=$1 base=docker.io/library/debian:12
  if [ "${RATSLAM_DOCKER_FRESH_BASE:-0}" = 1 ]; then
    rm -f "$cache/debian-12-minbase.tar"
    podman rmi -f "$base" docker.io/library/debian:bookworm > /dev/null 2>&1 || true
  fi
  if podman image exists "$base"; then
    say "using $base from podman's storage"
  else
    if [ ! -s "$cache/debian-12-minbase.tar" ]; then
      say "making $base with mmdebstrap (bookworm, minbase, from deb.debian.org)"
      mmdebstrap --variant=minbase --format=tar --quiet bookworm "$cache/debian-12-minbase.tar.part" \
        "deb http://deb.debian.org/debian bookworm main" \
        "deb http://deb.debian.org/debian bookworm-updates main" \
        "deb http://deb.debian.org/debian-security bookworm-security main" || fail "mmdebstrap"
      mv "$cache/debian-12-minbase.tar.part" "$cache/debian-12-minbase.tar"
    fi
    podman import --quiet --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
      --change 'CMD ["bash"]' "$cache/debian-12-minbase.tar" "$base" > /dev/null || fail "podman import"
  fi
  podman tag "$base" docker.io/library/debian:bookworm
}
