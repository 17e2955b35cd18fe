"""Controllers from outside the package, with the built-ins' contract, compiled into the same core.

A researcher's package defines two plain functions and one :class:`ExternalController`::

    from ringsumo.models.external import ExternalController, maximum, minimum, re

    def accel(gap, v, vl, p):            # [m], [m/s], [m/s], parameters (P,) -> acceleration [m/s^2]
        ...

    def partials(gap, v, vl, p, dp):      # writes da/dp into dp; returns (a, da/dgap, da/dv, da/dvl)
        ...

    CONTROLLER = ExternalController("mine", accel, partials, param_names=(...), param_units=(...),
                                    default_params=(...), bounds=((lo, hi), ...))

and makes it known either as an entry point of the group ``ringsumo.controllers`` (``mine =
"my_package:CONTROLLER"``, then ``--controller mine``) or by path (``--controller my_package:CONTROLLER``).

How it runs: the functions are compiled with numba for float64 and for complex128 (the complex-step check
differentiates the very code that runs, as for the built-ins), and the kernels call them through first-class
function values of a fixed signature, carried in their record (ringsumo.kernels.Rings: ctrl_a, ctrl_p), the
very path every built-in controller takes (ringsumo.models.controllers.functions). Comparisons must look at real parts
(``re``, ``minimum``, ``maximum`` here), so that the same code compiles for complex numbers.
"""

from __future__ import annotations

import importlib
from importlib import metadata

import numba
from numba import types
from numba.core.types import WrapperAddressProtocol

from ..errors import ConfigError
from ._piecewise import maximum, minimum, re
from .equilibrium import FASTER, SLOWER, Equilibria

ENTRY_POINT_GROUP = "ringsumo.controllers"


def _signatures(dtype):
    arr = types.Array(dtype, 1, "C")
    accel = dtype(dtype, dtype, dtype, arr)
    partials = types.UniTuple(dtype, 4)(dtype, dtype, dtype, arr, arr)
    return accel, partials


SIGNATURES = {"real": _signatures(types.float64), "complex": _signatures(types.complex128)}


# The functions the kernels are handed when there is no controller (``none``: the record lists no AVs, so they
# are never called), present so that the kernels' record has one type whatever the controller.
# (Compiled with explicit signatures below; they call nothing, so numba's own per-file cache check is enough.)
def _no_accel(gap, v, vl, p):
    return 0.0 * gap


def _no_partials(gap, v, vl, p, dp):
    z = 0.0 * gap
    return z, z, z, z


class CompiledFunction(WrapperAddressProtocol):
    """A function compiled for one signature, handed to the kernels as a first-class function value.

    Passed as a plain numba dispatcher, every kernel would be specialised on that very function: compiled anew
    in every process, never from the disk cache (a cold compile every command). As a function value of a fixed
    signature (numba's wrapper address protocol) the kernels are compiled once, cached, and call it by address."""

    def __init__(self, py_func, sig, cache: bool, dispatcher=None):
        """``py_func`` compiled for ``sig``; or, with ``dispatcher`` (an njit dispatcher of the core, whose
        settings and cache entries it keeps), that dispatcher's specialisation for ``sig``."""
        if dispatcher is None:
            self.dispatcher = numba.njit(sig, cache=cache)(py_func)
        else:
            self.dispatcher = dispatcher
            dispatcher.compile(sig)
        self.sig = sig
        cres = self.dispatcher.get_compile_result(sig)
        self._address = cres.library.get_pointer_to_function(cres.fndesc.llvm_cfunc_wrapper_name)

    def __wrapper_address__(self) -> int:
        return self._address

    def signature(self):
        return self.sig

    def __call__(self, *args):
        return self.dispatcher(*args)


def _compile(py_accel, py_partials, kind: str, cache: bool):
    sig_a, sig_p = SIGNATURES[kind]
    return CompiledFunction(py_accel, sig_a, cache), CompiledFunction(py_partials, sig_p, cache)


def from_dispatchers(accel, partials, kind: str) -> tuple:
    """(accel, partials) function values of two compiled (njit) functions of the controller signature, for
    "real" or "complex" numbers: the built-in controllers' (ringsumo.models.controllers.functions)."""
    sig_a, sig_p = SIGNATURES[kind]
    return CompiledFunction(None, sig_a, True, accel), CompiledFunction(None, sig_p, True, partials)


_NONE: dict[str, tuple] = {}


def no_external(kind: str) -> tuple:
    """(accel, partials) first-class values for a built-in controller's kernels ("real" or "complex")."""
    if kind not in _NONE:
        _NONE[kind] = _compile(_no_accel, _no_partials, kind, cache=True)
    return _NONE[kind]


class ExternalController:
    """A controller defined outside ringsumo. ``accel`` and ``partials`` as the built-ins' (ringsumo.models:
    follower_stopper is an example), every parameter named with its unit, the default parameters, the
    optimiser's start ``x0`` (default: the defaults) and ``bounds``; ``positive`` names the parameters that
    must be > 0, ``ordered`` (lo, hi) pairs that must satisfy lo < hi. ``equilibria``: its uniform-flow
    equilibrium (an :class:`Equilibria`: the gaps at which it holds a leader's speed), with which ``ringsumo
    stability`` analyses it; without one the analysis refuses it."""

    def __init__(
        self,
        name: str,
        accel,
        partials,
        param_names,
        param_units,
        default_params,
        bounds,
        x0=None,
        positive=(),
        ordered=(),
        description: str = "",
        equilibria: Equilibria | None = None,
    ):
        self.name, self.accel, self.partials = str(name), accel, partials
        self.param_names, self.param_units = tuple(param_names), tuple(param_units)
        self.default_params = tuple(float(v) for v in default_params)
        self.x0 = tuple(float(v) for v in (default_params if x0 is None else x0))
        self.bounds = tuple((float(lo), float(hi)) for lo, hi in bounds)
        self.positive, self.ordered = tuple(positive), tuple(tuple(o) for o in ordered)
        self.description = description or f"external controller {self.name}"
        self.equilibria = equilibria
        n = len(self.param_names)
        field = f"controller.{self.name}"
        if not n or {len(self.param_units), len(self.default_params), len(self.x0), len(self.bounds)} != {n}:
            raise ConfigError(field, "param_names, param_units, default_params, x0 and bounds must have one entry each")
        if any(not lo < hi for lo, hi in self.bounds):
            raise ConfigError(field, "every bound must be (low, high) with low < high")
        if equilibria is not None and not isinstance(equilibria, Equilibria):
            raise ConfigError(field, f"equilibria must be a ringsumo Equilibria (got {type(equilibria).__name__})")
        if not callable(accel) or not callable(partials):
            raise ConfigError(field, "accel and partials must be functions (gap, v, vl, p) and (gap, v, vl, p, dp)")
        self._compiled: dict[str, tuple] = {}

    def compiled(self, kind: str) -> tuple:
        """(accel, partials) compiled for "real" or "complex" numbers, as first-class function values."""
        if kind not in self._compiled:
            py_a = getattr(self.accel, "py_func", self.accel)  # an @njit function is recompiled from its source
            py_p = getattr(self.partials, "py_func", self.partials)
            try:
                self._compiled[kind] = _compile(py_a, py_p, kind, cache=True)
            except numba.core.errors.NumbaError as e:
                lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
                # numba's first line names its pipeline step; the next one says what failed
                first = lines[1] if len(lines) > 1 and lines[0].startswith("Failed in") else lines[0]
                raise ConfigError(
                    f"controller.{self.name}", f"accel/partials do not compile for {kind} numbers: {first}"
                ) from None
        return self._compiled[kind]


def load_external(name: str) -> ExternalController:
    """``module:attribute``, or the name of an entry point of the group ``ringsumo.controllers``."""
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            obj = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:
            raise ConfigError("controller", f"cannot load {name}: {e}") from None
    else:
        found = [ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
        if not found:
            raise KeyError(name)
        try:
            obj = found[0].load()
        except Exception as e:  # a broken third-party package: say which, in one line
            raise ConfigError("controller", f"the entry point {name} ({found[0].value}) fails to load: {e}") from None
    if not isinstance(obj, ExternalController):
        raise ConfigError("controller", f"{name} is a {type(obj).__name__}, not a ringsumo ExternalController")
    return obj


def installed() -> list[str]:
    """The controllers other packages register (entry points of the group ringsumo.controllers)."""
    return sorted(ep.name for ep in metadata.entry_points(group=ENTRY_POINT_GROUP))


__all__ = [
    "ExternalController",
    "Equilibria",
    "SLOWER",
    "FASTER",
    "load_external",
    "installed",
    "re",
    "minimum",
    "maximum",
    "ENTRY_POINT_GROUP",
]
