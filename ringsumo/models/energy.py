"""Fuel and CO2 of a passenger car from its speed and acceleration: SUMO's HBEFA4-based emission model, the
default of SUMO 1.28 (since 1.23), whose default passenger-car class is ``HBEFA4/PC_petrol_Euro-4``.

What SUMO computes, read from its sources (src/utils/emissions/HelpersHBEFA4.h, PollutantsInterface.cpp,
MSVehicle) and checked against SUMO 1.28 itself (tests/test_energy.py): per vehicle and step, with v its
speed after the step [m/s] and a the step's acceleration (v - v_before) / dt [m/s^2], on a flat road (slope
0, where SUMO's gravity term is exactly 0):

    E(v, a) = f0 + f1 v + f2 a + f3 v^2 + f4 v^3 + f5 a v + f6 a v^2      [mg/s]

with one coefficient row f per pollutant and class (HBEFA 4.2 fitted by SUMO's tools/emissions/hbefa2sumo.py),
and E = 0 while the car coasts: v > ZERO_SPEED_ACCURACY and a below the coasting deceleration

    c(v) = min(0, incl v + 1.066e-5 m - 0.38347107 - 20 incl),  incl = -9.05337017 A / m - 0.00017774
    for v >= SPEED_DCEL_MIN, and c(v) = (v / SPEED_DCEL_MIN) c(SPEED_DCEL_MIN) below,

m the vehicle mass [kg] and A its frontal area [m^2] (SUMO's passenger defaults: 1500 kg, width 1.8 m x height
1.5 m x pi / 4). Where the polynomial is negative (a hard stop to v <= ZERO_SPEED_ACCURACY, where the coasting
rule does not apply) SUMO gives 0: E = max(0, polynomial). SUMO reports fuel in mg (ml only with
--emissions.volumetric-fuel, dividing by the density FUEL_DENSITY); the per-100-km figures here use the same
density. The expressions below keep SUMO's order of operations, so on the same (v, a) both give the same
double.

Compiled scalar functions on one coefficient row ``c`` (:func:`row`: f0..f6, incl, 1.066e-5 m), float64 or
complex128 (comparisons through the real part, as in the controllers): :func:`rate` E and :func:`partials`
(E, dE/dv, dE/da), the derivative of the active branch (zero while coasting or clipped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._jit import njit
from ._piecewise import minimum, re

DEFAULT_CLASS = "HBEFA4/PC_petrol_Euro-4"  # SUMO 1.28's default emission class of a passenger car
ZERO_SPEED_ACCURACY = 0.5  # [m/s]: at or below it a car never coasts (PHEMlight's constant, used by HBEFA4)
SPEED_DCEL_MIN = 10.0 / 3.6  # [m/s]: below it the coasting deceleration shrinks linearly to 0 (PHEMlight V5)
PASSENGER_MASS = 1500.0  # [kg] SUMO's default mass of vClass passenger
PASSENGER_AREA = 1.8 * 1.5 * math.pi / 4.0  # [m^2] SUMO's default frontal area: width x height x pi / 4
FUEL_DENSITY = {"petrol": 742.0}  # [g/l]: SUMO's own, for --emissions.volumetric-fuel (HelpersHBEFA4)
ROW = 9  # values per coefficient row: f0..f6, incl, mass term
FUEL, CO2 = 0, 1  # rows of an EmissionClass's table

# HBEFA 4.2 coefficient rows of SUMO 1.28 (HelpersHBEFA4.cpp), [mg/s] from v [m/s] and a [m/s^2]: (fuel, CO2).
# The petrol passenger cars of the Euro 4 .. 6d generations; the first is SUMO's default.
_COEFFS = {
    "HBEFA4/PC_petrol_Euro-4": (
        (4.931e02, 5.054e00, 2.253e02, 0.0, 3.887e-02, 4.296e01, 1.113e00),
        (1.521e03, 1.559e01, 6.951e02, 0.0, 1.199e-01, 1.325e02, 3.434e00),
    ),
    "HBEFA4/PC_petrol_Euro-5": (
        (4.510e02, 5.626e00, 2.259e02, 0.0, 3.460e-02, 3.862e01, 1.040e00),
        (1.391e03, 1.735e01, 6.968e02, 0.0, 1.067e-01, 1.191e02, 3.209e00),
    ),
    "HBEFA4/PC_petrol_Euro-6ab": (
        (4.588e02, 6.371e00, 2.815e02, 0.0, 3.133e-02, 3.299e01, 1.119e00),
        (1.415e03, 1.965e01, 8.683e02, 0.0, 9.666e-02, 1.018e02, 3.452e00),
    ),
    "HBEFA4/PC_petrol_Euro-6d": (
        (4.132e02, 8.567e00, 2.529e02, 0.0, 2.906e-02, 3.946e01, 9.401e-01),
        (1.275e03, 2.643e01, 7.801e02, 0.0, 8.965e-02, 1.217e02, 2.900e00),
    ),
}
CLASSES = tuple(_COEFFS)


@dataclass(frozen=True)
class EmissionClass:
    """One emission class: its SUMO name, fuel and the coefficient rows (FUEL, CO2) the kernels take."""

    name: str
    fuel: str  # "petrol"
    table: np.ndarray  # (2, ROW): the fuel row and the CO2 row (see :func:`row`)

    @property
    def density(self) -> float:
        """[g/l] SUMO's density of the fuel."""
        return FUEL_DENSITY[self.fuel]


def row(f, mass: float = PASSENGER_MASS, area: float = PASSENGER_AREA) -> np.ndarray:
    """The coefficient row the compiled functions read: the polynomial's f0..f6, then incl and 1.066e-5 m of
    the coasting line, each computed as SUMO computes it (PollutantsInterface::Helper::getCoastingDecel)."""
    incl = area / mass * -9.05337017 + -0.00017774
    return np.array([*f, incl, 0.00001066 * mass], dtype=float)


def get_class(name: str) -> EmissionClass:
    """The emission class of that SUMO name (one of CLASSES); KeyError otherwise."""
    fuel, co2 = _COEFFS[name]
    return EmissionClass(name, "petrol", np.stack([row(fuel), row(co2)]))


@njit
def _coasting_line(v, incl, m_term):
    return minimum(0.0 * v, incl * v + m_term + -0.38347107 - 20.0 * incl)


@njit
def coasting_decel(v, c):
    """[m/s^2] (<= 0): below it the car coasts and burns nothing (SUMO's getCoastingDecel, slope 0)."""
    incl, m_term = c[7], c[8]
    if re(v) < SPEED_DCEL_MIN:
        return v / SPEED_DCEL_MIN * _coasting_line(SPEED_DCEL_MIN + 0.0 * v, incl, m_term)
    return _coasting_line(v, incl, m_term)


@njit
def coasting(v, a, c):
    return re(v) > ZERO_SPEED_ACCURACY and re(a) < re(coasting_decel(v, c))


@njit
def rate(v, a, c):
    """E [mg/s] at speed v [m/s] (after the step) and the step's acceleration a [m/s^2]."""
    if coasting(v, a, c):
        return 0.0 * (v + a)
    e = c[0] + c[1] * v + c[2] * a + c[3] * v * v + c[4] * v * v * v + c[5] * a * v + c[6] * a * v * v
    return e if re(e) > 0.0 else 0.0 * e


@njit
def partials(v, a, c):
    """(E [mg/s], dE/dv [mg/m], dE/da [mg s/m]) of the active branch (all zero while coasting or clipped at 0)."""
    e = c[0] + c[1] * v + c[2] * a + c[3] * v * v + c[4] * v * v * v + c[5] * a * v + c[6] * a * v * v
    if coasting(v, a, c) or not re(e) > 0.0:
        z = 0.0 * e
        return z, z, z
    de_dv = c[1] + 2.0 * c[3] * v + 3.0 * c[4] * v * v + c[5] * a + 2.0 * c[6] * a * v
    de_da = c[2] + c[5] * v + c[6] * v * v
    return e, de_dv, de_da


@njit
def step_energy(v_before, v, dt, c):
    """[mg] one step's emission of one vehicle, ending at speed v [m/s] from v_before: E(v, a) dt with a the
    step's acceleration (v - v_before) / dt, as SUMO's emission device adds it up."""
    return rate(v, (v - v_before) / dt, c) * dt


@njit
def step_energy_grad(v_before, v, dt, c):
    """d step_energy / d v_before, d step_energy / d v."""
    _, de_dv, de_da = partials(v, (v - v_before) / dt, c)
    return -de_da, de_dv * dt + de_da


@njit
def trajectory_totals(V, dt, table, out):
    """out[i, r]: [mg] vehicle i's emission of row r of ``table`` (ROW columns) over the recorded speeds V
    (T, n): the steps 1 .. T - 1, each E(V[t], (V[t] - V[t-1]) / dt) dt, summed in time order."""
    T, n = V.shape
    for r in range(table.shape[0]):
        c = table[r]
        for i in range(n):
            s = 0.0
            for t in range(1, T):
                s += step_energy(V[t - 1, i], V[t, i], dt, c)
            out[i, r] = s
