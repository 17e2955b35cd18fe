"""Cross-simulator validation: the same scenario, initial state, AV and controller in the internal simulator and
in SUMO, compared state by state over warm-up and horizon."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..dynamics import FLAVOURS
from ..errors import SimulationError
from ..metrics import Energy, energy, summarize, sumo_energy
from ..metrics import collisions as metrics_collisions
from ..ring import Horizon, RingSystem, place_avs, resolve_params, run, warmup_rollout
from ..scenario import Scenario
from .runner import SumoRing, sumo_version

# the flavours that reproduce SUMO's step (forward Euler does not), from their registry
MATCHING_FLAVOURS = tuple(name for name, flavour in FLAVOURS.items() if flavour.MATCHES_SUMO)
AGREEMENT_TOL = 1e-6  # [m] and [m/s]: what "the same trajectories" means for the sumo flavours


def internal_full_run(sc: Scenario, controller: str, params):
    """Warm-up and horizon recorded in full, exactly as the internal simulator runs them (without the scenario's
    cut-ins, ringsumo.cut_ins: SUMO has its own lane changes, and this run is what SUMO's is compared with)."""
    Xw, Vw, memory = warmup_rollout(sc, record=True, memory=True)  # (what EIDM humans remember at its end)
    av_idx = place_avs(sc, Vw[-1])
    system = RingSystem.from_scenario(sc, controller, av_idx)
    v_prev = Vw[-2] if len(Vw) > 1 else None  # (humans with an action step hold accelerations from it)
    h = Horizon(system, Xw[-1], Vw[-1], sc.horizon_steps, t0=sc.warmup_steps, v_prev=v_prev, memory=memory)
    Xh, Vh = h.rollout(params)
    return np.concatenate([Xw, Xh[1:]]), np.concatenate([Vw, Vh[1:]]), av_idx, system


def ring_difference(a, b, L):
    """a - b for positions on a ring of length L, in [-L/2, L/2): the simulators unwrap differently. (On a road
    of length L the difference is far below L/2 and comes out as it is.)"""
    return np.mod(a - b + 0.5 * L, L) - 0.5 * L


@dataclass
class ValidationTrajectories:
    """The whole runs (warm-up and horizon) in ring (road) coordinates, for the figures and trajectory files: each
    of ``internal`` and ``sumo`` is (positions [m], speeds [m/s], gaps [m]), shape (steps+1, n) each."""

    internal: tuple[np.ndarray, np.ndarray, np.ndarray]
    sumo: tuple[np.ndarray, np.ndarray, np.ndarray]
    av_idx: np.ndarray  # the internal run's AVs
    sumo_av_idx: np.ndarray  # SUMO's (placed on SUMO's own state where its drivers are not the twin)
    # what the figure needs of the scenario (ringsumo.plots.validation_figure): the horizon starts at state
    # warmup_steps
    ring_length: float  # [m]
    dt: float  # [s]
    warmup_steps: int
    position_label: str


@dataclass
class ValidationResult:
    """Both simulators from the same state, compared (docs/results.md, "validate", documents every field).

    Two verdicts, each once: ``safe`` (no collision, teleport or lost vehicle in SUMO, and SUMO's leader gap
    checked against its positions) and ``agree`` (the trajectories agree within ``agreement_tol``, judged only
    where the flavour is meant to reproduce SUMO and SUMO's drivers are the twin; None otherwise, and
    ``agreement_not_expected_because`` says why). Where SUMO failed before it produced a run, the fields of
    the comparison are None and ``failures`` says why. ``to_json()`` is what results.json holds."""

    scenario: str
    controller: str
    failures: list[str]
    flavour: str | None = None
    params: list[float] = field(default_factory=list)
    av_indices: list[int] = field(default_factory=list)
    sumo_av_indices: list[int] = field(default_factory=list)
    sumo_settings: str | None = None
    sumo_seed: int | None = None
    sumo_version: str | None = None
    internal: dict | None = None  # ringsumo.metrics.summarize of the horizon (and "platoon" on a road)
    sumo: dict | None = None
    sumo_warmup: dict | None = None
    max_position_diff_m: float | None = None
    max_speed_diff_mps: float | None = None
    max_position_diff_horizon_m: float | None = None
    max_speed_diff_horizon_mps: float | None = None
    first_divergence_step: int | None = None
    trajectories_agree: bool | None = None
    agreement_tol: float = AGREEMENT_TOL
    collisions: int | None = None
    sumo_reported_collisions: int | None = None
    teleports: int | None = None
    leader_gap_check_max_diff_m: float | None = None
    energy: dict | None = None  # both simulators' fuel and CO2 over the horizon (energy_comparison, issue 23)
    safety: dict | None = None  # the safety layer's numbers and how often it capped the AVs (None: no layer)
    sumo_wall_s: float | None = None
    sumo_us_per_step: float | None = None
    reader: str | None = None
    internal_wall_s: float | None = None
    steps: int | None = None
    agree: bool | None = None
    agreement_not_expected_because: str | None = None
    trajectories: ValidationTrajectories | None = field(default=None, repr=False)  # not in results.json
    replication: Any = None  # ringsumo.sumo.replicate.Replication: SUMO over seeds, paired (validate --seeds)

    @property
    def safe(self) -> bool:
        return not self.failures

    @property
    def compared(self) -> bool:
        """Both simulators ran (False: SUMO failed first; ``failures`` says why)."""
        return self.internal is not None and self.sumo is not None

    def table_md(self) -> str:
        md = table_md(self)
        if self.replication is not None:
            from .replicate import table_md as seeds_md

            rep = self.replication
            how = (
                " (deterministic: SUMO draws no random number in these settings, one run stands for every seed)"
                if rep.deterministic
                else ""
            )
            md += f"\n\nSUMO over {len(rep.seeds)} seed(s), paired with no control{how}:\n\n{seeds_md(rep)}"
        return md

    def plot(self):
        """The horizon in both simulators side by side, with SUMO minus internal below (the figure ``ringsumo
        validate`` writes, spacetime_internal_vs_sumo.png): a matplotlib Figure. Needs the trajectories
        (ValueError where there are none: SUMO failed first, or the result was read back from results.json)."""
        from ..plots import validation_figure

        return validation_figure(self)

    def to_frame(self):
        """The comparison table as a pandas DataFrame (the "pandas" extra): one row per quantity (the index,
        named ``quantity``, as the table of results.json words it), columns ``internal`` and ``sumo`` (NaN
        where a simulator has no such number). ValueError where SUMO failed before it produced a run."""
        from ..frames import pandas

        if not self.compared:
            raise ValueError(f"no comparison: {'; '.join(self.failures)}")
        rows = comparison(self)
        return pandas().DataFrame(
            {"internal": [r[1] for r in rows], "sumo": [r[2] for r in rows]},
            index=pandas().Index([r[0] for r in rows], name="quantity"),
            dtype=float,
        )

    def to_json(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("trajectories", "replication")}
        out["safe"] = self.safe
        if self.replication is not None:
            out["replications"] = self.replication.to_json()
        out["table_md"] = self.table_md()
        return out

    @classmethod
    def from_json(cls, d: dict) -> ValidationResult:
        """A results.json read back. Files written before the one verdict say ``passed`` where they now say
        ``safe`` (the same verdict): read either; ``replications`` stay in the file (their runs are not kept)."""
        names = {f.name for f in fields(cls)} - {"trajectories", "replication"}
        kept = {k: v for k, v in d.items() if k in names}
        if "failures" not in kept:
            kept["failures"] = [] if d.get("safe", d.get("passed")) else ["unsafe (no reason recorded)"]
        return cls(**kept)


def _failures(collisions: int, sr) -> list[str]:
    """What makes a SUMO run unsafe or untrustworthy: collisions, teleports, a leader gap unlike the positions."""
    failures = []
    if collisions:
        failures.append(f"{collisions} collision(s) in SUMO")
    if sr.teleports:
        failures.append(f"{sr.teleports} teleport(s) in SUMO")
    if sr.leader_gap_max_diff_m > 1e-6:
        failures.append(f"SUMO's leader gap differs from the positions by {sr.leader_gap_max_diff_m:.3g} m")
    return failures


def _why_no_agreement(sc: Scenario) -> str:
    """Why the two simulators are not expected to agree to the bit on this scenario."""
    if sc.flavour not in MATCHING_FLAVOURS:
        return "forward Euler is not SUMO's step"
    return f"SUMO's drivers are not the internal IDM ({sc.sumo.label()})"


def validate(
    sc: Scenario,
    controller: str,
    params,
    files_dir: Path,
    reader: str = "getters",
    sumo_options=(),
) -> ValidationResult:
    """Run both simulators and compare them. ``sumo_options``: more options for the SUMO run (an --fcd-output)."""
    params = resolve_params(sc, controller, params)
    t0 = time.perf_counter()
    X, V, av_idx, system = internal_full_run(sc, controller, params)
    internal_wall = time.perf_counter() - t0
    twin = sc.twin  # SUMO drives its humans as the internal simulator does (IDM, or Krauss with sigma 0)
    try:
        with SumoRing(sc, files_dir, reader, sumo_options, energy=True) as ring:  # its energy block: SUMO's fuel
            # SUMO's own drivers (not the twin) form their own jam: the AVs are placed on SUMO's state
            sr = ring.run(system, params, av_idx if twin else None, sc.warmup_steps, sc.horizon_steps)
    except SimulationError as e:
        return ValidationResult(sc.name, controller, [str(e)], flavour=sc.flavour, params=[float(p) for p in params])
    w = sc.warmup_steps
    G = system.gaps(X)
    Xr = system.ring_positions(X)
    Sr = sc.geo.sumo_positions(sc, sr.x, sr.ring_coordinates)
    internal = summarize(V[w:], G[w:], sc.flow_length, sc.n_vehicles) | sc.geo.extra_metrics(V[w:], G[w:])
    sumo = summarize(sr.v[w:], sr.gaps[w:], sc.flow_length, sc.n_vehicles) | sc.geo.extra_metrics(sr.v[w:], sr.gaps[w:])
    e_internal, e_sumo, e_base = _energies(sc, controller, V[w:], sr, av_idx, system.has_controller)
    warm_gaps = sr.gaps[:w]  # state w belongs to the horizon
    warm_collisions = metrics_collisions(warm_gaps) if w else {"count": 0, "first": []}
    dx = np.abs(ring_difference(Sr, Xr, sc.length))
    dv = np.abs(sr.v - V)
    # the first step at which the two runs part by more than the tolerance, if they do
    apart = np.flatnonzero((dx.max(axis=1) > AGREEMENT_TOL) | (dv.max(axis=1) > AGREEMENT_TOL))
    # SUMO's own count, or the overlaps seen in its positions if SUMO missed any
    collisions = max(sr.collisions, sumo["collisions"]["count"] + warm_collisions["count"])
    failures = _failures(collisions, sr)
    agree = bool(not apart.size) if (sc.flavour in MATCHING_FLAVOURS and twin) else None
    sumo_av = sr.av_idx if sr.av_idx is not None else av_idx
    return ValidationResult(
        scenario=sc.name,
        controller=controller,
        failures=failures,
        flavour=sc.flavour,
        params=[float(p) for p in params],
        av_indices=[int(i) for i in av_idx],
        sumo_av_indices=[int(i) for i in sr.av_idx] if sr.av_idx is not None else [],
        sumo_settings=sc.sumo.label(),
        sumo_seed=sc.sumo.seed,
        sumo_version=".".join(map(str, sumo_version())),
        internal=internal,
        sumo=sumo,
        sumo_warmup={"min_gap": float(warm_gaps.min()) if w else None, "collisions": warm_collisions},
        max_position_diff_m=float(dx.max()),
        max_speed_diff_mps=float(dv.max()),
        max_position_diff_horizon_m=float(dx[w:].max()),
        max_speed_diff_horizon_mps=float(dv[w:].max()),
        first_divergence_step=int(apart[0]) if apart.size else None,
        trajectories_agree=bool(not apart.size),
        collisions=collisions,
        sumo_reported_collisions=sr.collisions,
        teleports=sr.teleports,
        leader_gap_check_max_diff_m=sr.leader_gap_max_diff_m,
        energy=energy_comparison(e_internal, e_sumo, e_base),
        safety=_safety(sc, controller, params, system, G[w:], V[w:], sr, sumo_av, w),
        sumo_wall_s=sr.wall_s,
        sumo_us_per_step=sr.step_us,
        reader=reader,
        internal_wall_s=internal_wall,
        steps=sc.warmup_steps + sc.horizon_steps,
        agree=agree,
        agreement_not_expected_because=None if agree is not None else _why_no_agreement(sc),
        trajectories=ValidationTrajectories(
            (Xr, V, G), (Sr, sr.v, sr.gaps), av_idx, sumo_av, sc.length, sc.dt, w, sc.geo.position_label
        ),
    )


def _safety(sc: Scenario, controller: str, params, system: RingSystem, G, V, sr, sumo_av, w: int) -> dict | None:
    """The safety layer's numbers and the share of the AVs' horizon steps it capped, in each simulator."""
    if system.safety is None or not system.has_controller:
        return None
    same = np.array_equal(np.asarray(sumo_av), system.av_idx)
    in_sumo = system if same else RingSystem.from_scenario(sc, controller, sumo_av)
    b, s, tau = system.safety
    return {
        "decel_mps2": b,
        "gap_m": s,
        "tau_s": tau,
        "binds_internal": system.safety_binds(G, V, params),
        "binds_sumo": in_sumo.safety_binds(sr.gaps[w:], sr.v[w:], params, None if sr.leader is None else sr.leader[w:]),
    }


def _energies(sc: Scenario, controller: str, V, sr, av_idx, controlled: bool):
    """The horizon's energy in the internal simulator (from its speeds V), in SUMO (SUMO's own per-step values),
    and the internal run without control (for the saving; SUMO's is the pipeline's, from its none row)."""
    e_internal = energy(V, sc.dt, sc.emission_class, av_idx if controlled else ())
    sumo_av = (sr.av_idx if sr.av_idx is not None else av_idx) if controlled else ()
    w = sc.warmup_steps
    e_sumo = sumo_energy(sr.fuel_rate[w:], sr.co2_rate[w:], sr.v[w:], sc.dt, sc.emission_class, sumo_av)
    e_base = energy(run(sc, "none").v, sc.dt, sc.emission_class) if controlled and controller != "none" else None
    return e_internal, e_sumo, e_base


def energy_comparison(internal: Energy, sumo: Energy, baseline: Energy | None) -> dict:
    """validate's ``energy``: both simulators' energy, and how far apart each vehicle's fuel and CO2 are."""
    df = np.abs(internal.fuel_g - sumo.fuel_g)
    dc = np.abs(internal.co2_g - sumo.co2_g)
    return {
        "internal": internal.to_dict(baseline),
        "sumo": sumo.to_dict(),
        "fuel_max_abs_diff_g": float(df.max()),
        "fuel_max_rel_diff": float((df / np.abs(sumo.fuel_g)).max()),
        "co2_max_abs_diff_g": float(dc.max()),
        "co2_max_rel_diff": float((dc / np.abs(sumo.co2_g)).max()),
        "fuel_equal_vehicles": int((df == 0).sum()),
    }


def comparison(res: ValidationResult) -> list[tuple[str, float | int | None, float | int | None, str]]:
    """The quantities both simulators are compared on: (quantity, internal, SUMO, format); None where a
    simulator has no such number (the internal one never teleports). The table of results.json
    (:func:`table_md`) and ``ValidationResult.to_frame()`` are both made of these rows."""
    i, s = res.internal, res.sumo
    assert i is not None and s is not None
    assert res.energy is not None  # (set wherever both simulators ran)
    ei, es = res.energy["internal"], res.energy["sumo"]
    rows: list[tuple[str, float | int | None, float | int | None, str]] = [
        ("mean speed [m/s]", i["mean_speed"], s["mean_speed"], ".4f"),
        ("flow [veh/h]", i["flow_veh_per_h"], s["flow_veh_per_h"], ".1f"),
        ("min gap [m]", i["min_gap"], s["min_gap"], ".3f"),
        ("speed std [m/s]", i["speed_std"], s["speed_std"], ".4f"),
        ("fuel [l/100 km]", ei["fuel_l_per_100km"]["all"], es["fuel_l_per_100km"]["all"], ".4f"),
        ("CO2 [g/km]", ei["co2_g_per_km"]["all"], es["co2_g_per_km"]["all"], ".2f"),
        ("collisions", i["collisions"]["count"], res.collisions, "d"),
        ("teleports", None, res.teleports, "d"),
    ]
    if res.safety is not None:  # the layer's share of the AVs' steps: how much of the driving was the cap's
        sf = res.safety
        rows.append(("safety layer capped [% of AV steps]", 100 * sf["binds_internal"], 100 * sf["binds_sumo"], ".1f"))
    return rows


def table_md(res: ValidationResult) -> str:
    if not res.compared:
        return f"validation of {res.controller} on {res.scenario} failed: {'; '.join(res.failures)}"

    def cell(x, fmt):
        return "-" if x is None else format(x, fmt)

    rows = ["| quantity | internal | SUMO |", "|---|---|---|"]
    rows += [f"| {q} | {cell(a, fmt)} | {cell(b, fmt)} |" for q, a, b, fmt in comparison(res)]
    rows.append("")
    rows.append(summary_line(res))
    return "\n".join(rows)


def summary_line(res: ValidationResult) -> str:
    """The verdicts in words: safe or not, and whether the two simulators agree (or were not meant to)."""
    diff = (
        f"max position difference {res.max_position_diff_m:.3g} m, max speed difference "
        f"{res.max_speed_diff_mps:.3g} m/s over {res.steps} steps (flavour {res.flavour})"
    )
    safe = "safe: no collision, teleport or lost vehicle" if res.safe else "UNSAFE: " + "; ".join(res.failures)
    if res.agree is None:
        agree = f"agreement not expected ({res.agreement_not_expected_because})"
    else:
        agree = (
            f"the simulators agree (within {res.agreement_tol:g})"
            if res.agree
            else f"the simulators DISAGREE (beyond {res.agreement_tol:g}, first at step {res.first_divergence_step})"
        )
    return f"{diff}; {safe}; {agree}"
