#!/usr/bin/env bash
# Issue 26, item 5: push1, WSC against HER, RIG and Skew-Fit, 3 seeds each, at one budget, every method
# with its own settings (compose's defaults: deploy/configs/quick.toml, the VAE trained online, each
# baseline's own VAE). One run is about 80 min at 50,000 env steps on two Zen 1 AVX2 cores (WSC and
# HER seed 0, results/push1-comparison.md), so the grid takes many sessions: it is resumable at two
# levels. A finished run (its summary in results/push1-comparison/) is skipped; an unfinished one is
# started again with the same run name, and deploy/compose resumes its processes from their
# checkpoints. Run it, commit what it wrote, repeat.
#
# Usage: [BUDGET=50000] [RUNS=N] [SEEDS="0 1 2"] [ENCODER_PAIRS=65536] [ENCODER_ITERS=8000]
#        results/push1-comparison.sh [METHOD ...]
#   METHOD: wsc her rig skewfit (default: all four, seed by seed so a partial grid has every method);
#           skewfit-pred and skewfit-dr when named
#   RUNS:   stop after this many finished runs (default: the whole grid)
#   SEEDS:  the seeds to run, in order (default: 0 1 2, the issue's three)
#   ENCODER_PAIRS, ENCODER_ITERS: the labelled pairs and rank-pairing iterations of the phase-1
#           encoder of the methods that use it (wsc, skewfit-dr), whose runs are then named
#           METHOD-pPAIRS-dITERS. The issue asks for an encoder at the paper's Pearson on I; compose's
#           default (4,096 pairs, 1,000 iterations) leaves the hand short, and 5,000 iterations on those
#           pairs still left hand_x at 0.92 (results/push1-comparison.md), so the grid takes the recipe
#           that met all four targets on two seeds (results/representation.md, Push n=1 item 5). The
#           other methods take compose's default phase 1: they use only its images and VAE.
# Writes runs/push1-cmp-NAME-sSEED/ and results/push1-comparison/NAME-sSEED.json (NAME the method, with
# -pPAIRS-dITERS for the encoder's users; the run's
# eval.json with the CPU, the commit it first started on and every start in `starts`; each start is
# appended to runs/push1-cmp-NAME-sSEED.starts as it happens) and the run's curve inputs in
# results/push1-comparison/runs/NAME-sSEED/ (run.json, run.toml, learner/metrics.jsonl, eval.json), then,
# once any runs are finished, curves.png, curves.json and curves-latent-vs-true.png over them (`wsc
# curves`: seeds as a band).
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"
budget=${BUDGET:-50000}
limit=${RUNS:-0}
read -r -a seeds <<<"${SEEDS:-0 1 2}"
encoder_pairs=${ENCODER_PAIRS:-65536}
encoder_iters=${ENCODER_ITERS:-8000}
for n in "$encoder_pairs" "$encoder_iters"; do
  [[ "$n" =~ ^[1-9][0-9]*$ ]] || { printf 'push1-comparison: ENCODER_PAIRS and ENCODER_ITERS must be positive numbers, not %s\n' "$n" >&2; exit 1; }
done
methods=("$@")
[ ${#methods[@]} -gt 0 ] || methods=(wsc her rig skewfit)
out="$repo/results/push1-comparison"
mkdir -p "$out"
say() { printf 'push1-comparison: %s\n' "$*" >&2; }
cpu=$(lscpu | awk -F: '/Model name/ { gsub(/^ +/, "", $2); print $2; exit }')
family=$(lscpu | awk -F: '/CPU family/ { gsub(/ /, "", $2); print $2; exit }')
model=$(lscpu | awk -F: '/^Model:/ { gsub(/ /, "", $2); print $2; exit }')

finished=0
for seed in "${seeds[@]}"; do
  for method in "${methods[@]}"; do
    # 4,096 pairs and 1,000 iterations are compose's defaults: the other methods get the phase 1 that a
    # plain `deploy/compose up` makes.
    label=$method pairs=4096 iters=1000
    if [[ "$method" =~ ^(wsc|skewfit-dr)$ ]]; then
      pairs=$encoder_pairs iters=$encoder_iters label="$method-p$pairs-d$iters"
    fi
    name="push1-cmp-$label-s$seed"
    summary="$out/$label-s$seed.json"
    if [ -s "$summary" ]; then
      say "$name: done ($summary)"
      continue
    fi
    # quick.toml with this seed for the replay, the learner and the actors, the learner's arithmetic
    # fixed at fp32 (`auto` would take bf16 on a CPU with native bf16, and the seeds of one method run on
    # whichever machines the sessions get), and every method's VAE trained online, as the grid's runs
    # have had it from the start (quick.toml's `auto` keeps WSC's fixed).
    config="$repo/runs/$name.toml"
    mkdir -p "$repo/runs"
    sed -e "s/^\[replay\]$/[replay]\nseed = $seed/" -e "s/^\[learner\]$/[learner]\nseed = $seed/" \
      -e "s/^\[actor\]$/[actor]\nseed = $seed/" -e 's/^\[sac\]$/[sac]\nprecision = "f32"/' \
      -e 's/^online = "auto"$/online = true/' deploy/configs/quick.toml >"$config"
    grep -c "^seed = $seed$" "$config" | grep -qx 3 || { say "could not set the seeds in $config"; exit 1; }
    grep -qx 'precision = "f32"' "$config" || { say "could not set the precision in $config"; exit 1; }
    grep -qx 'online = true' "$config" || { say "could not set [vae] online in $config"; exit 1; }
    say "$name: starting (or resuming) at budget $budget"
    run="$repo/runs/$name"
    # Every start of the run, with the code it started on, one "COMMIT TIME" line each: a resumed run
    # is credited with all of them, and commits made while it runs with none. A run folder that is
    # gone means a fresh run, so its history starts again.
    starts="$repo/runs/$name.starts"
    [ -d "$run" ] || : >"$starts"
    printf '%s %s\n' "$(git rev-parse --short HEAD)" "$(date -u +%FT%TZ)" >>"$starts"
    deploy/compose up --run "$name" --env push1 --method "$method" --budget "$budget" --config "$config" \
      --label-pairs "$pairs" --disentangle-iters "$iters"
    if [ ! -s "$run/eval.json" ]; then
      say "$name: stopped before its evaluation (no $run/eval.json); the same command resumes it"
      exit 1
    fi
    python3 - "$run/eval.json" "$summary" "$method" "$seed" "$budget" "$cpu" "$family" "$model" "$starts" \
      "$pairs" "$iters" <<'PY'
import json, sys
src, dst, method, seed, budget, cpu, family, model, starts_file, pairs, iters = sys.argv[1:]
report = json.load(open(src))
starts = [dict(zip(("commit", "started"), line.split())) for line in open(starts_file) if line.strip()]
json.dump({"method": method, "seed": int(seed), "budget_env_steps": int(budget),
           "phase1_label_pairs": int(pairs), "phase1_encoder_iters": int(iters),
           "cpu": f"{cpu} (family {family} model {model})", "commit": starts[0]["commit"],
           "started": starts[0]["started"], "starts": starts, "eval": report}, open(dst, "w"), indent=1)
PY
    # What `wsc curves` reads from a run, kept beside the summary: the run folder stays on the machine
    # that ran it, and a figure over every seed must not depend on all of them being on one machine.
    kept="$out/runs/$label-s$seed"
    mkdir -p "$kept/learner"
    cp "$run/learner/metrics.jsonl" "$kept/learner/"
    cp "$run/eval.json" "$kept/"
    cp "$run/run.toml" "$kept/"
    cp "$run/run.json" "$kept/"  # its learner and config paths are relative to the run folder
    # The interpretability sweep's figure (goal latents swept, where the final puck went).
    [ -s "$run/interpret.png" ] && cp "$run/interpret.png" "$out/$label-s$seed-interpret.png"
    say "$name: finished; $summary"
    finished=$((finished + 1))
    if [ "$limit" -gt 0 ] && [ "$finished" -ge "$limit" ]; then
      break 2
    fi
  done
done

# The figure covers a finished run through its kept curve inputs, else through its run folder. Where
# some finished run has neither (it ran on another machine before its inputs were kept), the committed
# curves.png stays as drawn over the runs it names, and this draws curves-kept.png over the rest.
runs=()
missing=()
for summary in "$out"/*-s*.json; do
  [ -e "$summary" ] || continue
  base=$(basename "$summary" .json)
  if [ -s "$out/runs/$base/run.json" ]; then
    runs+=(--run "$out/runs/$base")
  elif [ -d "$repo/runs/push1-cmp-$base" ]; then
    runs+=(--run "$repo/runs/push1-cmp-$base")
  else
    missing+=("$base")
  fi
done
figure="$out/curves.png"
if [ ${#missing[@]} -gt 0 ]; then
  say "no curve inputs here for ${missing[*]}: curves.png is left as it is; drawing curves-kept.png"
  figure="$out/curves-kept.png"
fi
if [ ${#runs[@]} -gt 0 ]; then
  target/debug/wsc curves "${runs[@]}" --out "$figure"
fi
