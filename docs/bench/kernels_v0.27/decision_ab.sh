#!/bin/bash
cd /work/main
for mode in native portable; do
  FPTE_KERNEL_CPU=$mode NUMBA_CACHE_DIR=/tmp/nc_dec .venv/bin/fpte bench decision --k 128,512 --proposers diffusion,cvae --repeat 3 --threads 2 --weights diffusion=src/fpte/assets/models/diffusion_d8.safetensors --weights cvae=src/fpte/assets/models/cvae.safetensors --weights evaluator=src/fpte/assets/models/evaluator.safetensors --json /tmp/dec_$mode.json > /tmp/dec_$mode.log 2>&1
done
