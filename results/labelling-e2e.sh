#!/usr/bin/env bash
# End to end for labels from people (results/labelling.md): a push1 dataset rendered by `wsc dataset`,
# its training images written as PNG files, imported with `wsc import`'s code and labelled through the page
# in headless Chromium by a simulated person (5% of answers wrong), against the same images with simulator
# labels of the same count and noise (`wsc dataset --pairs N --noise 0.05`). Both are trained with
# `wsc disentangle` and measured on the same rendered eval.npz. Resumable: finished steps are skipped.
# Usage: results/labelling-e2e.sh [OUT (runs/label-e2e)] [ITERS (2500)] [SEED (0)] [PAIRS (1024)]
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=${1:-runs/label-e2e} iters=${2:-2500} seed=${3:-0} pairs=${4:-1024}
cd "$repo"
cargo build -q --bin wsc
cargo build -q -p wsc-labelling --example simulated_labelling
wsc=target/debug/wsc
mkdir -p "$out"
[ -s "$out/sim/train.npz" ] ||
  "$wsc" dataset --env push1 --pairs "$pairs" --noise 0.05 --seed 0 --out "$out/sim"
[ -s "$out/page/eval.npz" ] ||
  target/debug/examples/simulated_labelling --sim "$out/sim" --out "$out/page" --pairs "$pairs" \
    --error 0.05 --seed "$seed"
for labels in sim page; do
  model="$out/model-$labels-seed$seed"
  [ -s "$model/metrics.json" ] ||
    "$wsc" disentangle --data "$out/$labels" --out "$model" --iters "$iters" --seed "$seed" \
      $( [ -d "$model/checkpoint" ] && echo --resume )
done
# Eval Pearson of both final encoders, recomputed with NumPy from `wsc encode` (an independent check of
# the numbers in metrics.json).
python=$(sed -n 's/^WSC_PYTHON = "\(.*\)"/\1/p' .cargo/config.toml)
for labels in sim page; do
  model="$out/model-$labels-seed$seed"
  "$wsc" encode --model "$model" --data "$out/sim/eval.npz" --out "$model/eval_latents.npy" >/dev/null
done
"$python" - "$out" "$seed" <<'PY'
import json, sys
import numpy as np
out, seed = sys.argv[1], sys.argv[2]
ev = np.load(f"{out}/sim/eval.npz")
names = list(ev["factor_names"])
row = {}
for labels in ("sim", "page"):
    z = np.load(f"{out}/model-{labels}-seed{seed}/eval_latents.npy")
    r = [float(np.corrcoef(z[:, k], ev["factors"][:, k])[0, 1]) for k in range(len(names))]
    stored = json.load(open(f"{out}/model-{labels}-seed{seed}/metrics.json"))["pearson_eval"]
    assert all(abs(r[k] - stored[n]) < 1e-3 for k, n in enumerate(names)), (labels, r, stored)
    row[labels] = r
print("factor  " + "  ".join(f"{n:>8}" for n in names))
for labels in ("sim", "page"):
    print(f"{labels:<7} " + "  ".join(f"{v:8.4f}" for v in row[labels]))
print("page-sim" + "  ".join(f"{p - s:+8.4f}" for p, s in zip(row["page"], row["sim"])))
PY
