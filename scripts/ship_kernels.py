"""Compile the kernels the package ships (`src/fpte/assets/kernels/`) and write their manifest.

    python scripts/ship_kernels.py            # needs an x86-64-v3 CPU (AVX2 and FMA)

Runs `fpte warmup` over every stage in a fresh, empty kernel cache, with numba compiling for
x86-64-v3 (`fpte._kernel_cache.PORTABLE_CPU`), and copies what it compiled into the package
with a manifest: the numba and Python versions, the CPU, and per kernel module its stamp (the
digest of its sources, `kernel_stamp`) and index files. Run it after an edit to a kernel
module, and commit the result; `tests/test_kernel_cache.py` fails while the shipped stamps
differ from the sources'. Kernels are shipped only from a tree whose kernel modules are
committed (a dirty kernel module is refused), so the shipped set is the sources' in git.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from fpte import _kernel_cache as kc  # noqa: E402
from fpte.pipeline.warmup import WARMUP_STAGES  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--allow-dirty", action="store_true", help="ship from uncommitted kernel modules")
    args = ap.parse_args()
    if not kc._host_has_v3():
        print(f"ship_kernels: this CPU does not run {kc.PORTABLE_CPU}", file=sys.stderr)
        return 2
    mods = kc.kernel_modules()
    rels = [str(m.relative_to(kc._ROOT)) for m in mods]
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "--", *[str(m) for m in mods]],
        cwd=REPO, capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    if dirty and not args.allow_dirty:
        print(f"ship_kernels: uncommitted kernel modules:\n{dirty}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="fpte-ship-kernels-") as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp, PYTHONPATH=str(REPO / "src"))
        env.pop("NUMBA_CPU_NAME", None)
        env.pop("NUMBA_CPU_FEATURES", None)
        env.pop("FPTE_KERNEL_CPU", None)
        subprocess.run(
            [sys.executable, "-m", "fpte.cli.main", "warmup", "--cpu", "portable", "--stages", ",".join(WARMUP_STAGES)],
            cwd=REPO, env=env, check=True,
        )  # fmt: skip
        compiled = Path(tmp) / "fpte"
        out = kc.SHIPPED_DIR
        if out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True)
        import numba

        modules: dict[str, dict] = {}
        for mod, rel in zip(mods, rels, strict=True):
            sub = kc._subdir(mod)
            stem = mod.stem
            src = compiled / sub
            indexes = sorted(p.name for p in src.glob(f"{stem}.*.nbi")) if src.is_dir() else []
            if not indexes:
                continue
            (out / sub).mkdir(exist_ok=True)
            for p in sorted(src.iterdir()):
                if p.name.startswith(f"{stem}.") and p.suffix in (".nbi", ".nbc"):
                    shutil.copyfile(p, out / sub / p.name)
            modules[rel] = {"stamp": kc.kernel_stamp(mod), "indexes": indexes}
        manifest = {
            "numba": numba.__version__,
            "python": kc._python_tag(),
            "cpu": kc.PORTABLE_CPU,
            "modules": modules,
        }
        (out / kc.SHIPPED_MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    n = sum(len(m["indexes"]) for m in modules.values())
    print(f"ship_kernels: {n} kernels of {len(modules)} modules, {size / 1e6:.1f} MB, in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
