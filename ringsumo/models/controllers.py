"""The AV controllers: one registry, each with named parameters, the paper's start values and bounds, and the
compiled dispatch the kernels call (a code without a branch raises: it must not run another controller).

A controller maps (gap [m], own speed [m/s], leader speed [m/s], parameters p (P,)) to an acceleration
[m/s^2]; ``partials`` also gives (da/dgap, da/dv, da/dvl) and writes da/dp into an array. The kernels call
:func:`accel` / :func:`partials` with the controller's integer code (``ControllerSpec.code``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .._jit import njit
from ..errors import ConfigError
from . import follower_stopper, linear_cav, mlp, pi_saturation
from ._piecewise import maximum, minimum, re
from .idm import idm, idm_partials

IDM_A_MIN, IDM_A_MAX = -7.0, 3.0  # IDM-as-controller acceleration clamp [m/s^2]
NONE, FS, LINEAR, IDM, PI, MLP, EXTERNAL = 0, 1, 2, 3, 4, 5, 9  # controller codes, as the kernels know them


@njit
def idm_controller_accel(form, delta, gap, v, vl, p):
    """The IDM (the flavour's form, the humans' delta) with parameters p = (v0, T, s0, a, b), clipped."""
    raw = idm(form, gap, v, vl, p[0], p[1], p[2], p[3], p[4], delta)
    return minimum(maximum(raw, IDM_A_MIN), IDM_A_MAX)


@njit
def idm_controller_partials(form, delta, gap, v, vl, p, dp):
    raw, dg, dv, dvl, dv0, dT, ds0, da, db = idm_partials(form, gap, v, vl, p[0], p[1], p[2], p[3], p[4], delta)
    m = 1.0 if (re(raw) > IDM_A_MIN and IDM_A_MAX > re(raw)) else 0.0
    dp[0], dp[1], dp[2], dp[3], dp[4] = m * dv0, m * dT, m * ds0, m * da, m * db
    return minimum(maximum(raw, IDM_A_MIN), IDM_A_MAX), m * dg, m * dv, m * dvl


@njit
def accel(code, form, delta, gap, v, vl, p, ext):
    """The acceleration of controller ``code``; ``form`` and ``delta`` serve the IDM controller, ``ext`` is an
    external controller's compiled accel (ringsumo.models.external)."""
    if code == EXTERNAL:
        return ext(gap, v, vl, p)
    if code == FS:
        return follower_stopper.accel(gap, v, vl, p)
    if code == LINEAR:
        return linear_cav.accel(gap, v, vl, p)
    if code == PI:
        return pi_saturation.accel(gap, v, vl, p)
    if code == IDM:
        return idm_controller_accel(form, delta, gap, v, vl, p)
    if code == MLP:
        return mlp.accel(gap, v, vl, p)
    raise ValueError("a controller code with no branch in ringsumo.models.controllers.accel")


@njit
def partials(code, form, delta, gap, v, vl, p, dp, ext):
    """(a, da/dgap, da/dv, da/dvl) of controller ``code``; da/dp written into ``dp``; ``ext`` an external
    controller's compiled partials."""
    if code == EXTERNAL:
        return ext(gap, v, vl, p, dp)
    if code == FS:
        return follower_stopper.partials(gap, v, vl, p, dp)
    if code == LINEAR:
        return linear_cav.partials(gap, v, vl, p, dp)
    if code == PI:
        return pi_saturation.partials(gap, v, vl, p, dp)
    if code == IDM:
        return idm_controller_partials(form, delta, gap, v, vl, p, dp)
    if code == MLP:
        return mlp.partials(gap, v, vl, p, dp)
    raise ValueError("a controller code with no branch in ringsumo.models.controllers.partials")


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
    )


CONTROLLERS["mlp"] = mlp_spec(mlp.DEFAULT_HIDDEN)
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
        )
        _EXTERNAL[name] = (spec, ext)
    return _EXTERNAL[name][0]


def with_parameters() -> list[str]:
    """The controllers an optimiser can tune, for messages: the built-ins that have parameters, then the installed
    ones (any ``module:attribute`` of an ExternalController works too)."""
    from . import external

    return [name for name, spec in CONTROLLERS.items() if spec.n_params] + external.installed()


def external_functions(spec: ControllerSpec, kind: str) -> tuple:
    """The (accel, partials) function values the kernels are handed for ``spec``, compiled for "real" or
    "complex" numbers: the external controller's own, or placeholders for a built-in."""
    from . import external

    if spec.code == EXTERNAL:
        get_controller(spec.name)
        return _EXTERNAL[spec.name][1].compiled(kind)
    return external.no_external(kind)
