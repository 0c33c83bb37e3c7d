#!/usr/bin/env bash
# The models trained on FPTE's own decisions (docs/models.md, "Trained on FPTE's own decisions").
# D1, D3, DVAL: the three datagen jobs of docs/datagen.md, "FPTE's own decisions as attempts".
set -euo pipefail
D1=${D1:-/work/data/d1/train} D3=${D3:-/work/data/d3/train} DVAL=${DVAL:-/work/data/dval/val}
OUT=${OUT:-/work/data/ft}
mkdir -p "$OUT"
fpte train evaluator --data "$D1" --data "$D3" --val "$DVAL" --init evaluator --lr 1e-4 --epochs 8 \
  --augment 2 --half --no-progress --seed 0 --threads 1 --out "$OUT/evaluator.safetensors" --json "$OUT/train_evaluator.json"
fpte train diffusion --data "$D1" --data "$D3" --val "$DVAL" --init diffusion --lr 1e-4 --epochs 150 \
  --augment 2 --half --no-progress --seed 0 --threads 1 --out "$OUT/diffusion.safetensors" --json "$OUT/train_diffusion.json"
fpte models distill "$OUT/diffusion.safetensors" --out "$OUT/diffusion_d8.safetensors" --objects train \
  --observations 512 --student-steps 8 --passes 8 --steps-per-pass 500 --lr 1e-4 --seed 0
