#!/usr/bin/env bash
# Does each method's observation VAE see the object on these scenes (issue 26, item 3)? Trains, per task
# family, WSC's VAE as compose trains it and the baselines' VAE (her, rig and skewfit share one setting per
# family) in the variants below, each for EPOCHS epochs of 100 batches of 128 on the default dataset that
# `deploy/compose up` makes, and collects factors.json (per true factor, the latent dimension most
# correlated with it on the held-out eval images) and the final losses with the KL, which is what shows a
# collapse. Resumable: a finished VAE is skipped. results/baselines.md records a run of it.
#
# Usage: [THREADS=N] [VARIANTS="NAME ..."] results/baseline-vaes.sh [EPOCHS] [TASK ...]
# (defaults: 20, push1 pickup door; THREADS: torch threads per VAE, default all cores; VARIANTS: some of
# the names below, default all)
# Writes runs/vae-study/TASK-METHOD-eEPOCHS/ and prints a Markdown table to stdout.
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
wsc="$repo/target/debug/wsc"
epochs=${1:-20}
shift || true
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(push1 pickup door)
study="$repo/runs/vae-study"
mkdir -p "$study"
# NAME:FLAGS of wsc vae (PAPER_BETA: the paper's beta for the task, 30 on Pickup, else 20). WSC's VAE as
# deploy/compose trains it (beta 1: README, "Phase 2"); the baselines' reference setting (the paper's
# size and beta, rlkit's Gaussian decoder), the same with the Bernoulli decoder, and the baselines'
# default (`[rig.vae]` unset: the paper's size with WSC's VAE's decoder and beta).
variants=(
  "wsc:--method wsc --beta 1"
  "rig:--method rig --likelihood gaussian --beta PAPER_BETA"
  "rig-bernoulli:--method rig --likelihood bernoulli --beta PAPER_BETA"
  "rig-bernoulli-b1:--method rig"
  "skewfit-pred:--method skewfit-pred"
)
if [ -n "${VARIANTS:-}" ]; then
  chosen=()
  for variant in "${variants[@]}"; do
    [[ " $VARIANTS " == *" ${variant%%:*} "* ]] && chosen+=("$variant")
  done
  [ ${#chosen[@]} -gt 0 ] || { echo "VARIANTS='$VARIANTS' names none of the variants" >&2; exit 2; }
  variants=("${chosen[@]}")
fi

for task in "${tasks[@]}"; do
  data="$study/data-$task"
  [ -s "$data/eval.npz" ] || "$wsc" dataset --env "$task" --out "$data" >&2
  for variant in "${variants[@]}"; do
    name=${variant%%:*}
    paper_beta=20
    [[ "$task" == pickup* ]] && paper_beta=30
    spec=${variant#*:}
    read -r -a flags <<<"${spec//PAPER_BETA/$paper_beta}"
    out="$study/$task-$name-e$epochs"
    if [ ! -s "$out/factors.json" ]; then
      echo "vae-study: $task, $name (${flags[*]}), $epochs epochs" >&2
      start=$SECONDS
      [ -z "${THREADS:-}" ] || flags+=(--threads "$THREADS")
      "$wsc" vae --data "$data" --out "$out.partial" --epochs "$epochs" "${flags[@]}" >&2
      echo "vae-study: $task $name took $((SECONDS - start)) s" >&2
      rm -rf "$out" && mv "$out.partial" "$out"
    fi
  done
done

names=()
for variant in "${variants[@]}"; do names+=("${variant%%:*}"); done
python3 - "$study" "$epochs" "${names[*]}" "${tasks[@]}" <<'EOF'
import json, sys
study, epochs, names, tasks = sys.argv[1], sys.argv[2], sys.argv[3].split(), sys.argv[4:]
print("| task | VAE (method) | latents | decoder | beta | final train loss (recon, KL) | best |Pearson| per factor on eval images |")
print("|---|---|---|---|---|---|---|")
for task in tasks:
    for name in names:
        d = f"{study}/{task}-{name}-e{epochs}"
        info = json.load(open(f"{d}/model.json"))["config"]
        last = [json.loads(l) for l in open(f"{d}/losses.jsonl")][-1]
        factors = json.load(open(f"{d}/factors.json"))
        shown = ", ".join(
            f"{f['factor']} {abs(f['pearson']):.2f}" if f["pearson"] is not None else f"{f['factor']} -"
            for f in factors
        )
        label = {
            "wsc": "WSC's observation VAE (compose)",
            "rig": "paper / rlkit reference",
            "rig-bernoulli": "reference, Bernoulli decoder",
            "rig-bernoulli-b1": "**chosen** (the baselines' default)",
            "skewfit-pred": "chosen + SkewFit+pred's factor head",
        }.get(name, name)
        if last.get("train_prediction") is not None:
            shown += f"; head MSE {last['train_prediction']:.4f}"
        print(
            f"| {task} | {label} | {info['latents']} | {info.get('likelihood', 'bernoulli')} | {info['beta']:g} "
            f"| {last['train_loss']:.4g} ({last['train_reconstruction']:.4g}, {last['train_kl']:.3g}) | {shown} |"
        )
EOF
