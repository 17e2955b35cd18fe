"""The SUMO vehicle type of the human drivers, set up so that SUMO's IDM step is exactly the `sumo` flavour.

Why each attribute:
- carFollowModel IDM with accel = a, decel = b, tau = T, minGap = s0 (SUMO adds minGap back inside its IDM, so
  s0 is the jam distance), delta, and stepping = dt so MSCFModel_IDM::_v runs one sub-iteration per step.
- maxSpeed = v0 and a lane speed >= v0 with speedFactor 1, speedDev 0: SUMO's desired speed
  min(maxSpeed, lane speed x speedFactor) is v0.
- emergencyDecel = EMERGENCY_DECEL, far beyond any deceleration this ring produces, so the emergency bound
  in MSCFModel::finalizeSpeed (v - emergencyDecel dt) is below 0 and never clamps; decel = b is then not a bound
  either, because finalizeSpeed lets a follow speed below v - decel dt through when emergency braking allows it.
- sigma 0: no dawdling (IDM ignores it anyway).
- heterogeneous drivers (Scenario.human_variation): one vType per vehicle, human000, human001, ..., each with
  that vehicle's row of Scenario.human_table(), written at full precision: the values the internal simulator
  uses, to the bit.
"""

from __future__ import annotations

from ..scenario import Scenario

HUMAN_TYPE = "human"
EMERGENCY_DECEL = 1.0e4  # [m/s^2]: v - EMERGENCY_DECEL dt < 0 for every speed a ring vehicle reaches


def _f(x) -> str:
    return repr(float(x))


def vtype_id(sc: Scenario, i: int) -> str:
    """The vType of vehicle i: the one shared type, or its own when the drivers differ."""
    return f"{HUMAN_TYPE}{i:03d}" if sc.human_variation else HUMAN_TYPE


def human_vtypes_xml(sc: Scenario) -> list[str]:
    """The vType rows of the routes file: one, or one per vehicle (see the module docstring)."""
    table = sc.human_table()
    rows = range(sc.n_vehicles) if sc.human_variation else range(1)
    return [_vtype_xml(sc, vtype_id(sc, i), *table[i]) for i in rows]


def _vtype_xml(sc: Scenario, type_id: str, v0, T, s0, a, b, delta) -> str:
    return (
        f'    <vType id="{type_id}" vClass="passenger" carFollowModel="IDM" accel="{_f(a)}" decel="{_f(b)}" '
        f'emergencyDecel="{_f(EMERGENCY_DECEL)}" apparentDecel="{_f(b)}" tau="{_f(T)}" minGap="{_f(s0)}" '
        f'delta="{_f(delta)}" stepping="{_f(sc.dt)}" length="{_f(sc.vehicle_length)}" maxSpeed="{_f(v0)}" '
        f'speedFactor="1" speedDev="0" sigma="0" collisionMinGapFactor="0" color="0.6,0.6,0.6"/>'
    )
