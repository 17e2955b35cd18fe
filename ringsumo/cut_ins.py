"""Cut-ins ahead of the AVs: the internal simulator's stand-in for SUMO's lane changes (issue 29, part 2).

On SUMO's rings of several lanes, humans change into the gap an AV keeps ahead of it, and the controllers tuned
on one lane brake hard or collide there. The internal ring has one lane and a fixed number of vehicles, so a
cut-in is a jump of the AV's leader: at a step drawn for the event, the leader moves back to the event's gap
ahead of the AV, at the AV's speed plus the event's difference (ringsumo.kernels.cut_in); where the AV's gap is
already smaller than that, there is no room and nothing happens. Seen from the AV this is a cut-in: its gap
falls at once, and its new leader drives at another speed; the vehicles ahead see a gap open instead of the
cutter's lane's vehicles. The jump is part of the horizon (the adjoint pulls the AV's own partials through
it), so a controller trained with cut-in members learns what a sudden short gap costs.

The events are drawn once per scenario from ``cut_in_seed`` (common random numbers: every evaluation under other
parameters sees the same cut-ins): ``cut_ins`` per AV at distinct steps of the horizon, uniform over it; the
gap lognormal with mean ``cut_in_gap`` and standard deviation ``cut_in_gap_sd``; the speed difference
normal with mean ``cut_in_dv`` and standard deviation ``cut_in_dv_sd``. The defaults are measured from SUMO's
own two-lane ring (examples/cut_in_distribution.py; docs/results/robust-training.md).
"""

from __future__ import annotations

import numpy as np

# The defaults of the scenario's cut_in_* fields: SUMO's own cut-ins ahead of the AVs on the stress stage's
# two-lane ring, pooled over fs, idm, linear and pi tuned on the twin (130 cut-ins, 26 per AV and 1,000 s;
# examples/cut_in_distribution.py, its table in docs/results/robust-training.md), to 0.01
CUT_IN_GAP = 48.21  # [m] mean gap the cutter leaves ahead of the AV (quartiles 22.5, 47.5, 67.9)
CUT_IN_GAP_SD = 29.68  # [m]
CUT_IN_DV = 4.44  # [m/s] mean speed of the cutter over the AV's: faster lanes' cars change in (quartiles 3.5, 4.3, 5.5)
CUT_IN_DV_SD = 1.81  # [m/s]
CUT_INS_PER_AV_PER_S = 0.026  # SUMO's rate there [1/s]: 32 over sumo-twin's horizon of 1,250 s

COLUMNS = ("step", "av_slot", "gap_m", "dv_mps")  # one event a row (ringsumo.kernels.Rings.cut_ins)
NO_EVENTS = np.zeros((0, len(COLUMNS)))


def lognormal(rng: np.random.Generator, mean: float, sd: float, size: int) -> np.ndarray:
    """Draws of the lognormal with this mean and standard deviation (sd = 0: the mean itself)."""
    if sd == 0.0:
        return np.full(size, float(mean))
    s2 = np.log1p((sd / mean) ** 2)
    return rng.lognormal(np.log(mean) - 0.5 * s2, np.sqrt(s2), size)


def draw(count: int, n_av: int, steps: int, gap: float, gap_sd: float, dv: float, dv_sd: float, seed: int):
    """The events (E, 4) of :data:`COLUMNS` for ``count`` cut-ins ahead of each of n_av AVs over a horizon of
    ``steps`` steps, sorted by step; none where there is no AV or no cut-in. At most one event a step (the
    loss's step terms skip the one vehicle a step's cut-in moves), at steps 1 .. steps - 2: the horizon's first
    and last states are the ones the loss and its adjoint start from."""
    total = int(count) * int(n_av)
    if total == 0 or steps < 3:
        return NO_EVENTS.copy()
    rng = np.random.default_rng(int(seed))
    at = np.sort(rng.choice(np.arange(1, steps - 1), size=min(total, steps - 2), replace=False))
    total = at.size
    slot = rng.permutation(np.arange(total) % int(n_av))
    return np.column_stack([at, slot, lognormal(rng, gap, gap_sd, total), rng.normal(dv, dv_sd, total)])


def moved(events: np.ndarray, V, steps: int, av) -> np.ndarray:
    """The vehicle each step's cut-in moved (-1: none, or no room) in recorded speeds V (steps+1, n) or
    (steps+1, B, n): the leader whose speed after the step is exactly the AV's plus the event's difference (the
    kernel's arithmetic, to the bit)."""
    V = np.real(np.asarray(V))
    V3 = V[:, None] if V.ndim == 2 else V
    out = np.full((steps, V3.shape[1]), -1, np.int64)
    n = V3.shape[2]
    for t, q, _, dv in events:
        t, i = int(t), int(av[int(q)])
        j = (i - 1) % n
        u = V3[t + 1, :, i] + dv
        hit = V3[t + 1, :, j] == np.where(u > 0.0, u, 0.0)
        out[t, hit] = j
    return out if V.ndim == 3 else out[:, 0]
