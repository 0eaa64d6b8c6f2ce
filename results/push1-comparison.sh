#!/usr/bin/env bash
# Issue 26, item 5: push1, WSC against HER, RIG and Skew-Fit, 3 seeds each, at one budget, every method
# with its own settings (compose's defaults: deploy/configs/quick.toml, the VAE trained online, each
# baseline's own VAE). One run is about 80 min at 50,000 env steps on two Zen 1 AVX2 cores (WSC and
# HER seed 0, results/push1-comparison.md), so the grid takes many sessions: it is resumable at two
# levels. A finished run (its summary in results/push1-comparison/) is skipped; an unfinished one is
# started again with the same run name, and deploy/compose resumes its processes from their
# checkpoints. Run it, commit what it wrote, repeat.
#
# Usage: [BUDGET=50000] [RUNS=N] results/push1-comparison.sh [METHOD ...]
#   METHOD: wsc her rig skewfit (default: all four, seed by seed so a partial grid has every method);
#           skewfit-pred and skewfit-dr when named
#   RUNS:   stop after this many finished runs (default: the whole grid)
# Writes runs/push1-cmp-METHOD-sSEED/ and results/push1-comparison/METHOD-sSEED.json (the run's
# eval.json with the CPU and the commit), then, once any runs are finished, curves.png, curves.json
# and curves-latent-vs-true.png over them (`wsc curves`: seeds as a band).
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"
budget=${BUDGET:-50000}
limit=${RUNS:-0}
methods=("$@")
[ ${#methods[@]} -gt 0 ] || methods=(wsc her rig skewfit)
out="$repo/results/push1-comparison"
mkdir -p "$out"
say() { printf 'push1-comparison: %s\n' "$*" >&2; }
cpu=$(lscpu | awk -F: '/Model name/ { gsub(/^ +/, "", $2); print $2; exit }')
family=$(lscpu | awk -F: '/CPU family/ { gsub(/ /, "", $2); print $2; exit }')
model=$(lscpu | awk -F: '/^Model:/ { gsub(/ /, "", $2); print $2; exit }')

finished=0
for seed in 0 1 2; do
  for method in "${methods[@]}"; do
    name="push1-cmp-$method-s$seed"
    summary="$out/$method-s$seed.json"
    if [ -s "$summary" ]; then
      say "$name: done ($summary)"
      continue
    fi
    # quick.toml with this seed for the replay, the learner and the actors.
    config="$repo/runs/$name.toml"
    mkdir -p "$repo/runs"
    sed -e "s/^\[replay\]$/[replay]\nseed = $seed/" -e "s/^\[learner\]$/[learner]\nseed = $seed/" \
      -e "s/^\[actor\]$/[actor]\nseed = $seed/" deploy/configs/quick.toml >"$config"
    grep -c "^seed = $seed$" "$config" | grep -qx 3 || { say "could not set the seeds in $config"; exit 1; }
    say "$name: starting (or resuming) at budget $budget"
    started=$(date -u +%FT%TZ)
    # The code the run starts on: commits made while it runs must not be credited with it.
    commit=$(git rev-parse --short HEAD)
    deploy/compose up --run "$name" --env push1 --method "$method" --budget "$budget" --config "$config"
    run="$repo/runs/$name"
    if [ ! -s "$run/eval.json" ]; then
      say "$name: stopped before its evaluation (no $run/eval.json); the same command resumes it"
      exit 1
    fi
    python3 - "$run/eval.json" "$summary" "$method" "$seed" "$budget" "$cpu" "$family" "$model" "$commit" "$started" <<'PY'
import json, sys
src, dst, method, seed, budget, cpu, family, model, commit, started = sys.argv[1:]
report = json.load(open(src))
json.dump({"method": method, "seed": int(seed), "budget_env_steps": int(budget),
           "cpu": f"{cpu} (family {family} model {model})", "commit": commit,
           "started": started, "eval": report}, open(dst, "w"), indent=1)
PY
    say "$name: finished; $summary"
    finished=$((finished + 1))
    if [ "$limit" -gt 0 ] && [ "$finished" -ge "$limit" ]; then
      break 2
    fi
  done
done

runs=()
for summary in "$out"/*-s*.json; do
  [ -e "$summary" ] || continue
  base=$(basename "$summary" .json)
  [ -d "$repo/runs/push1-cmp-$base" ] && runs+=(--run "$repo/runs/push1-cmp-$base")
done
if [ ${#runs[@]} -gt 0 ]; then
  target/debug/wsc curves "${runs[@]}" --out "$out/curves.png"
fi
