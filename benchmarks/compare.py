"""Two builds of ringsumo side by side: each benchmark run by one, then the other, alternated round by round (the
machine is noisy; alternating spreads its noise over both), and every figure the two print on a line of the
same label put together with its ratio.

    python benchmarks/compare.py --before /venv-old/bin/python:/src-old --after .venv/bin/python:. \\
        --rounds 2 bench_simulator.py bench_gradient.py "bench_envs.py --steps 500" bench_calibration.py

A build is ``PYTHON:SOURCE_TREE[:NUMBA_CACHE_DIR]``: the interpreter whose environment has that build
installed, the tree whose benchmarks/ it runs, and where its numba cache is (warm it first: the benchmarks time
compiled kernels, and a cold one compiles in the first round). Each figure is the best (least disturbed) over
the rounds: the smallest for a time (a label with ms, us or s), the largest for a rate (/s, x);
``after / before`` below 1 is faster for a time.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import tempfile
from pathlib import Path

NUMBER = re.compile(r"-?\d[\d,]*\.?\d*(?:e[-+]?\d+)?")


def run(build: str, bench: str) -> list[str]:
    python, tree, *cache = build.split(":")
    script, *args = shlex.split(bench)
    env = dict(
        os.environ, MPLBACKEND="Agg", RINGSUMO_QUIET_COMPILE="1", **({"NUMBA_CACHE_DIR": cache[0]} if cache else {})
    )
    with tempfile.TemporaryDirectory() as cwd:  # not the tree: its ringsumo/ folder is not what is installed
        out = subprocess.run(
            [python, str(Path(tree).resolve() / "benchmarks" / script), *args],
            cwd=cwd,
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
    return out.stdout.splitlines()


def parse(lines: list[str]) -> dict[str, list[float]]:
    """label (the line with its numbers as #) -> the numbers; a label seen twice gets a counter."""
    found: dict[str, list[float]] = {}
    for line in lines:
        nums = [float(m.replace(",", "")) for m in NUMBER.findall(line)]
        if not nums:
            continue
        label = re.sub(r"\s+", " ", NUMBER.sub("#", line)).strip()  # (numbers of other widths pad otherwise)
        key, k = label, 2
        while key in found:
            key, k = f"{label} ({k})", k + 1
        found[key] = nums
    return found


def kind(label: str) -> str:
    """ "time" (ms, us, us/step, s: the smaller the better), "rate" (steps/s, a speed-up #x: the larger the
    better) or "other" (counts, ratios of mixed columns: the smaller taken)."""
    if re.search(r"\b(ms|us)\b|us/step|\[ms\]|# s\b", label):
        return "time"
    if re.search(r"steps/s|#x", label):
        return "rate"
    return "other"


def best(rounds: list[dict[str, list[float]]], label: str, how: str) -> list[float]:
    rows = [r[label] for r in rounds if label in r and len(r[label]) == len(rounds[0].get(label, r[label]))]
    pick = max if how == "rate" else min
    return [pick(col) for col in zip(*rows, strict=True)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="PYTHON:SOURCE_TREE of the first build")
    ap.add_argument("--after", required=True, help="PYTHON:SOURCE_TREE of the second build")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("benches", nargs="+", help='benchmark scripts of benchmarks/, with their arguments ("x.py --a 1")')
    args = ap.parse_args()
    print("| benchmark | line | before | after | after / before |")
    print("|---|---|---|---|---|")
    for bench in args.benches:
        out: dict[str, list[dict[str, list[float]]]] = {"before": [], "after": []}
        for r in range(args.rounds):
            order = ("before", "after") if r % 2 == 0 else ("after", "before")
            for which in order:
                out[which].append(parse(run(getattr(args, which), bench)))
        for label in out["before"][0]:
            if label not in out["after"][0]:
                continue
            how = kind(label)
            b, a = best(out["before"], label, how), best(out["after"], label, how)
            if len(a) != len(b):
                continue
            for j, (x, y) in enumerate(zip(b, a, strict=True)):
                ratio = f"{y / x:.3f}" if x else "-"
                name = label if len(b) == 1 else f"{label} [#{j + 1}]"
                print(f"| {bench} | {name} | {x:g} | {y:g} | {ratio} ({how}) |", flush=True)


if __name__ == "__main__":
    main()
