#!/usr/bin/env bash
# Checks that two builds of ejecta write the same bytes for one config: every
# snapshot, the history, the stored config and the log without its wall_s column
# (files one build writes and the other does not, such as a new record, are left out).
# A refactoring that claims "behaviour unchanged" is held to this.
#
#   benches/same-bytes.sh BIN_A BIN_B [CONFIG]     (CONFIG: configs/smoke.toml)
#
# Exit status 0 when every file matches, 1 when one differs (it is named).
set -euo pipefail
if [[ $# -lt 2 || $# -gt 3 ]]; then
    echo "usage: $0 BIN_A BIN_B [CONFIG]" >&2
    exit 2
fi
config=${3:-configs/smoke.toml}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

digest() { # RUN -> one "sha256  relative-path" line per file
    local run=$1
    (cd "$run" && { find snapshots -type f; ls config.toml history.ejh 2>/dev/null; } | LC_ALL=C sort | xargs sha256sum)
    # wall_s is the last column of log.csv: the one thing allowed to differ.
    printf '%s  ./log.csv-without-wall_s\n' "$(sed 's/,[^,]*$//' "$run/log.csv" | sha256sum | cut -d' ' -f1)"
}

for side in a b; do
    bin=$([[ $side == a ]] && echo "$1" || echo "$2")
    "$bin" run "$config" --out "$work/$side" > "$work/$side.out" 2>&1 ||
        { echo "$bin run $config failed:" >&2; cat "$work/$side.out" >&2; exit 2; }
    digest "$work/$side" > "$work/$side.sha"
done
if diff "$work/a.sha" "$work/b.sha" > "$work/diff"; then
    echo "same bytes: $(wc -l < "$work/a.sha") files of $config"
else
    echo "files that differ between $1 and $2 on $config:"
    grep '^[<>]' "$work/diff" | awk '{print $3}' | sort -u
    exit 1
fi
