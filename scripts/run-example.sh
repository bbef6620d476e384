#!/usr/bin/env bash
# README command 1: installs what is missing, builds, and runs the main job.
# Until the bundled example experiment exists (datasets/, issue 8) the main job is
# `cohort inspect` on the model the project ships with its example.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/install-deps.sh"
"$root/scripts/build.sh"
"$root/build/cohort" inspect "$root/datasets/models/upper_limb.osim"
