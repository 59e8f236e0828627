#!/usr/bin/env bash
# Interleaved A/B timing of whole runs, for a machine whose speed drifts from hour to
# hour: each rep runs every binary on every config once, in turn, and the wall time of
# each run (from its `done:` line) is printed with the min and median per pair.
#
#   benches/interleave-runs.sh [-r REPS] [-b BIN]... [-o DIR] CONFIG...
#
# e.g. two builds on the 1e4 impact, three runs each:
#      cp target/release/ejecta /tmp/ej-old; (change, build);
#      benches/interleave-runs.sh -b /tmp/ej-old -b target/release/ejecta configs/full/oblique45-v3.56-n1e4.toml
# Each run writes DIR/<binary>-<config>-<rep> (default DIR runs/interleave), replaced.
set -euo pipefail
reps=3 bins=() dir=runs/interleave
while getopts "r:b:o:" o; do
  case $o in
    r) reps=$OPTARG ;; b) bins+=("$OPTARG") ;; o) dir=$OPTARG ;;
    *) echo "usage: $0 [-r REPS] [-b BIN] [-o DIR] CONFIG..." >&2; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
[ $# -ge 1 ] || { echo "usage: $0 [-r REPS] [-b BIN] [-o DIR] CONFIG..." >&2; exit 2; }
[ ${#bins[@]} -gt 0 ] || bins=(target/release/ejecta)
for b in "${bins[@]}"; do
  [ -x "$b" ] || { echo "error: $b is not an executable" >&2; exit 2; }
done
out=$(mktemp)
trap 'rm -f "$out"' EXIT
mkdir -p "$dir"
for r in $(seq "$reps"); do
  for b in "${bins[@]}"; do
    for c in "$@"; do
      name=$(basename "$b")-$(echo "${c%.toml}" | tr / _)
      line=$("$b" run "$c" --out "$dir/$name-$r" --force 2>&1 | grep '^done:') ||
        { echo "error: $b run $c printed no done: line" >&2; exit 1; }
      wall=$(echo "$line" | sed -E 's/.* steps in ([0-9.]+) s .*/\1/')
      echo "$b $c $wall" | tee -a "$out"
    done
  done
done
for b in "${bins[@]}"; do
  for c in "$@"; do
    awk -v b="$b" -v c="$c" '$1 == b && $2 == c { print $3 }' "$out" | sort -g |
      awk -v b="$b" -v c="$c" '{ v[NR] = $1 } END {
        m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
        printf "%s %s wall_s min %.1f median %.1f (%d runs)\n", b, c, v[1], m, NR }'
  done
done
