#!/usr/bin/env bash
# Builds everything and runs the whole test suite (GoogleTest through CTest). Tests read
# the shared datasets from ../shared/data beside the checkout.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/build.sh"
cd "$root/build"
ctest --output-on-failure --parallel "$(nproc)" "$@"
