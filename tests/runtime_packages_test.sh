#!/bin/sh
# The Docker image's runtime stage installs scripts/debian-packages-runtime.txt only, not
# the build and test list: it must name exactly the Debian packages that hold the shared
# libraries the programs load (their NEEDED entries, as ldd resolves them on this
# machine; apt brings what those libraries need in turn). A package missing from the list
# is a program that cannot start in the image; one too many is weight it carries for
# nothing. scripts/docker-test.sh runs the image itself.
# Packages of an --optional list may be loaded as well, and need not be: those of a
# feature the image builds without (ROS 1 bags).
# Usage: runtime_packages_test.sh PACKAGE_LIST [--optional LIST] PROGRAM...
set -eu
list=$1
shift
optional=/dev/null
if [ "$1" = --optional ]; then
  optional=$2
  shift 2
fi
fail() { echo "FAILED: $*"; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# PROGRAM LIBRARY PATH, one line per NEEDED entry.
for program in "$@"; do
  ldd "$program" > "$tmp/ldd" || fail "ldd $program"
  for lib in $(readelf -d "$program" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p'); do
    path=$(awk -v lib="$lib" '$1 == lib && $2 == "=>" { print $3 }' "$tmp/ldd")
    [ -n "$path" ] && [ "$path" != "not" ] || fail "$program: ldd does not find $lib"
    echo "$(basename "$program") $lib $path" >> "$tmp/needed"
  done
done
# Which package holds each file, in one dpkg query (one per file takes a minute). Debian
# 12 ships some libraries under /lib and some under /usr/lib (merged /usr): ask for both.
paths=$(awk '{ p = $3; sub("^/usr", "", p); print p; print "/usr" p }' "$tmp/needed" | sort -u)
# shellcheck disable=SC2086 # one argument per path
dpkg-query -S $paths 2> /dev/null | grep -v '^diversion' | sed 's/^\([^:]*\)\(:[^:]*\)\?: /\1 /' > "$tmp/owners" || true
listed=$(grep -v '^\s*#' "$list" | grep -v '^\s*$' | sort -u)
while read -r program lib path; do
  bare=${path#/usr}
  package=$(awk -v a="$bare" -v b="/usr$bare" '$2 == a || $2 == b { print $1; exit }' "$tmp/owners")
  [ -n "$package" ] || fail "$program: no Debian package holds $path ($lib)"
  echo "$package" >> "$tmp/packages"
  grep -v '^\s*#' "$optional" | grep -qx "$package" && continue
  echo "$listed" | grep -qx "$package" || fail "$program loads $lib from $package, which $(basename "$list") does not list"
done < "$tmp/needed"
needed=$(sort -u "$tmp/packages")
for package in $listed; do
  echo "$needed" | grep -qx "$package" || fail "$(basename "$list") lists $package, which no program loads"
done
echo "runtime packages are what the programs load: $(echo "$needed" | wc -l) packages"
