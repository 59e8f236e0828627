#!/usr/bin/env bash
# Interleaved A/B timing of ejecta binaries on one state of a run, for a machine whose
# speed drifts from hour to hour: each rep runs every binary once, in turn, and the
# figure's min and median per binary are printed (compare them only within one call).
#
#   benches/interleave.sh [-r REPS] [-s STEPS] [-t THREADS] [-f FIELD] CONFIG SNAPSHOT BIN...
#
# e.g. cp target/release/ejecta /tmp/ej-old; (change, build);
#      benches/interleave.sh configs/full/oblique45-v3.56-n1e4.toml \
#        runs/o45/snapshots/snap_00020.ejs /tmp/ej-old target/release/ejecta
# FIELD is a line of `ejecta bench` (default rates_s_per_step, the pair pass per step).
set -euo pipefail
reps=4 steps=4 threads=2 field=rates_s_per_step
while getopts "r:s:t:f:" o; do
  case $o in
    r) reps=$OPTARG ;; s) steps=$OPTARG ;; t) threads=$OPTARG ;; f) field=$OPTARG ;;
    *) echo "usage: $0 [-r REPS] [-s STEPS] [-t THREADS] [-f FIELD] CONFIG SNAPSHOT BIN..." >&2; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
if [ $# -lt 3 ]; then
  echo "usage: $0 [-r REPS] [-s STEPS] [-t THREADS] [-f FIELD] CONFIG SNAPSHOT BIN..." >&2
  exit 2
fi
config=$1 snap=$2
shift 2
for b in "$@"; do
  [ -x "$b" ] || { echo "error: $b is not an executable" >&2; exit 2; }
done
out=$(mktemp)
trap 'rm -f "$out"' EXIT
for _ in $(seq "$reps"); do
  for b in "$@"; do
    line=$("$b" bench "$config" --steps "$steps" --warmup 1 --threads "$threads" --from "$snap" | grep "^$field=") ||
      { echo "error: $b bench printed no $field" >&2; exit 1; }
    echo "$b ${line#*=}" >>"$out"
  done
done
for b in "$@"; do
  awk -v b="$b" '$1 == b { print $2 }' "$out" | sort -g |
    awk -v b="$b" -v f="$field" '{ v[NR] = $1 } END {
      m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
      printf "%s %s min %.4f median %.4f (%d runs)\n", b, f, v[1], m, NR }'
done
