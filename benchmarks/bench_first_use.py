"""What a new user waits for: the first commands after installing, each from an empty numba cache, compile
included, against the same command with everything it needs already cached. Builds given as interpreters (each
with a ringsumo installed) are measured alternately, figure by figure, so that the machine's noise falls on all
of them alike.

    python benchmarks/bench_first_use.py [--python PY [PY ...]] [--pipeline]

1. ``ringsumo simulate --scenario paper --controller fs`` into an empty cache (the README's first command right
   after its install command), and again with that cache (warm);
2. ``ringsumo optimize --scenario paper --controller fs`` (the default method) after the first simulate, so with
   only what simulate compiled in the cache (a user's second command), and again (warm): the difference is
   what its first use compiles;
3. ``ringsumo warm --all`` into an empty cache (what the pipeline and the test suites use);
4. with --pipeline: ``ringsumo pipeline`` into an empty cache and again (warm).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time


def command(python: str, cache: str, *args: str) -> float:
    """Wall time [s] of one ``python -m ringsumo ...`` process with numba's cache in ``cache``."""
    env = dict(os.environ, MPLBACKEND="Agg", NUMBA_CACHE_DIR=cache, RINGSUMO_QUIET_COMPILE="1")
    with tempfile.TemporaryDirectory() as cwd:  # no source tree in the working folder: the installed build runs
        t = time.perf_counter()
        p = subprocess.run([python, "-m", "ringsumo", *args], capture_output=True, text=True, env=env, cwd=cwd)
        wall = time.perf_counter() - t
    if p.returncode:
        raise SystemExit(
            f"{python} -m ringsumo {' '.join(args)} failed: {(p.stderr.strip().splitlines() or ['?'])[-1]}"
        )
    return wall


def _commands(python: str) -> dict[str, float]:
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as runs:
        sim = ("simulate", "--scenario", "paper", "--controller", "fs", "--no-figures")
        out["simulate, empty cache"] = command(python, cache, *sim, "--out", f"{runs}/s1")
        out["simulate, warm"] = command(python, cache, *sim, "--out", f"{runs}/s2")
        opt = ("optimize", "--scenario", "paper", "--controller", "fs")
        out["optimize after simulate (its first use)"] = command(python, cache, *opt, "--out", f"{runs}/o1")
        out["optimize, warm"] = command(python, cache, *opt, "--out", f"{runs}/o2")
    return out


def _warm_all(python: str) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as cache:
        return {"warm --all, empty cache": command(python, cache, "warm", "--all")}


def _pipeline(python: str) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as runs:
        return {
            "pipeline, empty cache": command(python, cache, "pipeline", "--out", f"{runs}/p1"),
            "pipeline, warm": command(python, cache, "pipeline", "--out", f"{runs}/p2"),
        }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--python", nargs="+", default=[sys.executable], help="interpreters of the builds to compare")
    ap.add_argument("--pipeline", action="store_true", help="also the pipeline (several minutes)")
    args = ap.parse_args()
    results: dict[str, dict[str, float]] = {py: {} for py in args.python}
    for block in (_commands, _warm_all) + ((_pipeline,) if args.pipeline else ()):
        for py in args.python:  # block by block, each build in turn
            results[py].update(block(py))
    names = list(next(iter(results.values())))
    print("| | " + " | ".join(args.python) + " |")
    print("|---|" + "---|" * len(args.python))
    for name in names:
        print(f"| {name} [s] | " + " | ".join(f"{results[py][name]:.1f}" for py in args.python) + " |")
    for py, r in results.items():
        more = r["optimize after simulate (its first use)"] - r["optimize, warm"]
        line = f"{py}: optimize's first use compiles for {more:.1f} s more than warm"
        if args.pipeline:
            line += f"; the pipeline's first run {r['pipeline, empty cache'] - r['pipeline, warm']:.1f} s more"
        print(line)


if __name__ == "__main__":
    main()
