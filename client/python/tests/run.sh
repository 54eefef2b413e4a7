#!/bin/sh
# The Python client as its users get it: installed with pip into a venv made with
# --system-site-packages (Debian's python3-grpcio and python3-protobuf, no other
# registry), from a copy of the package, so that the build writes nothing into the
# checkout; then its pytest suite against the servers and tools in BUILD_DIR.
#   client/python/tests/run.sh BUILD_DIR
set -eu
build=$(cd "$1" && pwd)
src=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp -r "$src" "$work/package"
rm -rf "$work/package/build" "$work/package"/*.egg-info
/usr/bin/python3 -m venv --system-site-packages "$work/venv"
RATSLAM_PROTO_DIR="$src/../../proto" "$work/venv/bin/pip" install --quiet --no-build-isolation --no-deps --no-index \
  "$work/package"
cd "$work"
RATSLAM_BUILD="$build" "$work/venv/bin/python" -m pytest -q -p no:cacheprovider "$src/tests"
