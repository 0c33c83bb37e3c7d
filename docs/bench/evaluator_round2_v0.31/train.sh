#!/usr/bin/env bash
# The second round of FPTE in the loop (docs/models.md, "A second round on FPTE's own decisions"):
# D4 was generated with the round-1 evaluator (EV_A, docs/bench/models_decision_v0.30/train.sh) in
# FPTE's decisions; the round-2 evaluator is the round-1 recipe on all three train jobs.
set -euo pipefail
D1=${D1:-/work/data/d1/train} D3=${D3:-/work/data/d3/train} D4=${D4:-/work/data/d4/train}
DVAL=${DVAL:-/work/data/dval/val} OUT=${OUT:-/work/data/ft} EV_A=${EV_A:-/work/data/ft/ev_a.safetensors}
# D4 (stopped by hand; resumable with the same command):
#   fpte datagen --objects train --scenes 20000 --grasps-per-scene 32 --learned-proposals 24 \
#       --learned-from decision --evaluator "$EV_A" --workers 2 --seed 45 --out "$D4"
fpte train evaluator --data "$D1" --data "$D3" --data "$D4" --val "$DVAL" --init evaluator --lr 1e-4 --epochs 8 \
  --augment 2 --half --no-progress --seed 0 --threads 2 --out "$OUT/ev_b.safetensors" --json "$OUT/ev_b.json"
