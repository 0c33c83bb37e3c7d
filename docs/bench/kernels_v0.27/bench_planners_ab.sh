#!/bin/bash
cd /work/main
for r in 1 2; do
  for mode in port nat; do
    if [ $mode = nat ]; then export FPTE_KERNEL_CPU=native; else unset FPTE_KERNEL_CPU; fi
    NUMBA_CACHE_DIR=/tmp/nc_$mode .venv/bin/fpte bench planners --goals 128,512 --planners fabrics --repeat 3 --json /tmp/ab_${mode}_$r.json > /tmp/ab_${mode}_$r.log 2>&1
  done
done
