#!/usr/bin/env bash
# Installs the Debian 12 packages the project builds with (scripts/debian-packages.txt),
# or those of the lists named (e.g. debian-packages-sanitize.txt), skipping the work when
# every one is already installed.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
lists=("$@")
[ ${#lists[@]} -eq 0 ] && lists=(debian-packages.txt)
packages=()
for list in "${lists[@]}"; do
  mapfile -t -O "${#packages[@]}" packages < <(grep -v '^\s*#' "$here/$list" | grep -v '^\s*$')
done

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0

echo "install-deps: installing ${missing[*]}"
sudo=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "install-deps: run as root or install sudo" >&2; exit 1; }
  sudo="sudo"
fi
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
