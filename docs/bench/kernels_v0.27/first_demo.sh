#!/bin/bash
# fresh checkout at another path, empty caches: cold vs warm first demo, shipped (portable) and native kernels
cd /tmp/fresh
export PYTHONPATH=/tmp/fresh/src MUJOCO_GL=egl
PY=/work/main/.venv/bin/python
run() { # name env...
  local name=$1; shift
  /usr/bin/env "$@" bash -c "TIMEFORMAT='%R wall %U user'; time $PY -m fpte.cli.main demo --no-render --strategies fpte" > /tmp/fr_$name.log 2>&1
  echo "$name: $(tail -1 /tmp/fr_$name.log) | $(grep -c '  compiled ' /tmp/fr_$name.log) kernels compiled"
}
rm -rf /tmp/fc_p /tmp/fc_n
run shipped_cold NUMBA_CACHE_DIR=/tmp/fc_p FPTE_CACHE_DIR=/tmp/fc_p/h
run shipped_warm NUMBA_CACHE_DIR=/tmp/fc_p FPTE_CACHE_DIR=/tmp/fc_p/h
run native_cold NUMBA_CACHE_DIR=/tmp/fc_n FPTE_CACHE_DIR=/tmp/fc_n/h FPTE_KERNEL_CPU=native
run native_warm NUMBA_CACHE_DIR=/tmp/fc_n FPTE_CACHE_DIR=/tmp/fc_n/h FPTE_KERNEL_CPU=native
run shipped_cold2 NUMBA_CACHE_DIR=/tmp/fc_p2 FPTE_CACHE_DIR=/tmp/fc_p2/h
run shipped_warm2 NUMBA_CACHE_DIR=/tmp/fc_p2 FPTE_CACHE_DIR=/tmp/fc_p2/h
