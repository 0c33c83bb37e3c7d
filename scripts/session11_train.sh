#!/bin/bash
# session 11: retrain on v2b + v2c + v2d into a staging dir; choose on val (fpte eval, 100 val scenes)
set -euo pipefail
cd /work/main
. .venv/bin/activate
export MUJOCO_GL=egl OMP_NUM_THREADS=2
fpte data info /work/data/v2d/train --json docs/bench/datagen_v2d_train_info.json > /work/logs/s11/info_d.txt
NB=$(fpte data info /work/data/v2b/train | awk '/^  attempts/ {print $2}')
NC=$(fpte data info /work/data/v2c/train | awk '/^  attempts/ {print $2}')
ND=$(awk '/^  attempts/ {print $2}' /work/logs/s11/info_d.txt)
N=$((NB + NC + ND))
echo "== $(date -u +%FT%TZ) train on $N attempts (v2b $NB + v2c $NC + v2d $ND)"
DATA="/work/data/v2b/train /work/data/v2c/train /work/data/v2d/train" VAL=/work/data/v2/val TEST=/work/data/v2/test \
OUT=${OUT:-/work/staging/models} LOGS=${LOGS:-/work/staging/logs} \
STATUS="interim v2: schema-v2 data (issue-12 physics labels), partial train splits v2b + v2c + v2d, $N attempts (recipe: docs/datagen.md); trained by fpte at $(git rev-parse --short HEAD)" \
EPOCHS_EVALUATOR=${EPOCHS_EVALUATOR:-24} EPOCHS_CVAE=${EPOCHS_CVAE:-100} EPOCHS_MDN=${EPOCHS_MDN:-60} EPOCHS_DIFFUSION=${EPOCHS_DIFFUSION:-300} \
bash scripts/train_shipped.sh
echo "== $(date -u +%FT%TZ) trained; eval val 100 with the staged weights"
fpte eval --objects val --scenes 100 --strategies fpte --workers 2 --no-progress \
  --generator /work/staging/models/diffusion.safetensors --evaluator /work/staging/models/evaluator.safetensors \
  --json /work/staging/eval_val100_new.json 2>&1 | tail -14
echo "== $(date -u +%FT%TZ) all done"
