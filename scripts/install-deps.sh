#!/usr/bin/env bash
# Installs the Debian packages of the given lists (default scripts/packages.txt) that are
# missing (needs root).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
lists=("$@")
((${#lists[@]})) || lists=("$here/packages.txt")
pkgs=()
for l in "${lists[@]}"; do
  mapfile -t -O "${#pkgs[@]}" pkgs < <(grep -v '^\s*#' "$l" | grep -v '^\s*$')
done
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "cohort: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
