#!/usr/bin/env bash
# Builds everything with clang under sanitizers and runs the tests there (scripts/test.sh
# runs the first form after the plain suite).
#
#   scripts/sanitize.sh          ASan + UBSan (leaks included) in build-asan/: the whole
#                                suite, then each libFuzzer target (fuzz/) for
#                                RATSLAM_FUZZ_SECONDS (default 20) over its corpus
#   scripts/sanitize.sh thread   TSan in build-tsan/: the server tests, the killed
#                                ratslam-server of the crash harness included, and the
#                                engine's search threads (ScanPoolTest)
#
# Extra arguments go to ctest. Optimised at -O1 with assertions on.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
kind=address
if [ "${1:-}" = thread ]; then kind=thread; shift; fi
if [ "$kind" = thread ]; then
  dir="$root/build-tsan" sanitize=thread fuzz=OFF
else
  dir="$root/build-asan" sanitize=address,undefined fuzz=ON
fi
"$root/scripts/install-deps.sh" debian-packages.txt debian-packages-sanitize.txt
CC=clang CXX=clang++ cmake -S "$root" -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE=-O1 \
  -DRATSLAM_WERROR=ON -DRATSLAM_BUILD_BENCHMARKS=OFF -DRATSLAM_SANITIZE="$sanitize" -DRATSLAM_FUZZ="$fuzz" \
  -DRATSLAM_FUZZ_SECONDS="${RATSLAM_FUZZ_SECONDS:-20}" >/dev/null
cd "$dir"
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
export ASAN_OPTIONS=detect_leaks=1
export LSAN_OPTIONS="suppressions=$root/tests/lsan-suppressions.txt"
# ignore_noninstrumented_modules: Debian's gRPC and Abseil are not built with TSan; what
# their code does is unseen, and tests/tsan-suppressions.txt says why the rest is suppressed.
# The power-cut harness's trials are a property search (300 a mode by default); under a
# sanitizer each costs twelve times as much, and what the sanitizer adds is memory and
# undefined-behaviour checks on the same paths, which 100 trials walk as well.
export RATSLAM_POWER_CUT_TRIALS="${RATSLAM_POWER_CUT_TRIALS:-100}"
export TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1 ignore_noninstrumented_modules=1 suppressions=$root/tests/tsan-suppressions.txt"
if [ "$kind" = thread ]; then
  ninja server_tests ratslam-server core_tests
  echo "== the server tests and the engine's own threads (ScanPool) under ThreadSanitizer"
  ctest --output-on-failure --parallel "$(nproc)" \
    -R "ServerTest|ServerConfigTest|RegistryTest|CrashConsistencyTest|ScanPoolTest|HttpGatewayTest|ClusterTest|AStalledUploadIsCancelled|StreamSetTest|TransferSetTest|ForwardedCallsTest" "$@"
else
  ninja
  echo "== the whole suite under AddressSanitizer and UndefinedBehaviorSanitizer"
  ctest --output-on-failure --parallel "$(nproc)" -E '^Fuzz\.' "$@"
  echo "== fuzz targets, ${RATSLAM_FUZZ_SECONDS:-20} s each"
  status=0
  ctest -R '^Fuzz\.' -V --parallel "$(nproc)" "$@" > fuzz.log 2>&1 || status=$?
  grep -E 'stat::number_of_executed_units|Test +#|tests passed|runtime error|ERROR: |SUMMARY' fuzz.log || true
  if [ "$status" != 0 ]; then
    echo "a fuzz target failed; its input is in $dir/fuzz/crash-* (fix it, then keep it in fuzz/corpus/<target>/)"
    exit "$status"
  fi
fi
