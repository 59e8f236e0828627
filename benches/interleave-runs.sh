#!/usr/bin/env bash
# Interleaved A/B timing of whole runs, for a machine whose speed drifts from hour to
# hour: each rep runs every config once, in turn, with one binary, and the wall time of
# each run (from its `done:` line) is printed with the min and median per config.
#
#   benches/interleave-runs.sh [-r REPS] [-b BIN] [-o DIR] CONFIG...
#
# e.g. two formulations of the 1e4 impact, three runs each:
#      benches/interleave-runs.sh configs/oblique45-v3.56-n1e4.toml /tmp/o45-uniform.toml
# Each run writes DIR/<config name>-<rep> (default DIR runs/interleave), replaced.
set -euo pipefail
reps=3 bin=target/release/ejecta dir=runs/interleave
while getopts "r:b:o:" o; do
  case $o in
    r) reps=$OPTARG ;; b) bin=$OPTARG ;; o) dir=$OPTARG ;;
    *) echo "usage: $0 [-r REPS] [-b BIN] [-o DIR] CONFIG..." >&2; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
[ $# -ge 1 ] || { echo "usage: $0 [-r REPS] [-b BIN] [-o DIR] CONFIG..." >&2; exit 2; }
[ -x "$bin" ] || { echo "error: $bin is not an executable" >&2; exit 2; }
out=$(mktemp)
trap 'rm -f "$out"' EXIT
mkdir -p "$dir"
for r in $(seq "$reps"); do
  for c in "$@"; do
    name=$(basename "$c" .toml)
    line=$("$bin" run "$c" --out "$dir/$name-$r" --force 2>&1 | grep '^done:') ||
      { echo "error: $bin run $c printed no done: line" >&2; exit 1; }
    wall=$(echo "$line" | sed -E 's/.* steps in ([0-9.]+) s .*/\1/')
    echo "$c $wall" | tee -a "$out"
  done
done
for c in "$@"; do
  awk -v c="$c" '$1 == c { print $2 }' "$out" | sort -g |
    awk -v c="$c" '{ v[NR] = $1 } END {
      m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
      printf "%s wall_s min %.1f median %.1f (%d runs)\n", c, v[1], m, NR }'
done
