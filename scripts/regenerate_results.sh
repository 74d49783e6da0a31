#!/usr/bin/env bash
# Rebuilds every published report in results/ from the evidence shipped beside it (no training,
# no evaluation): table.{md,csv,json} and the figures, with the report code of this checkout.
#
#   scripts/regenerate_results.sh            # build the release binary, rewrite results/*/
#   PUSHBENCH_BIN=path scripts/regenerate_results.sh
#
# Each results/X/ with a table.json is a `pushbench report --publish` output whose runs/ are run
# directories in their own right. The report is rebuilt from a copy of results/X/runs (publish
# copies the evidence into OUT/runs, and a file must not be copied onto itself) with the
# baseline its table.json names, into results/X/, which then cites runs/… exactly as before.
# Idempotent: a second run changes no byte. The evidence itself (results/X/runs) must come
# back unchanged; the script checks that and fails otherwise.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

bin=${PUSHBENCH_BIN:-}
if [ -z "$bin" ]; then
  scripts/setup-mujoco.sh
  cargo build --release --quiet -p cli
  bin=target/release/pushbench
fi

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

found=0
for table in results/*/table.json; do
  dir=$(dirname "$table")
  name=$(basename "$dir")
  [ -d "$dir/runs" ] || { echo "regenerate: $dir has table.json but no runs/" >&2; exit 1; }
  baseline=$(python3 -c 'import json, sys; b = json.load(open(sys.argv[1]))["baseline"]; print(b or "")' "$table")
  cp -a "$dir/runs" "$tmp/$name"
  args=("$tmp/$name" --out "$dir" --publish)
  [ -n "$baseline" ] && args+=(--baseline "$baseline")
  echo "regenerate: $dir (baseline ${baseline:-none})" >&2
  "$bin" report "${args[@]}" >/dev/null
  if ! diff -r "$tmp/$name" "$dir/runs" >/dev/null; then
    echo "regenerate: $dir/runs changed while republishing; its evidence must come back byte for byte:" >&2
    diff -rq "$tmp/$name" "$dir/runs" >&2 || true
    exit 1
  fi
  found=$((found + 1))
done
[ "$found" -gt 0 ] || { echo "regenerate: no results/*/table.json found" >&2; exit 1; }
echo "regenerate: $found reports rebuilt" >&2
