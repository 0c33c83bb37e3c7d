#!/bin/bash
# session 13: stop the v2f data job at 300,000 train attempts over v2b-v2f, then retrain
# (the evaluator from scratch; cvae, mdn and diffusion warm-started from the shipped weights,
# `fpte train --init`) choosing on val; the test split is read only for the cards.
set -uo pipefail
cd /work/main
. .venv/bin/activate
export MUJOCO_GL=egl OMP_NUM_THREADS=2
BEFORE=203303; BEFORE_F=26791
TARGET_F=$((300000 - BEFORE + BEFORE_F + 400))   # a small margin over 300,000
count() { fpte data info /work/data/v2f/train --json /tmp/v2f_info.json >/dev/null 2>&1; python -c "import json;print(json.load(open('/tmp/v2f_info.json'))['attempts'])"; }
while true; do
  n=$(count); echo "$(date -u +%T) v2f $n / $TARGET_F"
  [[ "$n" -ge "$TARGET_F" ]] && break
  sleep 180
done
pkill -f "fpte datagen"; sleep 5; pkill -f multiprocessing.forkserver; sleep 3
echo "== $(date -u +%FT%TZ) datagen stopped"
for j in b c d e f; do fpte data info /work/data/v2$j/train --json /work/logs/s13/info_$j.json > /work/logs/s13/info_$j.txt; done
fpte data info /work/data/v2f/train --json docs/bench/datagen_v2f_train_info.json > /dev/null
fpte data info /work/data/v2e/train --json docs/bench/datagen_v2e_train_info.json > /dev/null
N=$(python -c "import json;print(sum(json.load(open(f'/work/logs/s13/info_{j}.json'))['attempts'] for j in 'bcdef'))")
echo "== $(date -u +%FT%TZ) train on $N attempts"
rm -rf /work/staging13; mkdir -p /work/staging13
DATA="/work/data/v2b/train /work/data/v2c/train /work/data/v2d/train /work/data/v2e/train /work/data/v2f/train" \
VAL=/work/data/v2/val TEST=/work/data/v2/test OUT=/work/staging13/models LOGS=/work/staging13/logs \
STATUS="v2: schema-v2 data (issue-12 physics labels), train splits v2b-v2f, $N attempts (recipe: docs/datagen.md); trained by fpte at $(git rev-parse --short HEAD)" \
INIT_DIR=src/fpte/assets/models INIT_MODELS="cvae mdn diffusion" INIT_LR=3e-4 \
MODELS="evaluator diffusion cvae mdn" \
EPOCHS_EVALUATOR=12 EPOCHS_DIFFUSION=80 EPOCHS_CVAE=30 EPOCHS_MDN=16 \
bash scripts/train_shipped.sh
echo "== $(date -u +%FT%TZ) trained; val 100 (fpte), new vs shipped"
fpte eval --objects val --scenes 100 --strategies fpte --workers 2 --no-progress \
  --generator /work/staging13/models/diffusion.safetensors --evaluator /work/staging13/models/evaluator.safetensors \
  --json /work/staging13/eval_val100_new.json 2>&1 | tail -6
echo "== $(date -u +%FT%TZ) all done"
