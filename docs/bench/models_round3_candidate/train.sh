#!/bin/bash
# Third generation: the shipped (second-generation) evaluator and diffusion teacher fine-tuned on every schema 3 job, then distilled
set -e
cd /work/main
export MUJOCO_GL=egl NUMBA_CACHE_DIR=/work/data/r4/numba_cache_train
F=".venv/bin/fpte"
C=src/fpte/assets/models
M=/work/data/r4/models
DATA="--data /work/data/v3/train --data /work/data/v3/train2 --data /work/data/r2/train3 --data /work/data/r3/env1 --data /work/data/r4/train4"
{ time $F train evaluator $DATA --val /work/data/v3/val --init $C/evaluator.safetensors --lr 1e-4 --epochs 10 --augment 2 --half --seed 0 --threads 2 --out $M/evaluator.safetensors --json $M/train_evaluator.json ; } > $M/train_evaluator.log 2>&1
{ time $F train diffusion $DATA --val /work/data/v3/val --init $C/diffusion.safetensors --lr 1e-4 --epochs 30 --augment 2 --half --seed 0 --threads 2 --out $M/diffusion.safetensors --json $M/train_diffusion.json ; } > $M/train_diffusion.log 2>&1
{ time $F models distill $M/diffusion.safetensors --out $M/diffusion_d8.safetensors --objects train --observations 512 --student-steps 8 --passes 8 --steps-per-pass 500 --lr 1e-4 --seed 0 ; } > $M/distill_d8.log 2>&1
$F eval --objects val --scenes 100 --strategies fpte --seed 0 --workers 2 --k 512 --evaluator $M/evaluator.safetensors --generator $M/diffusion_d8.safetensors --json $M/eval_val100.json > $M/eval_val100.log 2>&1
$F eval --objects /work/data/dev_meshes_good --scenes 45 --strategies fpte --seed 5 --workers 2 --k 512 --evaluator $M/evaluator.safetensors --generator $M/diffusion_d8.safetensors --json $M/eval_dev45.json > $M/eval_dev45.log 2>&1
$F eval --objects /work/data/dev_meshes_good --scenes 45 --strategies fpte --seed 5 --workers 2 --k 512 --json $M/eval_dev45_shipped.json > $M/eval_dev45_shipped.log 2>&1
echo done > $M/done
