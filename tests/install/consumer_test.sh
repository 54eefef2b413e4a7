#!/bin/sh
# A build others can consume: installs this build to a temporary prefix, builds
# tests/install/consumer (find_package(ratslam), ratslam::client, ratslam::core, every
# installed header on its own) against it, and runs it against the installed ratslam-server.
# The install must not point back into the source or build tree.
# With --debs, the install is the Debian packages in PACKAGES_DIR unpacked into one tree
# (dpkg-deb -x; its usr/ is the prefix) instead of `cmake --install`.
# Usage: consumer_test.sh [--debs PACKAGES_DIR] BUILD_DIR CONSUMER_SOURCE WORKDIR GENERATOR CXX
set -eu
debs=
if [ "$1" = --debs ]; then
  debs=$2
  shift 2
fi
build=$1 consumer=$2 dir=$3 generator=$4 cxx=$5
rm -rf "$dir" && mkdir -p "$dir"
fail() { echo "FAILED: $*"; [ -f "$dir/server.log" ] && cat "$dir/server.log"; exit 1; }

if [ -n "$debs" ]; then
  prefix="$dir/root/usr"
  for deb in "$debs"/*.deb; do
    dpkg-deb -x "$deb" "$dir/root" || fail "dpkg-deb -x $deb"
  done
  [ -d "$prefix" ] || fail "no packages in $debs"
else
  prefix="$dir/prefix"
  cmake --install "$build" --prefix "$prefix" > "$dir/install.log" 2>&1 || fail "cmake --install: $(tail -20 "$dir/install.log")"
fi
for file in bin/ratslam-server bin/ratslam-client bin/ratslam-map \
            include/ratslam/core/engine.h include/ratslam/client/map_client.h include/ratslam/ratslam/v1/slam.grpc.pb.h \
            share/ratslam/proto/ratslam/v1/slam.proto share/ratslam/config/sim_loop.pbtxt share/ratslam/ratslam_plots.py; do
  [ -e "$prefix/$file" ] || fail "the install has no $file"
done
# The package, wherever the library folder is (lib/, or lib/x86_64-linux-gnu/ under /usr).
config=$(find "$prefix" -name ratslamConfig.cmake -path "*/cmake/ratslam/*")
[ -n "$config" ] || fail "the install has no ratslamConfig.cmake"
# Internal headers stay out of it.
[ ! -e "$prefix/include/ratslam/core/angles.h" ] || fail "an internal header was installed"
source_dir=$(cd "$consumer/../../.." && pwd)
if grep -rl -e "$source_dir/" -e "$(cd "$build" && pwd)/" "$(dirname "$config")"; then
  fail "the installed package refers to the source or build tree"
fi

cmake -S "$consumer" -B "$dir/consumer" -G "$generator" -DCMAKE_CXX_COMPILER="$cxx" -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$prefix" > "$dir/configure.log" 2>&1 || fail "configuring the consumer: $(cat "$dir/configure.log")"
grep "ratslam 0.1.0 at $(dirname "$config")" "$dir/configure.log" || fail "found another ratslam: $(cat "$dir/configure.log")"
cmake --build "$dir/consumer" --parallel 2 > "$dir/build.log" 2>&1 || fail "building the consumer: $(tail -40 "$dir/build.log")"

"$prefix/bin/ratslam-server" --listen 127.0.0.1:0 --db "$dir/maps.db" > "$dir/server.log" 2>&1 &
pid=$!
trap 'kill "$pid" 2> /dev/null || true' EXIT
addr=
for _ in $(seq 100); do
  addr=$(sed -n 's/^listening on //p' "$dir/server.log")
  [ -n "$addr" ] && break
  sleep 0.1
done
[ -n "$addr" ] || fail "the installed server did not say where it listens"

out=$("$dir/consumer/stream_frames" "$addr" "$prefix/share/ratslam/config/sim_loop.pbtxt" drive 60) ||
  fail "stream_frames: $out"
echo "$out" | tail -2
echo "$out" | grep -q "^frame 60: x " || fail "no pose for frame 60"
echo "$out" | grep -Eq "answered 60 of 60 frames; map 'drive': [1-9][0-9]* landmarks, [1-9][0-9]* experiences" ||
  fail "the map's statistics: $out"
# The installed ratslam-map reads what the installed server wrote.
kill -TERM "$pid"
wait "$pid" || fail "the server exited $? on SIGTERM"
trap - EXIT
"$prefix/bin/ratslam-map" --db "$dir/maps.db" list | grep -q drive || fail "ratslam-map does not list the map"
echo "installed package works"
