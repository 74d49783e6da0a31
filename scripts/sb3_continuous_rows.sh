#!/usr/bin/env bash
# The published SB3 continuous rows: SB3 TD3 and SAC (examples/sb3_continuous.py, the
# hyperparameters of configs/td3.toml and configs/sac.toml) for seeds 0–4 each, trained for 300k
# env steps on planar-box with --train-freq 4 and evaluated on panels/default.toml through
# pushbench.evaluate(action_set="planar-box") with their critics' values, then the learners report
# rebuilt with them as rows beside pushbench's own DQN/DDPG/TD3/SAC (sweeps/learners.toml).
#
#   scripts/sb3_continuous_rows.sh           # the published run (the learners sweep must be done)
#   scripts/sb3_continuous_rows.sh --steps 3000 --out /tmp/sb3c --learners '' --report /tmp/sb3c-report  # a wiring check
#
# --train-freq 4: one critic update per 4 env steps, as sweeps/learners.toml and
# sweeps/continuous.toml pin for pushbench's actor-critics (the configs say 1), so these rows
# compare at the same update budget (about 75k updates per 300k-step run).
#
# Runs go two at a time (one torch thread each: 2 cores), TD3's seeds first, each into
# OUT/sb3-ALGO/seed-N (its log in OUT/sb3-ALGO/seed-N.log). A run whose eval/status.json says
# complete is skipped, so running the same command again resumes; an unfinished run starts over
# (SB3 keeps no resumable state). A failed run does not stop the others; the report is built from
# what finished, and the script then exits non-zero naming the failed runs.
#
# Options (defaults in brackets):
#   --steps N          env steps per run [300000]
#   --seeds "0 1 ..."  seeds [0 1 2 3 4]
#   --algos "td3 sac"  learners [td3 sac]
#   --train-freq N     env steps between training rounds [4]
#   --jobs N           runs at once [2]
#   --panel NAME       evaluation panel [default]
#   --out DIR          parent of the sb3-td3/ and sb3-sac/ run directories [sweeps/out]
#   --learners DIR     pushbench's learners sweep output, reported beside; '' for none [sweeps/out/learners]
#   --report DIR       report output [results/learners]
#   --baseline NAME    report baseline, '' for none [learner-dqn-planar-9; none without --learners]
#   --python PATH      interpreter with pushbench and stable-baselines3 [.venv/bin/python]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

steps=300000
seeds="0 1 2 3 4"
algos="td3 sac"
train_freq=4
jobs=2
panel=default
out=sweeps/out
learners=sweeps/out/learners
report=results/learners
baseline=learner-dqn-planar-9
baseline_given=0
python=.venv/bin/python
while [ $# -gt 0 ]; do
  case "$1" in
    --steps) steps=$2 ;;
    --seeds) seeds=$2 ;;
    --algos) algos=$2 ;;
    --train-freq) train_freq=$2 ;;
    --jobs) jobs=$2 ;;
    --panel) panel=$2 ;;
    --out) out=$2 ;;
    --learners) learners=$2 ;;
    --report) report=$2 ;;
    --baseline) baseline=$2; baseline_given=1 ;;
    --python) python=$2 ;;
    -h | --help) sed -n '2,/^set -e/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "sb3_continuous_rows: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
  [ $# -ge 2 ] || { echo "sb3_continuous_rows: $1 needs a value" >&2; exit 2; }
  shift 2
done
[ -n "$learners" ] || [ "$baseline_given" = 1 ] || baseline=

[ -x "$python" ] || { echo "sb3_continuous_rows: $python not found (./dev venv builds it)" >&2; exit 1; }
[ -x target/release/pushbench ] || { echo "sb3_continuous_rows: build the binary first: cargo build --release -p cli" >&2; exit 1; }
if [ -n "$learners" ] && [ ! -d "$learners" ]; then
  echo "sb3_continuous_rows: no learners sweep in $learners (--learners DIR, or '' for none)" >&2
  exit 1
fi
for algo in $algos; do
  case "$algo" in td3 | sac) mkdir -p "$out/sb3-$algo" ;; *) echo "sb3_continuous_rows: unknown learner $algo (td3, sac)" >&2; exit 2 ;; esac
done

# True when DIR/eval/status.json says complete.
evaluated() {
  "$python" -c 'import json, sys; sys.exit(json.load(open(sys.argv[1]))["state"] != "complete")' \
    "$1/eval/status.json" 2>/dev/null
}

# One run (ALGO SEED): trains and evaluates into OUT/sb3-ALGO/seed-N; prints its wall time.
run_one() {
  local algo=$1 seed=$2 dir="$out/sb3-$1/seed-$2" log="$out/sb3-$1/seed-$2.log" started
  started=$(date +%s)
  rm -rf "$dir"   # an unfinished run starts over
  if "$python" examples/sb3_continuous.py --algo "$algo" --seed "$seed" --steps "$steps" \
      --train-freq "$train_freq" --panel "$panel" --out "$dir" >"$log" 2>&1; then
    echo "sb3_continuous_rows: $algo seed $seed done in $(( $(date +%s) - started )) s ($(grep -h '^trained' "$log" || true))"
  else
    echo "sb3_continuous_rows: $algo seed $seed FAILED after $(( $(date +%s) - started )) s; see $log" >&2
    return 1
  fi
}

started=$(date +%s)
pending=()
for algo in $algos; do
  for seed in $seeds; do
    if evaluated "$out/sb3-$algo/seed-$seed"; then
      echo "sb3_continuous_rows: $algo seed $seed already complete ($out/sb3-$algo/seed-$seed), skipped"
    else
      pending+=("$algo:$seed")
    fi
  done
done

failed=()
declare -A job_of=()   # pid -> algo:seed of each running job
# Waits for one job to end; records it if it failed.
reap() {
  local pid status=0
  wait -n -p pid "${!job_of[@]}" || status=$?
  [ "$status" -eq 0 ] || failed+=("${job_of[$pid]}")
  unset "job_of[$pid]"
}
for job in "${pending[@]}"; do
  while [ "${#job_of[@]}" -ge "$jobs" ]; do reap; done
  algo=${job%%:*} seed=${job##*:}
  echo "sb3_continuous_rows: $algo seed $seed: training $steps steps → $out/sb3-$algo/seed-$seed"
  run_one "$algo" "$seed" &
  job_of[$!]=$job
done
while [ "${#job_of[@]}" -gt 0 ]; do reap; done
echo "sb3_continuous_rows: ${#pending[@]} run(s) in $(( $(date +%s) - started )) s wall"

report_args=(report)
[ -n "$learners" ] && report_args+=("$learners")
for algo in $algos; do report_args+=("$out/sb3-$algo"); done
report_args+=(--out "$report")
[ -n "$baseline" ] && report_args+=(--baseline "$baseline")
target/release/pushbench "${report_args[@]}"

if [ "${#failed[@]}" -gt 0 ]; then
  echo "sb3_continuous_rows: run(s) ${failed[*]} failed (algo:seed); re-run the same command to retry them" >&2
  exit 1
fi
