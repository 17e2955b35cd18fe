"""The AV controllers: one registry, each with named parameters, the paper's start values and bounds.

A controller maps (gap [m], own speed [m/s], leader speed [m/s], parameters) to an acceleration [m/s^2],
vectorised over AVs (last axis) and, for batches, over parameter sets (leading axis of ``p``); with
per-AV parameters ``p`` has shape (1 or B, k, P), one row per AV (see ``_piecewise.columns``). Every
controller has ``partials`` returning (a, da_dgap, da_dv, da_dvl, da_dp) for the adjoint.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from . import follower_stopper, linear_cav
from ._piecewise import col, maximum, minimum
from .idm import idm_paper, idm_paper_partials, idm_sumo, idm_sumo_partials

IDM_A_MIN, IDM_A_MAX = -7.0, 3.0  # IDM-as-controller acceleration clamp [m/s^2]


IDM_FORMS = {"paper": (idm_paper, idm_paper_partials), "sumo": (idm_sumo, idm_sumo_partials)}


def make_idm_controller(form: str, delta: float):
    f, fp = IDM_FORMS[form]

    def accel(gap, v, vl, p):
        return minimum(maximum(f(gap, v, vl, col(p, 0), col(p, 1), col(p, 2), col(p, 3), col(p, 4), delta), IDM_A_MIN),
                       IDM_A_MAX)

    def partials(gap, v, vl, p):
        raw, dg, dv, dvl, dp = fp(gap, v, vl, col(p, 0), col(p, 1), col(p, 2), col(p, 3), col(p, 4), delta)
        m = ((raw > IDM_A_MIN) & (IDM_A_MAX > raw)) + 0.0 * raw
        return np.minimum(np.maximum(raw, IDM_A_MIN), IDM_A_MAX), m * dg, m * dv, m * dvl, m[..., None] * dp

    return accel, partials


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

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    def functions(self, form: str, delta: float):
        """(accel, partials) of this controller; the IDM controller uses the flavour's IDM form and delta."""
        if self.name == "fs":
            return follower_stopper.accel, follower_stopper.partials
        if self.name == "linear":
            return linear_cav.accel, linear_cav.partials
        if self.name == "idm":
            return make_idm_controller(form, delta)
        raise ConfigError("controller", f"'{self.name}' has no acceleration function")

    def per_av(self, av_idx) -> "ControllerSpec":
        """The spec of this controller with its own parameter vector for each AV, AV by AV: names like d1@21
        (d1 of the AV that is vehicle 21), start values and bounds repeated."""
        labels = [int(i) for i in av_idx]

        def tile(values):
            return tuple(v for _ in labels for v in values)

        def named(names):
            return tuple(f"{n}@{i}" for i in labels for n in names)

        return dataclasses.replace(
            self, param_names=named(self.param_names), param_units=tile(self.param_units),
            default_params=tile(self.default_params), x0=tile(self.x0), bounds=tile(self.bounds),
            positive=named(self.positive))

    def check_params(self, params, field: str = "params") -> np.ndarray:
        p = np.asarray(params, dtype=float)
        if p.ndim not in (1, 2) or p.shape[-1] != self.n_params:
            raise ConfigError(field, f"controller '{self.name}' takes {self.n_params} parameters "
                                     f"({', '.join(self.param_names)}), got {p.shape[-1] if p.ndim else 1}")
        if not np.all(np.isfinite(p)):
            raise ConfigError(field, "must be finite numbers")
        for name in self.positive:
            j = self.param_names.index(name)
            if np.any(p[..., j] <= 0):
                raise ConfigError(f"{field}.{name}", f"must be > 0 (got {p[..., j].min():g})")
        return p


CONTROLLERS: dict[str, ControllerSpec] = {
    "fs": ControllerSpec(
        "fs", "FollowerStopper (Stern et al. 2018)", follower_stopper.PARAM_NAMES, follower_stopper.PARAM_UNITS,
        default_params=(1.5, 1.0, 0.5, 4.5, 5.25, 6.0, 16.4, 1.0),
        x0=(1.5, 1.0, 0.5, 4.5, 5.25, 6.0, 15.0, 1.0),
        bounds=((.4, 2), (.4, 2), (.4, 2), (3, 7), (3, 7), (3, 7), (15, 22), (.4, 2)),
        positive=("d1", "d2", "d3", "U", "k"),
    ),
    "linear": ControllerSpec(
        "linear", "linear connected-AV controller (Ge & Orosz family)", linear_cav.PARAM_NAMES, linear_cav.PARAM_UNITS,
        default_params=(1.0, 0.6, 16.0, 0.2, 0.4, 30.0, 70.0),
        x0=(1.0, 0.6, 16.0, 0.2, 0.4, 30.0, 70.0),
        bounds=((.5, 5), (.4, .8), (15, 22), (.15, .4), (.3, .6), (10, 70), (50, 200)),
    ),
    "idm": ControllerSpec(
        "idm", "IDM used as a controller, clipped to [-7, 3] m/s^2", ("v0", "T", "s0", "a", "b"),
        ("m/s", "s", "m", "m/s^2", "m/s^2"),
        default_params=(33.33, 1.2, 2.0, 1.1, 1.5),
        x0=(33.33, 1.2, 2.0, 1.1, 1.5),
        bounds=((15, 35), (.5, 1.8), (1, 3), (.5, 3), (.5, 3)),
        positive=("v0", "T", "a", "b"),
    ),
    "none": ControllerSpec("none", "no control: the AV drives as a human", (), (), (), (), ()),
}


def get_controller(name: str) -> ControllerSpec:
    if name not in CONTROLLERS:
        raise ConfigError("controller", f"must be one of {', '.join(CONTROLLERS)} (got {name!r})")
    return CONTROLLERS[name]
