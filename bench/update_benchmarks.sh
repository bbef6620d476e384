#!/usr/bin/env bash
# Builds bench/model_bench (Release, COHORT_BUILD_BENCHMARKS=ON), runs it and (re)writes the
# section "## Model core (issue 2)" of BENCHMARKS.md; the other sections are kept as they are.
#
#   bench/update_benchmarks.sh [build-dir]     (default: build-bench next to CMakeLists.txt)
#
# Environment: REPETITIONS (default 5) repetitions of each benchmark; the table gives the
# median CPU time per call and the best repetition. MIN_TIME (default 0.5) seconds per
# repetition. Needs cmake, ninja, python3 and Google Benchmark (libbenchmark-dev).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$root/build-bench}"
repetitions="${REPETITIONS:-5}"
min_time="${MIN_TIME:-0.5}"

# build
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DCOHORT_BUILD_BENCHMARKS=ON >/dev/null
cmake --build "$build" --target model_bench

# run: one thread, JSON with every repetition and the aggregates
json="$(mktemp)"
trap 'rm -f "$json"' EXIT
load_before="$(cut -d' ' -f1-3 /proc/loadavg)"
"$build/model_bench" --benchmark_format=json --benchmark_repetitions="$repetitions" \
  --benchmark_min_time="$min_time" >"$json"

# the machine
cpu="$(grep -m1 '^model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')"
compiler="$(grep -m1 '^CMAKE_CXX_COMPILER:' "$build/CMakeCache.txt" | cut -d= -f2-)"
compiler_version="$("$compiler" --version | head -n1)"

BENCH_JSON="$json" BENCH_MD="$root/BENCHMARKS.md" BENCH_CPU="$cpu" BENCH_NPROC="$(nproc)" \
BENCH_DATE="$(date -u '+%Y-%m-%d %H:%M UTC')" BENCH_COMPILER="$compiler_version" \
BENCH_LOAD="$load_before" BENCH_REPS="$repetitions" python3 - <<'PY'
import json, os, re, statistics

env = os.environ
data = json.load(open(env["BENCH_JSON"]))

# what each benchmark is, and its target per call on one core (µs; None: no target)
rows = [
    ("forward_kinematics_markers", "forward kinematics + all markers", 3.0),
    ("marker_jacobians", "marker Jacobians (all markers)", None),
    ("rnea", "RNEA", 3.0),
    ("crba", "CRBA", 5.0),
    ("aba", "ABA", 6.0),
]
models = ["gait2354", "gait10dof18musc"]

# CPU time of every repetition, by name "<algorithm>/<model>", in µs
times = {}
for b in data["benchmarks"]:
    if b.get("run_type") != "iteration":
        continue
    scale = {"ns": 1e-3, "us": 1.0, "ms": 1e3, "s": 1e6}[b["time_unit"]]
    times.setdefault(b["run_name"], []).append(b["cpu_time"] * scale)

lines = [
    "## Model core (issue 2)",
    "",
    "Written by `bench/update_benchmarks.sh` (bench/model_bench.cpp) on %s." % env["BENCH_DATE"],
    "Machine: %s, %s cores (nproc), load average before the run %s; %s, Release (no -march)."
    % (env["BENCH_CPU"], env["BENCH_NPROC"], env["BENCH_LOAD"], env["BENCH_COMPILER"]),
    "One thread; CPU time per call, median of %s repetitions (best repetition in brackets), each"
    % env["BENCH_REPS"],
    "call on the next of 16 fixed random states within the coordinate ranges. Models:",
    "gait2354 = gait2354_core_tests/ik/subject01_simbody.osim (23 coordinates, 39 markers),",
    "gait10dof18musc = gait10dof18musc_walk/subject01.osim (10 coordinates, 39 markers).",
    "",
    "| benchmark | model | time per call (µs) | target | met? |",
    "|---|---|---|---|---|",
]
for key, label, target in rows:
    for model in models:
        t = times.get("%s/%s" % (key, model))
        if not t:
            lines.append("| %s | %s | not run | %s | – |" % (label, model, "≤ %g µs" % target if target else "none"))
            continue
        med = statistics.median(t)
        cell = "%.2f (%.2f)" % (med, min(t))
        if target is None:
            lines.append("| %s | %s | %s | none (reported) | – |" % (label, model, cell))
        else:
            lines.append("| %s | %s | %s | ≤ %g µs | %s |" % (label, model, cell, target, "yes" if med <= target else "**no**"))
section = "\n".join(lines) + "\n"

# replace the section (up to the next "## " heading) or append it; keep everything else
path = env["BENCH_MD"]
if os.path.exists(path):
    text = open(path, encoding="utf-8").read()
else:
    text = "# Benchmarks\n\nMeasured figures of cohort's benchmarks (bench/), one section per issue.\n"
heading = re.compile(r"^## Model core \(issue 2\)[ \t]*$", re.M)
m = heading.search(text)
if m:
    nxt = re.compile(r"^## ", re.M).search(text, m.end())
    end = nxt.start() if nxt else len(text)
    rest = text[end:]
    text = text[: m.start()] + section + ("\n" + rest if rest else "")
else:
    text = text.rstrip("\n") + "\n\n" + section
open(path, "w", encoding="utf-8").write(text)
print(section)
PY
