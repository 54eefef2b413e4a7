#!/bin/sh
# Runs a command as a CTest that checks both its exit status and its output (CTest's
# PASS_REGULAR_EXPRESSION alone ignores the exit status, so a program that printed the
# right line and then failed would pass).
#   expect_output.sh STATUS REGEX COMMAND [ARG...]
# STATUS is 0, or "fail" for any non-zero status; REGEX (extended) must match the output,
# stdout and stderr together, with its lines joined by spaces.
set -u
want=$1 regex=$2
shift 2
out=$("$@" 2>&1)
rc=$?
printf '%s\n' "$out"
case $want in
  0) [ "$rc" -eq 0 ] || { echo "expect_output.sh: exit status $rc, expected 0"; exit 1; } ;;
  fail) [ "$rc" -ne 0 ] || { echo "expect_output.sh: exit status 0, expected a failure"; exit 1; } ;;
  *) echo "expect_output.sh: STATUS must be 0 or fail, not $want"; exit 2 ;;
esac
if ! printf '%s' "$out" | tr '\n' ' ' | grep -Eq -- "$regex"; then
  echo "expect_output.sh: the output does not match: $regex"
  exit 1
fi
