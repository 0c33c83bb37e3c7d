#!/bin/bash
# 0.27.0 (a worktree of tag v0.27.0 at $OLD, its own numba cache) against this tree, alternating,
# on the same machine in one sitting; the machine's other jobs stopped.
#   OLD=/path/to/v0.27.0-worktree OLD_CACHE=/path/to/its/numba-cache bash docs/bench/planners_v0.28/ab.sh
set -e
cd "$(dirname "$0")/../../.."
OUT=docs/bench/planners_v0.28
W="--weights diffusion=src/fpte/assets/models/diffusion_d8.safetensors --weights cvae=src/fpte/assets/models/cvae.safetensors --weights evaluator=src/fpte/assets/models/evaluator.safetensors"
PY="$PWD/.venv/bin/python"
old() { (cd "$OLD" && NUMBA_CACHE_DIR="$OLD_CACHE" PYTHONPATH="$OLD/src" "$PY" -m fpte.cli.main "$@"); }
new() { .venv/bin/fpte "$@"; }
for r in 1 2; do
  for v in old new; do
    $v bench planners --goals 1,128,512 --planners fabrics,trajopt,ompl-one-by-one --repeat 1 --json "$PWD/$OUT/ab_planners_${v}_$r.json" > "$OUT/ab_planners_${v}_$r.log" 2>&1
  done
  for v in old new; do
    $v bench decision --k 128,512 --proposers diffusion,cvae,heuristic --repeat 3 --threads 2 $W --json "$PWD/$OUT/ab_decision_${v}_$r.json" > "$OUT/ab_decision_${v}_$r.log" 2>&1
  done
done
