#!/usr/bin/env bash
# Where a pipelined training round's time goes (issue 14's end-of-stop profile): applies
# scripts/profile-crew.patch (timers in agent::parallel's Crew and around the loop's wait for its
# collector; not part of the product), builds, runs `bench train` on the default config
# without SB3, prints µs per 4-step round, and takes the patch back out and rebuilds (also on
# failure).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
git apply scripts/profile-crew.patch
# Out again, and the binary rebuilt without the timers (it would otherwise stay instrumented,
# and its runs would record a `+dirty` commit).
trap 'git apply -R scripts/profile-crew.patch && cargo build --release -p cli --quiet' EXIT
cargo build --release -p cli --quiet
steps=20000
out=$(target/release/pushbench bench train --no-python --steps "$steps" 2>&1)
echo "$out" | grep -E "two-core"
# The last PROF line covers the timed window; rounds = steps ÷ train_freq (4).
echo "$out" | grep "^PROF" | tail -1 | awk -v rounds=$((steps / 4)) '{
  for (i = 2; i < NF; i += 2) v[$i] = $(i + 1);
  printf "per 4-step round: learner parts %.0f µs, learner waits for a part %.0f µs, for its collector %.0f µs; collector parts %.0f µs (%.1f parts), idle between parts %.0f µs; phases %.1f\n",
    v["lead_own_ns"] / rounds / 1000, v["lead_wait_ns"] / rounds / 1000, v["wait_returned_ns"] / rounds / 1000,
    v["helper_work_ns"] / rounds / 1000, v["helper_parts"] / rounds, v["helper_idle_ns"] / rounds / 1000, v["phases"] / rounds }'
echo "$out" | grep "^window" | tail -1 | awk -v rounds=$((steps / 4)) '{ printf "round: %.0f µs\n", $3 / rounds / 1000 }'
