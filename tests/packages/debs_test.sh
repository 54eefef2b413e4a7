#!/bin/sh
# The Debian packages CPack makes (cmake/RatslamPackage.cmake), read as dpkg and a
# reviewer would: the four packages, each file where Debian puts it, the server's config a
# conffile and its maintainer scripts valid sh, the programs' dependencies the runtime
# lists' packages (the Docker image's), and the development package complete: an
# outside program builds against the packages unpacked and streams to their server
# (tests/install/consumer_test.sh --debs). scripts/deb-test.sh installs them into a clean
# Debian 12 and runs the service under systemd.
# Usage: debs_test.sh BUILD_DIR RUNTIME_LIST ROS_RUNTIME_LIST CONSUMER_SOURCE WORKDIR GENERATOR CXX
set -eu
build=$1 runtime=$2 runtime_ros=$3 consumer=$4 dir=$5 generator=$6 cxx=$7
here=$(cd "$(dirname "$0")" && pwd)
rm -rf "$dir" && mkdir -p "$dir"
fail() { echo "FAILED: $*"; exit 1; }

(cd "$build" && cpack -G DEB -B "$dir/cpack") > "$dir/cpack.log" 2>&1 || fail "cpack: $(tail -20 "$dir/cpack.log")"
debs="$dir/cpack"
version=$(sed -n 's/^set(CPACK_PACKAGE_VERSION "\(.*\)")$/\1/p' "$build/CPackConfig.cmake")
[ -n "$version" ] || fail "no CPACK_PACKAGE_VERSION in CPackConfig.cmake"
# The changelog's first entry is this version's first Debian revision.
changelog="$here/../../packaging/debian/changelog"
[ "$(dpkg-parsechangelog -l "$changelog" -S Version)" = "$version-1" ] ||
  fail "packaging/debian/changelog starts at $(dpkg-parsechangelog -l "$changelog" -S Version), the packages are $version-1"
arch=$(dpkg --print-architecture)
expected="libratslam-dev ratslam-server ratslam-tools"
[ -x "$build/ros_bridge/ratslam-ros-bridge" ] && expected="$expected ratslam-ros-bridge"
for package in $expected; do
  deb="$debs/${package}_${version}-1_${arch}.deb"
  [ -f "$deb" ] || fail "no $package package: $(ls "$debs")"
  [ "$(dpkg-deb -f "$deb" Package)" = "$package" ] || fail "$deb is not $package"
  # Debian's places only: /usr (not /usr/local), the server's /etc/ratslam and its unit.
  stray=$(dpkg-deb -c "$deb" | awk '{ print $6 }' | grep -v -x -e './' -e './etc/' -e './lib/' -e './lib/systemd/' |
    grep -v -e '^\./usr/' -e '^\./etc/ratslam/' -e '^\./lib/systemd/system/' || true)
  stray="$stray$(dpkg-deb -c "$deb" | awk '{ print $6 }' | grep '^\./usr/local/' || true)"
  [ -z "$stray" ] || fail "$package installs outside Debian's places: $stray"
done
[ "$(ls "$debs"/*.deb | wc -l)" = "$(echo "$expected" | wc -w)" ] || fail "more packages than $expected: $(ls "$debs")"

server="$debs/ratslam-server_${version}-1_${arch}.deb"
dpkg-deb -c "$server" > "$dir/server.files"
for file in ./usr/bin/ratslam-server ./lib/systemd/system/ratslam-server.service ./etc/ratslam/server.pbtxt \
            ./usr/share/ratslam/config/server.pbtxt ./usr/share/doc/ratslam-server/operations.md \
            ./usr/share/man/man1/ratslam-server.1.gz; do
  case "$file" in *.1.gz) hint=" (manual pages need help2man: scripts/debian-packages.txt)" ;; *) hint= ;; esac
  grep -q " $file\$" "$dir/server.files" || fail "ratslam-server has no $file$hint"
done
mkdir -p "$dir/control"
dpkg-deb -e "$server" "$dir/control"
[ "$(cat "$dir/control/conffiles")" = /etc/ratslam/server.pbtxt ] || fail "conffiles: $(cat "$dir/control/conffiles")"
for script in postinst prerm postrm; do
  [ -x "$dir/control/$script" ] || fail "ratslam-server has no executable $script"
  sh -n "$dir/control/$script" || fail "$script is not valid sh"
done
# The programs' dependencies: no more than the runtime lists name (the Docker image's,
# and ROS 1's where the tools read bags), and all of them between the server and the
# tools. A virtual package is read as the one that provides it (libspdlog1.10-fmt9 is
# libspdlog1.10's); passwd is the server's, for useradd.
dpkg-query -W -f '${Package} ${Provides}\n' 2> /dev/null | sed 's/([^)]*)//g; s/,//g' > "$dir/provides"
depends_of() {
  for package in $(dpkg-deb -f "$1" Depends | tr ',' '\n' | sed 's/(.*)//; s/|.*//; s/ //g'); do
    awk -v p="$package" '$1 == p { print $1; found = 1; exit }
      { for (i = 2; i <= NF; i++) if ($i == p) { print $1; found = 1; exit } }
      END { if (!found) print p }' "$dir/provides"
  done | grep -vx passwd | sort -u
}
listed=$(grep -v '^\s*#' "$runtime" | grep -v '^\s*$' | sort -u)
optional=$(grep -v '^\s*#' "$runtime_ros" | grep -v '^\s*$' | sort -u)
tools="$debs/ratslam-tools_${version}-1_${arch}.deb"
for deb in "$server" "$tools"; do
  for package in $(depends_of "$deb"); do
    printf '%s\n%s\n' "$listed" "$optional" | grep -qx "$package" ||
      fail "$(dpkg-deb -f "$deb" Package) depends on $package, which $(basename "$runtime") does not list"
  done
done
both=$( (depends_of "$server"; depends_of "$tools") | sort -u)
for package in $listed; do
  echo "$both" | grep -qx "$package" || fail "$(basename "$runtime") lists $package, which neither package depends on"
done
# Versions as dpkg-shlibdeps found them, not bare names.
dpkg-deb -f "$server" Depends | grep -Eq 'libgrpc\+\+[0-9.]+ \(>= ' || fail "no versioned dependencies: $(dpkg-deb -f "$server" Depends)"
echo "ratslam-server: Depends: $(dpkg-deb -f "$server" Depends)"

# What Debian's own checker says (scripts/debian-packages-packaging.txt): no error, no
# warning but the archive's bug numbers in a first changelog entry, which only an upload
# to Debian has.
if command -v lintian > /dev/null; then
  lintian --fail-on error,warning --suppress-tags initial-upload-closes-no-bugs "$debs"/*.deb \
    > "$dir/lintian.log" 2>&1 || fail "lintian: $(cat "$dir/lintian.log")"
  echo "lintian: no errors or warnings"
else
  echo "lintian is not installed: the packages are not linted (scripts/debian-packages-packaging.txt)"
fi

sh "$here/../install/consumer_test.sh" --debs "$debs" "$build" "$consumer" "$dir/consumer" "$generator" "$cxx" ||
  fail "the unpacked packages"
echo "the Debian packages hold what they should"
