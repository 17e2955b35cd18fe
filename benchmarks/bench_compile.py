"""Where the cold compile goes: each unit of ``ringsumo warm`` (ringsumo.warm.GROUPS) in a fresh process with an
empty numba cache, and, per compiled kernel, numba's own time and LLVM's, from numba's compile metadata
(``timers``: the time each specialisation held the compiler lock, and of it the LLVM lock).

    python benchmarks/bench_compile.py                 # every unit, one after the other (one core)
    python benchmarks/bench_compile.py --units run gradient --json out.json

A kernel that calls another compiled (not inlined) kernel compiles it inside its own compile: its figures
include the callee's, which has its own row too. ``wall`` is the unit's wall time in its process, set-up
included (each unit's set-up runs a scenario's warm-up: the forward run compiles first in every process).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from ringsumo import warm, _jit
import inspect
group, unit = sys.argv[1], sys.argv[2]
if len(inspect.signature(warm._unit).parameters) == 3:  # a unit per place: all its places, as one unit was
    for place in warm.GROUPS[group][unit][-1]:
        warm._unit(group, unit, place)
else:  # ringsumo before kernels were compiled per choice: a unit ran every flavour itself
    warm._unit(group, unit)
wall = time.perf_counter() - t0
rows = []
for d in _jit._KERNELS:
    for sig, cres in list(d.overloads.items()):
        md = getattr(cres, "metadata", None) or {}
        timers = md.get("timers", {})
        if "compiler_lock" not in timers:
            continue  # loaded from the cache (not compiled here) or compiled outside the lock
        f = d.py_func
        rows.append({
            "kernel": f"{f.__module__.split('.')[-1]}.{f.__qualname__}",
            "sig": ", ".join(str(a) for a in sig)[:60],
            "total_s": timers["compiler_lock"],
            "llvm_s": timers.get("llvm_lock", 0.0),
        })
print(json.dumps({"unit": unit, "wall_s": wall, "kernels": rows}))
"""


def run_unit(group: str, unit: str) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        t0 = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", _CHILD, group, unit], env=env, capture_output=True, text=True, check=True
        )
        r = json.loads(out.stdout.strip().splitlines()[-1])
        r["process_s"] = time.perf_counter() - t0
        return r


def main() -> None:
    from ringsumo.warm import GROUPS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--units", nargs="*", help="units of ringsumo.warm.GROUPS (default: all)")
    ap.add_argument("--json", help="write the figures here too")
    ap.add_argument(
        "--write-estimates",
        action="store_true",
        help="write ringsumo/_compile_estimates.py: each specialised kernel's median cold compile over its choices, "
        "the estimate the line a compile prints gives",
    )
    args = ap.parse_args()
    units = [(g, u) for g in GROUPS for u in GROUPS[g] if not args.units or u in args.units]
    results = []
    for g, u in units:
        r = run_unit(g, u)
        results.append(r)
        print(f"unit {u}: {r['process_s']:.1f} s in a fresh process (empty cache)", file=sys.stderr, flush=True)
    print("| unit | kernel | signature | compile [s] | of it numba [s] | of it LLVM [s] |")
    print("|---|---|---|---|---|---|")
    for r in results:
        for k in sorted(r["kernels"], key=lambda k: -k["total_s"]):
            if k["total_s"] < 0.5:
                continue
            numba_s = k["total_s"] - k["llvm_s"]
            print(
                f"| {r['unit']} | {k['kernel']} | {k['sig']} | {k['total_s']:.1f} | {numba_s:.1f} | {k['llvm_s']:.1f} |"
            )
    print()
    print("| unit | process wall [s] |")
    print("|---|---|")
    for r in results:
        print(f"| {r['unit']} | {r['process_s']:.1f} |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)
    if args.write_estimates:
        write_estimates(results)


def write_estimates(results: list[dict]) -> None:
    """The median compile [s] of each specialised kernel (``name__choice``) over the choices measured, in the
    first signature it compiled (a kernel compiled inside another is counted in its caller's figure too)."""
    import statistics
    from pathlib import Path

    by: dict[str, list[float]] = {}
    for r in results:
        for k in r["kernels"]:
            name = k["kernel"].split(".", 1)[1]
            if "__" in name:
                by.setdefault(name.split("__", 1)[0], []).append(k["total_s"])
    lines = [f"    {json.dumps(n)}: {statistics.median(v):.1f}," for n, v in sorted(by.items())]
    path = Path(__file__).resolve().parents[1] / "ringsumo" / "_compile_estimates.py"
    path.write_text(
        '''"""Each specialised kernel's cold compile [s], for the line a compile prints (ringsumo._jit._CompileNotice).
Written by ``python benchmarks/bench_compile.py --write-estimates`` (the median over the choices it compiled);
do not edit by hand."""

ESTIMATES: dict[str, float] = {
'''
        + "\n".join(lines)
        + "\n}\n"
    )
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
