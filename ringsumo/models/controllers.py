"""The AV controllers: one registry, each with named parameters, the paper's start values and bounds, and the
compiled functions the kernels call.

A controller maps (gap [m], own speed [m/s], leader speed [m/s], parameters p (P,)) to an acceleration
[m/s^2]; its partials also give (da/dgap, da/dv, da/dvl) and write da/dp into an array. The kernels are not
compiled per controller: every controller, built-in or external, reaches them as two compiled function values
of one signature (:func:`functions`, carried in ringsumo.kernels.Rings as ctrl_a and ctrl_p), so that a new
controller compiles its own two small functions and makes no kernel bigger.

What the rest of the package needs to know of a controller is on its spec, asked rather than branched on by
name: its uniform-flow equilibrium (``equilibria``, ringsumo.linear_stability), whether it is one of the
paper's (``paper``: the pipeline optimises them, ``ringsumo warm`` compiles them), and how its parameters are
read from a file of weights (``load_params``). :data:`CONTROLLERS` is the one registry of the built-ins.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._jit import njit
from ..errors import ConfigError
from . import follower_stopper, linear_cav, mlp, pi_saturation
from ._piecewise import maximum, minimum, re
from .equilibrium import SLOWER, Equilibria
from .idm import PAPER, SUMO, free_term, idm_paper, idm_paper_partials, idm_sumo, idm_sumo_partials

IDM_A_MIN, IDM_A_MAX = -7.0, 3.0  # IDM-as-controller acceleration clamp [m/s^2]
NONE, FS, LINEAR, IDM, PI, MLP, EXTERNAL = 0, 1, 2, 3, 4, 5, 9  # the controllers' codes (ControllerSpec.code)


# The IDM as a controller, one function pair per IDM form (the flavour's), with the humans' delta of the AV's
# vehicle appended to its parameters by the record (ControllerSpec.appends_delta): p = (v0, T, s0, a, b, delta).
@njit
def _clip(raw):
    return minimum(maximum(raw, IDM_A_MIN), IDM_A_MAX)


@njit
def _clip_partials(r, dp):
    raw, dg, dv, dvl, dv0, dT, ds0, da, db = r
    m = 1.0 if (re(raw) > IDM_A_MIN and IDM_A_MAX > re(raw)) else 0.0
    dp[0], dp[1], dp[2], dp[3], dp[4], dp[5] = m * dv0, m * dT, m * ds0, m * da, m * db, 0.0 * dv0
    return _clip(raw), m * dg, m * dv, m * dvl


@njit
def idm_paper_accel(gap, v, vl, p):
    """The IDM of the paper's form with parameters p = (v0, T, s0, a, b, delta), clipped."""
    return _clip(idm_paper(gap, v, vl, p[0], p[1], p[2], p[3], p[4], p[5]))


@njit
def idm_paper_partials_of(gap, v, vl, p, dp):
    return _clip_partials(idm_paper_partials(gap, v, vl, p[0], p[1], p[2], p[3], p[4], p[5]), dp)


@njit
def idm_sumo_accel(gap, v, vl, p):
    """The IDM of SUMO's form with parameters p = (v0, T, s0, a, b, delta), clipped."""
    return _clip(idm_sumo(gap, v, vl, p[0], p[1], p[2], p[3], p[4], free_term(v, p[0], p[5])))


@njit
def idm_sumo_partials_of(gap, v, vl, p, dp):
    free = free_term(v, p[0], p[5])
    return _clip_partials(idm_sumo_partials(gap, v, vl, p[0], p[1], p[2], p[3], p[4], free, p[5]), dp)


def _idm_gaps(p, delta: float, v: float) -> tuple[float, float]:
    """The IDM's equilibrium gap with the AV's parameters (and the humans' delta), for v < v0."""
    v0, T, s0 = p[0], p[1], p[2]
    if v >= v0:
        return SLOWER
    s = (s0 + T * v) / math.sqrt(1.0 - (v / v0) ** delta)
    return s, s


def _idm_top_speed(p) -> float:
    return float(p[0])


IDM_EQUILIBRIA = Equilibria(
    _idm_gaps, "the AV at the IDM's equilibrium gap with its own parameters", top_speed=_idm_top_speed
)


# code -> (accel, partials), or code -> {IDM form: (accel, partials)} where the controller depends on the form
_BUILTIN_FUNCTIONS: dict = {
    FS: (follower_stopper.accel, follower_stopper.partials),
    LINEAR: (linear_cav.accel, linear_cav.partials),
    PI: (pi_saturation.accel, pi_saturation.partials),
    MLP: (mlp.accel, mlp.partials),
    IDM: {PAPER: (idm_paper_accel, idm_paper_partials_of), SUMO: (idm_sumo_accel, idm_sumo_partials_of)},
}


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    description: str
    param_names: tuple[str, ...]
    param_units: tuple[str, ...]
    default_params: tuple[float, ...]  # the paper's "default parameters" (for FS: Table-1 row "FS default")
    x0: tuple[float, ...]  # the optimiser's start
    bounds: tuple[tuple[float, float], ...]  # the optimiser's box
    positive: tuple[str, ...] = ()  # parameters that must be > 0 for the controller to be defined
    code: int = NONE  # the kernels' name for it
    ordered: tuple[tuple[str, str], ...] = ()  # (lo, hi) pairs of parameters that must satisfy lo < hi
    # the record appends the humans' delta of each AV's vehicle to its parameter row (the IDM controller's
    # free-road exponent is the humans', not a tuned parameter)
    appends_delta: bool = False
    # its uniform-flow equilibrium, for the stability analysis (ringsumo.models.equilibrium); None: not defined
    equilibria: Equilibria | None = None
    # one of Keane & Gao's controllers (their Table 1): the pipeline optimises them, ringsumo warm compiles them
    paper: bool = False
    # reads its parameter vector from a file of weights (--params-from an .npz); None: it has no such file
    load_params: Callable[..., np.ndarray] | None = None

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    def per_av(self, av_idx) -> "ControllerSpec":
        """The spec of this controller with its own parameter vector for each AV, AV by AV: names like d1@21
        (d1 of the AV that is vehicle 21), start values and bounds repeated."""
        labels = [int(i) for i in av_idx]

        def tile(values):
            return tuple(v for _ in labels for v in values)

        def named(names):
            return tuple(f"{n}@{i}" for i in labels for n in names)

        return dataclasses.replace(
            self,
            param_names=named(self.param_names),
            param_units=tile(self.param_units),
            default_params=tile(self.default_params),
            x0=tile(self.x0),
            bounds=tile(self.bounds),
            positive=named(self.positive),
            ordered=tuple((f"{lo}@{i}", f"{hi}@{i}") for i in labels for lo, hi in self.ordered),
        )

    def check_params(self, params, field: str = "params") -> np.ndarray:
        p = np.asarray(params, dtype=float)
        if p.ndim not in (1, 2) or p.shape[-1] != self.n_params:
            raise ConfigError(
                field,
                f"controller '{self.name}' takes {self.n_params} parameters "
                f"({', '.join(self.param_names)}), got {p.shape[-1] if p.ndim else 1}",
            )
        if not np.all(np.isfinite(p)):
            raise ConfigError(field, "must be finite numbers")
        for name in self.positive:
            j = self.param_names.index(name)
            if np.any(p[..., j] <= 0):
                raise ConfigError(f"{field}.{name}", f"must be > 0 (got {p[..., j].min():g})")
        for lo, hi in self.ordered:
            i, j = self.param_names.index(lo), self.param_names.index(hi)
            if np.any(p[..., i] >= p[..., j]):
                raise ConfigError(f"{field}.{hi}", f"must be greater than {lo}")
        return p


CONTROLLERS: dict[str, ControllerSpec] = {
    "fs": ControllerSpec(
        "fs",
        "FollowerStopper (Stern et al. 2018)",
        follower_stopper.PARAM_NAMES,
        follower_stopper.PARAM_UNITS,
        default_params=(1.5, 1.0, 0.5, 4.5, 5.25, 6.0, 16.4, 1.0),
        x0=(1.5, 1.0, 0.5, 4.5, 5.25, 6.0, 15.0, 1.0),
        bounds=((0.4, 2), (0.4, 2), (0.4, 2), (3, 7), (3, 7), (3, 7), (15, 22), (0.4, 2)),
        positive=("d1", "d2", "d3", "U", "k"),
        code=FS,
        equilibria=follower_stopper.EQUILIBRIA,
        paper=True,
    ),
    "linear": ControllerSpec(
        "linear",
        "linear connected-AV controller (Ge & Orosz family)",
        linear_cav.PARAM_NAMES,
        linear_cav.PARAM_UNITS,
        default_params=(1.0, 0.6, 16.0, 0.2, 0.4, 30.0, 70.0),
        x0=(1.0, 0.6, 16.0, 0.2, 0.4, 30.0, 70.0),
        bounds=((0.5, 5), (0.4, 0.8), (15, 22), (0.15, 0.4), (0.3, 0.6), (10, 70), (50, 200)),
        code=LINEAR,
        equilibria=linear_cav.EQUILIBRIA,
        paper=True,
    ),
    "idm": ControllerSpec(
        "idm",
        "IDM used as a controller, clipped to [-7, 3] m/s^2",
        ("v0", "T", "s0", "a", "b"),
        ("m/s", "s", "m", "m/s^2", "m/s^2"),
        default_params=(33.33, 1.2, 2.0, 1.1, 1.5),
        x0=(33.33, 1.2, 2.0, 1.1, 1.5),
        bounds=((15, 35), (0.5, 1.8), (1, 3), (0.5, 3), (0.5, 3)),
        positive=("v0", "T", "a", "b"),
        code=IDM,
        appends_delta=True,
        equilibria=IDM_EQUILIBRIA,
        paper=True,
    ),
    "pi": ControllerSpec(
        "pi",
        "PI with saturation (Stern et al. 2018), speed-tracking form",
        pi_saturation.PARAM_NAMES,
        pi_saturation.PARAM_UNITS,
        # Stern et al.'s constants; U the built-in rings' equilibrium speed, k = 1/dt at their 0.25 s step
        default_params=(15.0, 1.0, 7.0, 30.0, 2.0, 4.0, 2.0, 4.0),
        x0=(15.0, 1.0, 7.0, 30.0, 2.0, 4.0, 2.0, 4.0),
        bounds=((8, 22), (0, 3), (2, 15), (16, 60), (0.5, 10), (1, 10), (0.5, 4), (0.4, 4)),
        positive=("U", "gamma", "dxs_min", "t_s", "k"),
        code=PI,
        ordered=(("g_l", "g_u"),),
        equilibria=pi_saturation.EQUILIBRIA,
    ),
    "none": ControllerSpec("none", "no control: the AV drives as a human", (), (), (), (), ()),
}


def mlp_spec(hidden: int) -> ControllerSpec:
    """The ``mlp`` controller with ``hidden`` tanh units (ringsumo.models.mlp): 5 hidden + 1 weights."""
    n = mlp.n_params(hidden)
    start = mlp.start_weights(hidden)
    return ControllerSpec(
        "mlp" if hidden == mlp.DEFAULT_HIDDEN else f"mlp-{hidden}",
        f"neural controller: one hidden layer of {hidden} tanh units, a = {mlp.A_MAX:g} tanh(.) m/s^2",
        mlp.param_names(hidden),
        ("-",) * n,
        default_params=start,
        x0=start,
        bounds=((-5.0, 5.0),) * n,
        code=MLP,
        load_params=mlp.load,
    )


CONTROLLERS["mlp"] = mlp_spec(mlp.DEFAULT_HIDDEN)
PAPER_CONTROLLERS = tuple(name for name, spec in CONTROLLERS.items() if spec.paper)  # fs, linear, idm
MLP_MAX_HIDDEN = 256  # mlp-H: H in [1, MLP_MAX_HIDDEN]


_EXTERNAL: dict[str, tuple] = {}  # name -> (ControllerSpec, ExternalController), loaded once per process


def get_controller(name: str) -> ControllerSpec:
    """A built-in, an installed controller (entry point group ringsumo.controllers) or ``module:attribute``."""
    if name in CONTROLLERS:
        return CONTROLLERS[name]
    if name.startswith("mlp-"):
        h = name[4:]
        if not (h.isdigit() and 1 <= int(h) <= MLP_MAX_HIDDEN):
            raise ConfigError(
                "controller", f"mlp-H takes H hidden units, an integer in [1, {MLP_MAX_HIDDEN}] (got {h!r})"
            )
        return mlp_spec(int(h))
    if name not in _EXTERNAL:
        from . import external

        try:
            ext = external.load_external(name)
        except KeyError:
            more = external.installed()
            raise ConfigError(
                "controller",
                f"must be one of {', '.join(list(CONTROLLERS) + more)}, or module:attribute of an "
                f"ExternalController (got {name!r})",
            ) from None
        except ConfigError:
            raise
        except (ValueError, TypeError) as e:  # importlib on a module name that is none (":x", ".x:y")
            raise ConfigError("controller", f"cannot load {name}: {e}") from None
        spec = ControllerSpec(
            name,
            ext.description,
            ext.param_names,
            ext.param_units,
            ext.default_params,
            ext.x0,
            ext.bounds,
            positive=ext.positive,
            code=EXTERNAL,
            ordered=ext.ordered,
            equilibria=ext.equilibria,
        )
        _EXTERNAL[name] = (spec, ext)
    return _EXTERNAL[name][0]


def with_parameters() -> list[str]:
    """The controllers an optimiser can tune, for messages: the built-ins that have parameters, then the installed
    ones (any ``module:attribute`` of an ExternalController works too)."""
    from . import external

    return [name for name, spec in CONTROLLERS.items() if spec.n_params] + external.installed()


_FUNCTIONS: dict = {}  # (code, form, kind, safety) -> the built-ins' function values, made once per process


def functions(spec: ControllerSpec, form: int, kind: str, safety: bool = False) -> tuple:
    """The (accel, partials) function values the kernels are handed for ``spec`` under the humans' IDM ``form``
    (ringsumo.models.idm.FORMS), compiled for "real" or "complex" numbers (ringsumo.models.external): the
    controller's own, whether built in or external; a no-op pair for ``none`` (whose kernels have no AVs).
    ``safety``: the controller inside the safety layer (ringsumo.models.safety), which reads its three numbers
    after the controller's inputs in each row."""
    from . import external
    from . import safety as layer

    if spec.code == NONE:
        return external.no_external(kind)
    if spec.code == EXTERNAL:
        get_controller(spec.name)
        pair = _EXTERNAL[spec.name][1].compiled(kind)
        if not safety:
            return pair
        # the external's code is not ringsumo's: its safe wrapper is compiled in each process, not cached
        safe = layer.wrap(pair[0].dispatcher, pair[1].dispatcher, spec.n_params, f"{spec.name}_{kind}", cache=False)
        return external.from_dispatchers(safe[0], safe[1], kind)
    key = (spec.code, form, kind, safety)
    if key not in _FUNCTIONS:
        pair = _BUILTIN_FUNCTIONS[spec.code]
        if isinstance(pair, dict):
            pair = pair[form]
        if safety:
            n = spec.n_params + (1 if spec.appends_delta else 0)
            name = spec.name if spec.code != MLP else "mlp"  # mlp-H: one name, its size is the wrapper's n
            pair = layer.wrap(pair[0], pair[1], n, f"{name}_{form}" if spec.appends_delta else name)
        _FUNCTIONS[key] = external.from_dispatchers(pair[0], pair[1], kind)
    return _FUNCTIONS[key]
