"""SUMO's IDM humans with an action step (a reaction time: vType ``actionStepLength`` = k steps), under the
ballistic step SUMO switches to when it is set, operation for operation as SUMO 1.28 computes it, with the
partial derivatives beside each piece. Compiled scalar functions (numba).

A human decides every k steps: the run's steps s with s % k == 0 counted from insertion (SUMO sets a vehicle's
last action time to its insertion step; all vehicles of the ring are inserted together, so they decide in
phase). At a decision it computes the IDM's next speed as the twin does, then MSCFModel::finalizeSpeed bounds it
by the action step: at most v + ((max(v0, u) - v) / (k dt)) dt (:func:`decide`). Between decisions it keeps its
acceleration, not its speed: MSVehicle::executeMove continues with v + a_held dt, no model, no bound, no
leader seen (:func:`hold`). SUMO's a_held is re-derived after every step from the rounded speeds,
(max(v', 0) - v) / dt (MSVehicle::updateState), so the held value is that, not the IDM's acceleration
(:func:`advance`). A held speed may go below 0: under the ballistic step that is a stop within the step, at the
distance v^2 / (2 |a|) (MSVehicle::getDeltaPos).

So the humans plan speeds here, as Krauss's do (ringsumo.kernels: the step takes each vehicle's next speed,
before the clamp at 0). Established against SUMO 1.28 by comparing every vehicle-step of crowded rings with
k = 2 and k = 4 (tests/test_action_step.py): positions and speeds equal to the bit, stops within a step
included.

Of finalizeSpeed's other bounds none binds here: the lower one (minNextSpeed, emergency) is at most the IDM's
speed u, and maxNextSpeed (v + accel dt, maxSpeed = v0) at least u, since the IDM's acceleration is at most
its accel and does not take it past v0 in one step.
"""

from .._jit import njit
from ._piecewise import re
from .idm import sumo_speed_floor as speed_floor  # |v'| below it becomes 0 (MSVehicle::executeMove)


@njit
def decide(v, a, dt, v0, asl):
    """A decision: the next speed from the IDM's acceleration a (MSCFModel_IDM::_v, one iteration:
    max(0, v + a dt)), bounded by finalizeSpeed's v + ((max(v0, u) - v) / asl) dt with asl = k dt the action
    step [s], then zeroed below the floor. Returns (speed, d/da, d/dv)."""
    u = v + dt * a
    ua, uv = dt, 1.0
    if re(u) < 0.0:
        u, ua, uv = 0.0 * u, 0.0, 0.0
    if v0 > re(u):
        w, wa, wv = v + ((v0 - v) / asl) * dt, 0.0, 1.0 - dt / asl
    else:
        w, wa, wv = v + ((u - v) / asl) * dt, ua * (dt / asl), 1.0 + (uv - 1.0) * (dt / asl)
    if re(w) < re(u):  # MIN2(vPos, bound): the bound binds
        u, ua, uv = w, wa, wv
    if abs(re(u)) < speed_floor(dt):
        return 0.0 * u, 0.0, 0.0
    return u, ua, uv


@njit
def hold(v, h, dt):
    """Between decisions: v + h dt for the held acceleration h, zeroed below the floor in magnitude (not
    clamped at 0: a negative speed is a stop within the step). Returns (speed, d/dv, d/dh)."""
    u = v + h * dt
    if abs(re(u)) < speed_floor(dt):
        return 0.0 * u, 0.0, 0.0
    return u, 1.0, dt


@njit
def advance(x, v, u, dt):
    """One ballistic step to the planned speed u: (x', v', the held acceleration SUMO derives for the next
    step). MSVehicle::updateState: dx = getDeltaPos((u - v) / dt), v' = max(u, 0), a = (v' - v) / dt."""
    acc = (u - v) / dt
    if re(v + acc * dt) >= 0.0:
        dx = (v + 0.5 * (acc * dt)) * dt
    else:
        dx = -(((0.5 * v) * v) / (acc * dt)) * dt
    v1 = u if re(u) > 0.0 else 0.0 * u
    return x + dx, v1, (v1 - v) / dt


@njit
def vjp_coeffs(v, u, dt):
    """dx'/dv, dv'/dv, dx'/du, dv'/du of :func:`advance` (the derivative of the formula, not of its rounding):
    x' = x + (v + u) dt / 2 and v' = u where the step ends moving; x' = x - v^2 dt / (2 (u - v)) and v' = 0
    where it stops within the step."""
    acc = (u - v) / dt
    if re(v + acc * dt) >= 0.0:
        m = 1.0 if re(u) > 0.0 else 0.0
        return 0.5 * dt, 0.0, 0.5 * dt, m
    d = u - v
    q = (0.5 * v * v) * dt / (d * d)
    return -(v * dt) / d - q, 0.0, q, 0.0
