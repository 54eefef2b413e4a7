#!/bin/sh
# Runs one libFuzzer target as a CTest: over a fresh copy of its corpus (every kept input
# replayed first), for a number of seconds. Fails when the target exits non-zero (a crash,
# a leak, a sanitizer's report, a timeout) or never printed its final statistics.
#   run_target.sh TARGET CORPUS WORK_DIR SECONDS
set -u
target=$1 corpus=$2 work=$3 seconds=$4
rm -rf "$work" && mkdir -p "$work" && cp "$corpus"/* "$work"/ || exit 1
log="$work.log"
"$target" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 "$work" >"$log" 2>&1
rc=$?
tail -25 "$log"
if [ "$rc" -ne 0 ]; then
  echo "run_target.sh: $target exited with status $rc"
  exit 1
fi
if ! grep -q stat::number_of_executed_units "$log"; then
  echo "run_target.sh: $target printed no final statistics"
  exit 1
fi
