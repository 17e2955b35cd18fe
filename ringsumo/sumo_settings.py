"""SUMO-side driver settings: the ``[sumo]`` table of a scenario, read by the SUMO coupling, and by the
internal simulator where it reproduces the drivers it names (Krauss, the IDM with an action step:
Scenario.human_model).

The defaults give the bit-exact twin: SUMO's humans run exactly the IDM step of the ``sumo`` flavours. Every
other value makes SUMO's drivers differ from the model a controller was optimised on, so that a validation
can fail: another car-following model, dawdling, desired speeds that differ, a reaction time, perception
errors, several lanes with lane changes, replications over SUMO's random seed. The internal simulator
reproduces two of these: ``human_model = "krauss"`` with sigma 0, which on the ``sumo`` flavour's ring makes
its humans SUMO's Krauss drivers to the bit (ringsumo.models.krauss, Scenario.human_model; with sigma > 0 they
dawdle by random numbers of their own, seeded by ``seed``, and agree with SUMO's in distribution); and the IDM
with ``action_step_length``, which on the ``sumo-ballistic`` flavour's ring (SUMO runs the ballistic step
whenever an action step is set) makes its humans SUMO's to the bit (ringsumo.models.action_step). The others
it does not (it has one lane and these models); validate says so and still compares the runs.

``HUMAN_MODELS`` is the registry of the car-following models the humans can run in SUMO 1.28. Supported are
the models that take the scenario's human table as they are (accel = a, decel = b, tau = T, minGap = s0, and
delta for the IDM family), so that a setting changes the model and nothing else:

- ``idm``: SUMO's IDM (the twin);
- ``idmm``: Treiber's IDM with memory (SUMO's IDMM: the time headway adapts to the traffic state, adaptFactor
  and adaptTime at SUMO's defaults);
- ``eidm``: the Extended IDM (Salles et al. 2020: reaction time, estimation errors, jerk limits; its own
  parameters at SUMO's defaults). Its three random terms, the errors of its estimates of the leader's speed and
  of the gap and its driving error, are ``eidm_sigma_leader``, ``eidm_sigma_gap`` and ``eidm_sigma_error``, at
  SUMO's defaults (stochastic); with all three 0 it is deterministic (docs/notes/eidm.md);
- ``krauss``: SUMO's default model (Krauss 1998), safe-speed with dawdling ``sigma``.

Not supported: ACC and CACC (automated controllers, not human drivers), W99 / Wiedemann / BKerner /
PWagner2009 / SmartSK / Daniel1 (their parameters have no counterpart in the human table: they would be other
drivers, not the scenario's under another model), KraussPS / KraussOrig1 / KraussX (variants of Krauss that
differ from it only on slopes or in details a ring does not show), Rail and CC.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from .checks import integer
from .errors import ConfigError
from .fields import Field, Rule, check_rules, check_table


@dataclass(frozen=True)
class HumanModel:
    sumo_name: str  # SUMO's carFollowModel attribute
    idm_family: bool  # takes delta and stepping (the IDM's integration sub-steps) from the human table
    uses_sigma: bool  # dawdles by sigma
    estimation_errors: bool  # errs in its estimates and driving by the eidm_sigma_* fields (SUMO's EIDM)


HUMAN_MODELS = {
    "idm": HumanModel("IDM", idm_family=True, uses_sigma=False, estimation_errors=False),
    "idmm": HumanModel("IDMM", idm_family=True, uses_sigma=False, estimation_errors=False),
    "eidm": HumanModel("EIDM", idm_family=True, uses_sigma=False, estimation_errors=True),
    "krauss": HumanModel("Krauss", idm_family=False, uses_sigma=True, estimation_errors=False),
}
LC_MODELS = ("LC2013", "SL2015")  # SUMO's lane-change models for a multi-lane ring
MAX_LANES = 4
SPEED_FACTOR_CUTOFF = (0.2, 2.0)  # SUMO's default truncation of the speed-factor distribution normc(1, dev, lo, hi)
SUMO_DEFAULT_SEED = 23423  # SUMO's own default --seed: a scenario without [sumo] runs what plain sumo runs
MAX_SEEDS = 10_000  # replications a count may ask for (each a SUMO run of the scenario per controller)
SL2015_LATERAL_RESOLUTION = 0.8  # [m] sublane width SL2015 needs (without --lateral-resolution it is LC2013)


@dataclass(frozen=True)
class SumoSettings:
    """How SUMO drives the humans (and the AVs' lanes). The defaults are the twin of the ``sumo`` flavours."""

    human_model: str = "idm"  # car-following model of the humans in SUMO: one of HUMAN_MODELS
    sigma: float = 0.0  # driver imperfection (Krauss dawdling) [-], in [0, 1]; krauss only
    speed_dev: float = 0.0  # std of each human's desired-speed factor, drawn by SUMO from normc(1, dev, 0.2, 2) [-]
    action_step_length: float | None = None  # reaction time [s], a multiple of dt; None: every step (dt)
    # EIDM's random terms (eidm only; SUMO's defaults): its estimate of the leader's speed is off by gap x
    # sigmaleader x w_speed, its gap estimate by the factor exp(sigmagap x w_gap), and a driving error of
    # sigmaerror x w_error scales its acceleration (each w a Wiener process SUMO draws); all 0: deterministic
    eidm_sigma_leader: float = 0.02  # sigmaleader [1/s]
    eidm_sigma_gap: float = 0.1  # sigmagap [-]
    eidm_sigma_error: float = 0.04  # sigmaerror [-]
    # SUMO's driver-state device on every human: perception errors of gap and speed difference, an
    # Ornstein-Uhlenbeck error process whose size grows as the awareness falls (SUMO's defaults beside)
    driver_state: bool = False
    driver_awareness: float = 0.5  # initialAwareness [-], in [0.1, 1]; 1 means no error (SUMO's default is 1)
    driver_error_time_scale: float = 100.0  # errorTimeScaleCoefficient [s] (SUMO: 100)
    driver_error_noise: float = 0.2  # errorNoiseIntensityCoefficient [-] (SUMO: 0.2)
    driver_speed_difference_error: float = 0.15  # speedDifferenceErrorCoefficient [-] (SUMO: 0.15)
    driver_headway_error: float = 0.75  # headwayErrorCoefficient [-] (SUMO: 0.75)
    lanes: int = 1  # lanes of the SUMO ring; with 2 or more, vehicle i starts on lane i mod lanes
    lc_model: str = "LC2013"  # lane-change model with lanes > 1: one of LC_MODELS
    av_lane_change: bool = False  # may the AVs change lanes (by lc_model)? by default they keep theirs
    seed: int = SUMO_DEFAULT_SEED  # SUMO's random seed (--seed)
    seeds: tuple[int, ...] = ()  # replications: validate runs SUMO once per seed (validate --seeds N: 0 .. N-1)

    def __post_init__(self):
        _validate(self)

    @property
    def model(self) -> HumanModel:
        return HUMAN_MODELS[self.human_model]

    @property
    def is_twin(self) -> bool:
        """SUMO's humans are the internal IDM to the bit: only the seed (and the replications) may differ."""
        return dataclasses.replace(self, seed=SUMO_DEFAULT_SEED, seeds=()) == SumoSettings()

    @property
    def stochastic(self) -> bool:
        """Whether SUMO draws random numbers in these settings: only then do different seeds differ."""
        return (
            (self.model.uses_sigma and self.sigma > 0)
            or (self.model.estimation_errors and self.eidm_noisy)
            or self.speed_dev > 0
            or self.driver_state
        )

    @property
    def eidm_noisy(self) -> bool:
        """Whether any of EIDM's random terms is on (what SUMO's EIDM draws random numbers for)."""
        return self.eidm_sigma_leader > 0 or self.eidm_sigma_gap > 0 or self.eidm_sigma_error > 0

    def differences(self) -> list[str]:
        """The settings that differ from the twin's, as KEY=VALUE (seed and seeds left out)."""
        base = SumoSettings()
        return [
            f"{f.name}={getattr(self, f.name)!r}"
            for f in dataclasses.fields(self)
            if f.name not in ("seed", "seeds") and getattr(self, f.name) != getattr(base, f.name)
        ]

    def label(self) -> str:
        """A short name for tables: 'twin' or the differences."""
        return "twin" if self.is_twin else ", ".join(d.replace("'", "") for d in self.differences())


_SEED = Field("", int, "a SUMO random seed", lower=0, upper=2**31, upper_open=True)
# The [sumo] table, field by field (ringsumo.fields): what _validate walks and the reference prints
SUMO_FIELDS = (
    Field("human_model", str, "car-following model of the humans in SUMO", "idm", choices=tuple(HUMAN_MODELS)),
    Field("sigma", float, "driver imperfection (Krauss dawdling); krauss only", 0.0, "-", 0.0, 1.0),
    Field(
        "speed_dev",
        float,
        "std of each human's desired-speed factor, drawn by SUMO from normc(1, dev, 0.2, 2)",
        0.0,
        "-",
        0.0,
        0.5,
    ),
    Field(
        "action_step_length",
        float,
        "reaction time, a multiple of dt; none: every step (dt). SUMO then runs the ballistic step; with the IDM "
        "the sumo-ballistic flavour's humans are SUMO's to the bit",
        None,
        "s",
        lower=0.0,
        lower_open=True,
        optional=True,
    ),
    Field(
        "eidm_sigma_leader",
        float,
        "EIDM's error of its estimate of the leader's speed, gap x sigmaleader x a Wiener process (SUMO's "
        "sigmaleader); eidm only; 0 with the other two: EIDM is deterministic",
        0.02,
        "1/s",
        0.0,
    ),
    Field(
        "eidm_sigma_gap",
        float,
        "EIDM's error of its gap estimate, the factor exp(sigmagap x a Wiener process) (SUMO's sigmagap); eidm only",
        0.1,
        "-",
        0.0,
    ),
    Field(
        "eidm_sigma_error",
        float,
        "EIDM's driving error, sigmaerror x a Wiener process scaling its acceleration (SUMO's sigmaerror); eidm only",
        0.04,
        "-",
        0.0,
    ),
    Field(
        "driver_state",
        bool,
        "SUMO's driver-state device on every human: perception errors of gap and speed difference, an "
        "Ornstein-Uhlenbeck error process whose size grows as the awareness falls",
        False,
    ),
    Field("driver_awareness", float, "initialAwareness; 1 means no error (SUMO's default is 1)", 0.5, "-", 0.1, 1.0),
    Field("driver_error_time_scale", float, "errorTimeScaleCoefficient (SUMO: 100)", 100.0, "s", 0.0),
    Field("driver_error_noise", float, "errorNoiseIntensityCoefficient (SUMO: 0.2)", 0.2, "-", 0.0),
    Field("driver_speed_difference_error", float, "speedDifferenceErrorCoefficient (SUMO: 0.15)", 0.15, "-", 0.0),
    Field("driver_headway_error", float, "headwayErrorCoefficient (SUMO: 0.75)", 0.75, "-", 0.0),
    Field(
        "lanes",
        int,
        "lanes of the SUMO ring; with 2 or more, vehicle i starts on lane i mod lanes",
        1,
        "-",
        1,
        MAX_LANES,
    ),
    Field("lc_model", str, "lane-change model with lanes > 1", "LC2013", choices=LC_MODELS),
    Field("av_lane_change", bool, "may the AVs change lanes (by lc_model)? by default they keep theirs", False),
    Field("seed", int, "SUMO's random seed (--seed)", SUMO_DEFAULT_SEED, "-", 0, 2**31, upper_open=True),
    Field(
        "seeds",
        tuple,
        "replications: validate runs SUMO once per seed (a count N: the seeds 0 .. N-1)",
        (),
        items=_SEED,
        unique=True,
    ),
)


def _sigma_applies(s: SumoSettings, need) -> None:
    need(
        s.sigma == 0 or HUMAN_MODELS[s.human_model].uses_sigma,
        "sigma",
        f"applies to {', '.join(k for k, m in HUMAN_MODELS.items() if m.uses_sigma)} only "
        f"({s.human_model} does not dawdle); leave it 0",
    )


_EIDM_SIGMAS = ("eidm_sigma_leader", "eidm_sigma_gap", "eidm_sigma_error")


def _eidm_sigmas_apply(s: SumoSettings, need) -> None:
    for k in _EIDM_SIGMAS:
        default = getattr(SumoSettings, k)
        need(
            getattr(s, k) == default or HUMAN_MODELS[s.human_model].estimation_errors,
            k,
            f"applies to {', '.join(m for m, h in HUMAN_MODELS.items() if h.estimation_errors)} only "
            f"({s.human_model} has no such term); leave it at {default}",
        )


# what a field of SUMO_FIELDS cannot say alone; what needs the scenario (dt, the geometry) is the scenario's rule
SUMO_RULES = (
    Rule(("sigma",), "0 unless human_model dawdles (krauss)", _sigma_applies),
    Rule(_EIDM_SIGMAS, "SUMO's defaults unless human_model is eidm", _eidm_sigmas_apply),
)
FIELDS = {f.name for f in SUMO_FIELDS}


def _validate(s: SumoSettings) -> None:
    check_table(s, SUMO_FIELDS, "scenario.sumo.")
    check_rules(s, SUMO_RULES, "scenario.sumo.")


def settings_from_dict(d, base: SumoSettings | None = None) -> SumoSettings:
    """The ``[sumo]`` table (or ``--set sumo.KEY=VALUE``), over ``base`` (the defaults unless given)."""
    if isinstance(d, SumoSettings):
        return d
    if not isinstance(d, dict):
        raise ConfigError("scenario.sumo", f"must be a table of SUMO settings (got {d!r})")
    unknown = sorted(set(d) - FIELDS)
    if unknown:
        raise ConfigError(f"scenario.sumo.{unknown[0]}", f"unknown field; allowed: {', '.join(sorted(FIELDS))}")
    d = dict(d)
    for k in (
        "sigma",
        "speed_dev",
        "action_step_length",
        *_EIDM_SIGMAS,
        "driver_awareness",
        "driver_error_time_scale",
        "driver_error_noise",
        "driver_speed_difference_error",
        "driver_headway_error",
    ):
        if k in d and d[k] is not None:
            v = d[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"scenario.sumo.{k}", f"must be a number (got {v!r})")
            d[k] = float(v)
    if "seeds" in d:
        v = d["seeds"]
        if integer(v):  # seeds = N: the seeds 0 .. N-1
            if not 1 <= v <= MAX_SEEDS:
                raise ConfigError("scenario.sumo.seeds", f"must be a count in [1, {MAX_SEEDS}] (got {v!r})")
            v = list(range(v))
        if not isinstance(v, (list, tuple)) or not v:
            raise ConfigError("scenario.sumo.seeds", f"must be a count >= 1 or a non-empty list of seeds (got {v!r})")
        d["seeds"] = tuple(v)
    return dataclasses.replace(base or SumoSettings(), **d)


def to_toml_lines(s: SumoSettings) -> list[str]:
    """The ``[sumo]`` table of a scenario file (only the fields that differ from the defaults)."""
    base = SumoSettings()
    rows = []
    for f in dataclasses.fields(s):
        v = getattr(s, f.name)
        if v == getattr(base, f.name) or v is None:
            continue
        if isinstance(v, bool):
            text = "true" if v else "false"
        elif isinstance(v, str):
            text = f'"{v}"'
        elif isinstance(v, tuple):
            text = "[" + ", ".join(str(x) for x in v) + "]"
        else:
            text = repr(v)
        rows.append(f"{f.name} = {text}")
    return ["", "[sumo]", *rows] if rows else []
