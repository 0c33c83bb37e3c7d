#!/bin/bash
# The believed camera pose refined against the table and the robot (0.29.0): the registration
# error it leaves, and what it does to FPTE on val (the shipped models, K = 512, drawn cameras).
set -e
export MUJOCO_GL=egl
python benchmarks/camera_registration.py --objects val --scenes 100 --json docs/bench/camera_registration_v0.29/val100.json
for R in none table robot; do
  fpte eval --objects val --scenes 100 --strategies fpte --seed 0 --workers 2 --k 512 --camera-refine $R \
    --json eval_val100_k512_refine_$R.json
done
# the data engine's table pinch on rings and pebbles with the pose refined (4 scenes each, K = 16)
python scripts/proposer_by_family.py ring,pebble --scenes 4 --camera-refine robot
