#!/bin/bash
# 0.27.0 (worktree $OLD, its own numba cache $OLD_CACHE) against this tree: the same val scenes,
# rows compared on success, score, reached, executed, plan_calls.
cd "$(dirname "$0")/../../.."
PY="$PWD/.venv/bin/python"
E="eval --objects val --scenes 12 --strategies fpte,traditional,plan-all-reached --seed 0 --workers 1"
(cd "$OLD" && NUMBA_CACHE_DIR="$OLD_CACHE" PYTHONPATH="$OLD/src" "$PY" -m fpte.cli.main $E --json /tmp/same_old.json > /tmp/same_old.log 2>&1)
.venv/bin/fpte $E --json /tmp/same_new.json > /tmp/same_new.log 2>&1
"$PY" - <<'P'
import json
a = json.load(open("/tmp/same_old.json"))["rows"]; b = json.load(open("/tmp/same_new.json"))["rows"]
keys = ["success", "score", "reached", "executed", "plan_calls"]
same = [all(x[k] == y[k] for k in keys) for x, y in zip(a, b, strict=True)]
print("rows", len(a), "equal", sum(same), "differ", [i for i, s in enumerate(same) if not s])
print("successes 0.27.0 / 0.28.0:", sum(x["success"] for x in a), sum(y["success"] for y in b))
P
