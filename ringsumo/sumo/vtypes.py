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
"""

from __future__ import annotations

from ..scenario import Scenario

HUMAN_TYPE = "human"
EMERGENCY_DECEL = 1.0e4  # [m/s^2]: v - EMERGENCY_DECEL dt < 0 for every speed a ring vehicle reaches


def _f(x) -> str:
    return repr(float(x))


def human_vtype_xml(sc: Scenario) -> str:
    h = sc.human
    return (f'    <vType id="{HUMAN_TYPE}" vClass="passenger" carFollowModel="IDM" accel="{_f(h.a)}" decel="{_f(h.b)}" '
            f'emergencyDecel="{_f(EMERGENCY_DECEL)}" apparentDecel="{_f(h.b)}" tau="{_f(h.T)}" minGap="{_f(h.s0)}" '
            f'delta="{_f(h.delta)}" stepping="{_f(sc.dt)}" length="{_f(sc.vehicle_length)}" maxSpeed="{_f(h.v0)}" '
            f'speedFactor="1" speedDev="0" sigma="0" collisionMinGapFactor="0" color="0.6,0.6,0.6"/>')
