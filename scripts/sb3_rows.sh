#!/usr/bin/env bash
# The published SB3 rows: SB3 DQN (examples/sb3_dqn.py, configs/dqn.toml's hyperparameters) for
# seeds 0–4, each trained for 300k env steps and evaluated on panels/default.toml through
# pushbench.evaluate with its Q-values, then the stabilizer report rebuilt with them as a row.
#
#   scripts/sb3_rows.sh                      # the published run (the stabilizer sweep must be done)
#   scripts/sb3_rows.sh --steps 3000 --out /tmp/sb3 --report /tmp/sb3-report   # a wiring check
#
# Seeds run two at a time (one torch thread each: 2 cores), each into OUT/seed-N (its log in
# OUT/seed-N.log). A seed whose OUT/seed-N/eval/status.json says complete is skipped, so running
# the same command again resumes; an unfinished seed starts over (SB3 keeps no resumable state).
# A failed seed does not stop the others; the report is built from what finished, and the script
# then exits non-zero naming the failed seeds.
#
# Options (defaults in brackets):
#   --steps N          env steps per seed [300000]
#   --seeds "0 1 ..."  seeds [0 1 2 3 4]
#   --jobs N           seeds at once [2]
#   --panel NAME       evaluation panel [default]
#   --out DIR          SB3 run directories [sweeps/out/sb3-dqn]
#   --stabilizers DIR  the stabilizer sweep's output, reported beside [sweeps/out/stabilizers]
#   --report DIR       report output [results/stabilizers]
#   --baseline NAME    report baseline, '' for none [replay-on_target-hard_double-off]
#   --python PATH      interpreter with pushbench and stable-baselines3 [.venv/bin/python]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

steps=300000
seeds="0 1 2 3 4"
jobs=2
panel=default
out=sweeps/out/sb3-dqn
stabilizers=sweeps/out/stabilizers
report=results/stabilizers
baseline=replay-on_target-hard_double-off
python=.venv/bin/python
while [ $# -gt 0 ]; do
  case "$1" in
    --steps) steps=$2 ;;
    --seeds) seeds=$2 ;;
    --jobs) jobs=$2 ;;
    --panel) panel=$2 ;;
    --out) out=$2 ;;
    --stabilizers) stabilizers=$2 ;;
    --report) report=$2 ;;
    --baseline) baseline=$2 ;;
    --python) python=$2 ;;
    -h | --help) sed -n '2,/^set -e/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "sb3_rows: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
  [ $# -ge 2 ] || { echo "sb3_rows: $1 needs a value" >&2; exit 2; }
  shift 2
done

[ -x "$python" ] || { echo "sb3_rows: $python not found (./dev venv builds it)" >&2; exit 1; }
[ -x target/release/pushbench ] || { echo "sb3_rows: build the binary first: cargo build --release -p cli" >&2; exit 1; }
[ -d "$stabilizers" ] || { echo "sb3_rows: no stabilizer sweep in $stabilizers (--stabilizers DIR)" >&2; exit 1; }
mkdir -p "$out"

# True when DIR/eval/status.json says complete.
evaluated() {
  "$python" -c 'import json, sys; sys.exit(json.load(open(sys.argv[1]))["state"] != "complete")' \
    "$1/eval/status.json" 2>/dev/null
}

# One seed: trains and evaluates into OUT/seed-N; prints its wall time.
run_seed() {
  local seed=$1 dir="$out/seed-$1" log="$out/seed-$1.log" started
  started=$(date +%s)
  rm -rf "$dir"   # an unfinished seed starts over
  if "$python" examples/sb3_dqn.py --seed "$seed" --steps "$steps" --panel "$panel" --out "$dir" >"$log" 2>&1; then
    echo "sb3_rows: seed $seed done in $(( $(date +%s) - started )) s ($(grep -h '^trained' "$log" || true))"
  else
    echo "sb3_rows: seed $seed FAILED after $(( $(date +%s) - started )) s; see $log" >&2
    return 1
  fi
}

started=$(date +%s)
pending=()
for seed in $seeds; do
  if evaluated "$out/seed-$seed"; then
    echo "sb3_rows: seed $seed already complete ($out/seed-$seed), skipped"
  else
    pending+=("$seed")
  fi
done

failed=()
declare -A seed_of=()   # pid -> seed of each running job
# Waits for one job to end; records its seed if it failed.
reap() {
  local pid status=0
  wait -n -p pid "${!seed_of[@]}" || status=$?
  [ "$status" -eq 0 ] || failed+=("${seed_of[$pid]}")
  unset "seed_of[$pid]"
}
for seed in "${pending[@]}"; do
  while [ "${#seed_of[@]}" -ge "$jobs" ]; do reap; done
  echo "sb3_rows: seed $seed: training $steps steps → $out/seed-$seed"
  run_seed "$seed" &
  seed_of[$!]=$seed
done
while [ "${#seed_of[@]}" -gt 0 ]; do reap; done
echo "sb3_rows: ${#pending[@]} seed(s) in $(( $(date +%s) - started )) s wall"

report_args=(report "$stabilizers" "$out" --out "$report")
[ -n "$baseline" ] && report_args+=(--baseline "$baseline")
target/release/pushbench "${report_args[@]}"

if [ "${#failed[@]}" -gt 0 ]; then
  echo "sb3_rows: seed(s) ${failed[*]} failed; re-run the same command to retry them" >&2
  exit 1
fi
