#!/bin/bash
# Fine-tunes all four shipped models on the v2 train split plus the v3 data (objects
# outside the train sizes: the train objects rescaled by 0.3-1.3, i.e. about 2-26 cm, and random
# shapes of 2-25 cm; each v3 directory counted twice), choosing on val; the test split is read
# only for the cards (tried, not shipped: docs/models.md, "A v3 fine-tune"). The data
# (docs/datagen.md, the v3 jobs):
#   fpte datagen --objects train --scale-range 0.3,1.3 --grasps-per-scene 32 --seed 14 --out V3A
#   python scripts/make_random_shapes.py SHAPES 300 1000
#   fpte datagen --mesh-dir SHAPES --grasps-per-scene 32 --seed 15 --out V3B
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=egl OMP_NUM_THREADS=2
V2=${V2:?set V2 to the directory holding v2b ... v2f and v2}
V3A=${V3A:?set V3A to the rescaled-objects job}
V3B=${V3B:?set V3B to the random-shapes job}
STAGE=${STAGE:-staging-finetune}
N=0
for d in $V2/v2b/train $V2/v2c/train $V2/v2d/train $V2/v2e/train $V2/v2f/train $V3A $V3B; do
  fpte data info "$d" --json /tmp/fpte_info.json > /dev/null
  N=$((N + $(python -c "import json;print(json.load(open('/tmp/fpte_info.json'))['attempts'])")))
done
mkdir -p "$STAGE"
DATA="$V2/v2b/train $V2/v2c/train $V2/v2d/train $V2/v2e/train $V2/v2f/train $V3A $V3A $V3B $V3B" \
VAL=$V2/v2/val TEST=$V2/v2/test OUT=$STAGE/models LOGS=$STAGE/logs \
STATUS="v3: v2 train split + v3 sizes and shapes ($N distinct attempts; v3 counted twice); fine-tuned from v2 by fpte at $(git rev-parse --short HEAD)" \
INIT_DIR=src/fpte/assets/models INIT_MODELS="evaluator cvae mdn diffusion" INIT_LR=3e-4 \
MODELS="evaluator diffusion cvae mdn" \
EPOCHS_EVALUATOR=${EPOCHS_EVALUATOR:-4} EPOCHS_DIFFUSION=${EPOCHS_DIFFUSION:-24} EPOCHS_CVAE=${EPOCHS_CVAE:-10} EPOCHS_MDN=${EPOCHS_MDN:-6} \
bash scripts/train_shipped.sh
