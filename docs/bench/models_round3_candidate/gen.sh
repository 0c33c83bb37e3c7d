#!/bin/bash
# FPTE in the loop, third generation: the shipped (0.22.0, second-generation) evaluator and diffusion_d8 propose
cd /work/wt/job4
export PYTHONPATH=$PWD/src MUJOCO_GL=egl NUMBA_CACHE_DIR=/work/data/r4/numba_cache
PY=/work/main/.venv/bin/python
$PY -m fpte.cli.main datagen --objects train --scenes 20000 --grasps-per-scene 32 --learned-proposals 16 --workers 2 --seed 36 --no-progress --json /work/data/r4/train4.json --out /work/data/r4/train4
