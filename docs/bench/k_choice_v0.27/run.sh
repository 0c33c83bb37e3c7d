#!/bin/bash
cd /work/main
export MUJOCO_GL=egl
for K in 512 192; do
  .venv/bin/fpte eval --objects val --scenes 100 --strategies fpte --seed 0 --workers 2 --k $K --json /work/data/r4/kstudy/val100_k$K.json > /work/data/r4/kstudy/val100_k$K.log 2>&1
done
