#!/usr/bin/env bash
# Rewrite the record fixtures of tests/it/golden.rs from the release binary: the runs named in
# tests/fixtures/records/commands.txt, their runs.jsonl and trials.jsonl without wall_seconds
# and version, lines sorted. Run it only for a change that is meant to alter results.
#   scripts/golden-records.sh [BINARY] [NAME...]   (default: the release build, every run)
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -ge 1 ]; then
    bin=$(realpath "$1")
    shift
else
    cargo build --release --bin standup
    bin=target/release/standup
fi
only=" $* "
fix=tests/fixtures/records
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
grep -v '^#' "$fix/commands.txt" | while read -r name args; do
    [ -n "$name" ] || continue
    [ "$only" = "  " ] || [[ "$only" == *" $name "* ]] || continue
    # shellcheck disable=SC2086
    "$bin" train $args --threads 1 --quiet --out "$work/$name"
    mkdir -p "$fix/$name"
    for f in runs.jsonl trials.jsonl; do
        sed -E 's/"wall_seconds":[^,]*,//; s/"version":"[^"]*",?//' "$work/$name/$f" | LC_ALL=C sort >"$fix/$name/$f"
    done
done
