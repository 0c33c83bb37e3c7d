#!/usr/bin/env bash
# Trains the weights shipped in src/fpte/assets/models/ and writes their model cards.
#   DATA: the training split (several directories, space-separated, are concatenated),
#   VAL:  the validation split (the `val` objects: model selection, early stopping, the
#         evaluator's temperature); unset, DATA's objects are split 85/15 instead (v1 data),
#   TEST: the test split (the `test` objects), used for the cards' metrics only.
#   INIT_DIR + INIT_MODELS (optional): warm-start these models from INIT_DIR/<model>.safetensors
#         (`fpte train --init`), at learning rate INIT_LR (default 3e-4).
# Usage: DATA=/work/data/v2/train VAL=/work/data/v2/val TEST=/work/data/v2/test STATUS="..." \
#        bash scripts/train_shipped.sh
set -euo pipefail
DATA=${DATA:?set DATA to the training split}
TEST=${TEST:?set TEST to the test split}
STATUS=${STATUS:-}
# epochs per model: the generators learn from the successes only, a third to a half of the rows
declare -A EPOCHS=([evaluator]=${EPOCHS_EVALUATOR:-40} [cvae]=${EPOCHS_CVAE:-150} [mdn]=${EPOCHS_MDN:-100} [diffusion]=${EPOCHS_DIFFUSION:-200})
OUT=${OUT:-src/fpte/assets/models}
LOGS=${LOGS:-docs/bench/models}
mkdir -p "$OUT" "$LOGS"
if [[ -n "${VAL:-}" ]]; then split=(--val "$VAL"); else split=(--val-objects 0.15); fi
data=(); for d in $DATA; do data+=(--data "$d"); done
common=("${data[@]}" "${split[@]}" --augment 2 --half --no-progress --seed 0 --status "$STATUS")
for m in ${MODELS:-evaluator cvae mdn diffusion}; do
  init=()
  if [[ " ${INIT_MODELS:-} " == *" $m "* ]]; then
    # a copy: OUT may be INIT_DIR (the card keeps the source's status and data fingerprint)
    src="${INIT_DIR:?set INIT_DIR with INIT_MODELS}/$m.safetensors"
    mkdir -p "${TMPDIR:-/tmp}/fpte_init"
    cp "$src" "${TMPDIR:-/tmp}/fpte_init/$m.safetensors"
    init=(--init "${TMPDIR:-/tmp}/fpte_init/$m.safetensors" --lr "${INIT_LR:-3e-4}")
  fi
  fpte train "$m" "${common[@]}" "${init[@]}" --epochs "${EPOCHS[$m]}" --out "$OUT/$m.safetensors" \
    --json "$LOGS/train_$m.json" 2>&1 | tee "$LOGS/train_$m.log"
done
fpte models test "$OUT/evaluator.safetensors" --data "$TEST" --write-card \
  --reliability docs/img/evaluator_reliability.png --json "$LOGS/test_evaluator.json"
for m in cvae mdn diffusion; do
  fpte models test "$OUT/$m.safetensors" --data "$TEST" --write-card --json "$LOGS/test_$m.json"
done
fpte models list
