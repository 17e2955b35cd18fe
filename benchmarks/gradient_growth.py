"""How the exact gradient grows with the horizon: |dF/dp| against the horizon length, at each controller's
start and at random points of its box, on `paper` and `sumo-twin`, with a fitted exponential growth rate.
Writes docs/gradient_growth.png and prints the table of docs/gradient_growth.md.

    python benchmarks/gradient_growth.py [--out docs/gradient_growth.png]

The norm is taken in the unit box the optimisers work in (each parameter scaled by its range), per state of
the horizon (F grows linearly with the horizon by itself), so what is left is the sensitivity's growth.
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ringsumo.models.controllers import CONTROLLERS  # noqa: E402
from ringsumo.optimizer.adjoint import loss_and_grad  # noqa: E402
from ringsumo.ring import horizon_problem  # noqa: E402
from ringsumo.scenario import BUILTINS  # noqa: E402

HORIZONS = (250, 500, 1000, 2000, 3000, 4000, 5000)
RANDOM_POINTS = 6


def growth(name, c, p, span):
    """Norms per state at each horizon, and the fitted rate [1/s] of log-norm over the horizon in seconds."""
    norms = []
    for N in HORIZONS:
        problem = horizon_problem(BUILTINS[name].replace(horizon_steps=N), c)
        r = loss_and_grad(problem, p)
        norms.append(np.linalg.norm(r.grad * span) / (N + 1) if r.grad_finite else np.inf)
    norms = np.array(norms)
    t = np.array(HORIZONS) * BUILTINS[name].dt
    ok = np.isfinite(norms) & (norms > 0)
    rate = np.polyfit(t[ok], np.log(norms[ok]), 1)[0] if ok.sum() >= 2 else np.nan
    return t, norms, rate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "gradient_growth.png"))
    a = ap.parse_args()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    print(
        "| scenario | controller | at x0: per state, 250 -> 5,000 steps | rate at x0 [1/s] | "
        f"{RANDOM_POINTS} random points: median rate, max rate [1/s] | overflowed |"
    )
    print("|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for ax, name in zip(axes, ("paper", "sumo-twin"), strict=True):
        for c, colour in zip(("fs", "linear", "idm"), ("tab:blue", "tab:orange", "tab:green"), strict=True):
            spec = CONTROLLERS[c]
            lo, hi = np.array(spec.bounds).T
            t, norms, rate = growth(name, c, np.array(spec.x0), hi - lo)
            ax.semilogy(t, norms, "o-", color=colour, label=f"{c} at x0 ({rate:+.4f} /s)")
            rates, overflow = [], 0
            for _ in range(RANDOM_POINTS):
                t, nr, rr = growth(name, c, lo + (hi - lo) * rng.random(lo.size), hi - lo)
                ax.semilogy(t, np.where(np.isfinite(nr), nr, np.nan), "-", color=colour, lw=0.6, alpha=0.6)
                rates.append(rr)
                overflow += int(not np.all(np.isfinite(nr)))
            print(
                f"| {name} | {c} | {norms[0]:.3g} -> {norms[-1]:.3g} | {rate:+.4f} | "
                f"{np.nanmedian(rates):+.4f}, {np.nanmax(rates):+.4f} | {overflow} of {RANDOM_POINTS} |"
            )
        ax.set_xlabel("horizon [s]")
        ax.set_title(f"{name}: |dF/dp| per state (unit box); thin: random points", fontsize=10)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("gradient norm per state")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
