#!/usr/bin/env bash
# Builds everything and runs the whole test suite (GoogleTest through CTest; the viewer's
# test in headless Chromium, scripts/debian-packages-browser.txt; ROS 1 bags written with
# python3-rosbag, scripts/debian-packages-ros.txt; the PostgreSQL store against a private
# server, scripts/debian-packages-postgres.txt; the metrics scraped by Prometheus,
# scripts/debian-packages-metrics.txt; the Python client, scripts/debian-packages-python.txt;
# lintian for the Debian packages, scripts/debian-packages-packaging.txt),
# then the engine built alone (build-core/,
# its own tests), then the same
# suite under AddressSanitizer and UndefinedBehaviorSanitizer with the fuzz targets, then
# the server tests under ThreadSanitizer (scripts/sanitize.sh; RATSLAM_SANITIZERS=0 skips
# both, which take about 20 minutes on 2 cores), then the Docker image, built and run with
# podman (scripts/docker-test.sh, about 20 minutes from nothing, a few with the image
# cached), then the Debian packages installed into a clean Debian 12 and run under systemd
# there (scripts/deb-test.sh, about a minute). The podman stage runs where podman is installed; RATSLAM_DOCKER=0 skips it,
# RATSLAM_DOCKER=1 fails without podman. Tests read the shared datasets from
# ../shared/data beside the checkout.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# The browser, ROS 1 and PostgreSQL first: the build's configure step registers the viewer's test and
# builds bag reading where they are.
"$root/scripts/install-deps.sh" debian-packages-browser.txt debian-packages-ros.txt debian-packages-postgres.txt \
  debian-packages-metrics.txt debian-packages-python.txt debian-packages-packaging.txt
"$root/scripts/build.sh"
(cd "$root/build" && ctest --output-on-failure --parallel "$(nproc)" "$@")
# The engine alone, as a robot links it: Protobuf, Abseil, Highway and Eigen, no gRPC,
# SQLite or OpenCV (about 2 minutes on 2 cores).
cmake -S "$root" -B "$root/build-core" -G Ninja -DCMAKE_BUILD_TYPE=Release -DRATSLAM_WERROR=ON \
  -DRATSLAM_BUILD_SERVER=OFF -DRATSLAM_BUILD_CLIENT=OFF -DRATSLAM_BUILD_TOOLS=OFF > /dev/null
cmake --build "$root/build-core" --parallel "$(nproc)"
(cd "$root/build-core" && ctest --output-on-failure --parallel "$(nproc)" "$@")
if [ "${RATSLAM_SANITIZERS:-1}" != 0 ]; then
  "$root/scripts/sanitize.sh" "$@"
  "$root/scripts/sanitize.sh" thread "$@"
fi
case "${RATSLAM_DOCKER:-auto}" in
  0) ;;
  1) "$root/scripts/docker-test.sh" && "$root/scripts/deb-test.sh" ;;
  *)
    if command -v podman > /dev/null; then
      "$root/scripts/docker-test.sh"
      "$root/scripts/deb-test.sh"
    else
      echo "test: podman is not installed: the Docker image and the Debian packages are not tested (scripts/debian-packages-docker.txt)"
    fi
    ;;
esac
