#!/usr/bin/env bash
# README command 2: installs what is missing, builds (Release, with tests) and runs the whole
# test suite; exits non-zero on any failure. Reference tests read ../shared/reference.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/install-deps.sh" "$root/scripts/packages.txt" "$root/scripts/packages-test.txt"
"$root/scripts/build.sh" -DCOHORT_BUILD_TESTS=ON
cd "$root/build"
ctest --output-on-failure -j"$(nproc)" --timeout 900
