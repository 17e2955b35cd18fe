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
- emissionClass = Scenario.emission_class, the class the internal energy model uses (ringsumo.models.energy):
  SUMO's own default, written out so that the files say it. It changes no trajectory.
- heterogeneous drivers (Scenario.human_variation or human_per_vehicle): one vType per vehicle, human000,
  human001, ..., each with that vehicle's row of Scenario.human_table(), written at full precision: the values
  the internal simulator uses, to the bit.

SUMO-side settings (the scenario's ``[sumo]`` table, ringsumo.sumo_settings) change the humans' type and only
what they name: another carFollowModel on the same accel / decel / tau / minGap (delta and stepping for the
IDM family only), sigma, a speed-factor distribution, an actionStepLength, a lane-change model, the
driver-state device as vType params. With speed_dev > 0 the desired speed is min(maxSpeed, speedFactor x
min(lane speed, desiredMaxSpeed)) in SUMO, so desiredMaxSpeed carries v0 and maxSpeed rises to the largest
factor's v0: each human then wants v0 times its own factor. The rest stays as in the twin, EMERGENCY_DECEL
included, so that a setting changes the drivers it names and nothing else.
"""

from __future__ import annotations

from ..models.krauss import EMERGENCY_DECEL
from ..scenario import Scenario
from ..sumo_settings import SPEED_FACTOR_CUTOFF, SumoSettings

HUMAN_TYPE = "human"


def _f(x) -> str:
    return repr(float(x))


def vtype_id(sc: Scenario, i: int) -> str:
    """The vType of vehicle i: the one shared type, or its own when the drivers differ."""
    return f"{HUMAN_TYPE}{i:03d}" if sc.heterogeneous else HUMAN_TYPE


def human_vtypes_xml(sc: Scenario) -> list[str]:
    """The vType rows of the routes file: one, or one per vehicle (see the module docstring)."""
    table = sc.human_table()
    rows = range(sc.n_vehicles) if sc.heterogeneous else range(1)
    return [_vtype_xml(sc, vtype_id(sc, i), *table[i]) for i in rows]


def _vtype_xml(sc: Scenario, type_id: str, v0, T, s0, a, b, delta) -> str:
    st: SumoSettings = sc.sumo
    model = st.model
    family = f'delta="{_f(delta)}" stepping="{_f(sc.dt)}" ' if model.idm_family else ""
    if st.speed_dev > 0:
        lo, hi = SPEED_FACTOR_CUTOFF
        speed = (
            f'maxSpeed="{_f(v0 * hi)}" desiredMaxSpeed="{_f(v0)}" '
            f'speedFactor="normc(1,{_f(st.speed_dev)},{_f(lo)},{_f(hi)})" '
        )
    else:
        speed = f'maxSpeed="{_f(v0)}" speedFactor="1" speedDev="0" '
    sigma = _f(st.sigma) if st.sigma else "0"
    extra = ""
    if model.estimation_errors:  # EIDM's random terms, written out also at SUMO's defaults
        extra += (
            f'sigmaleader="{_f(st.eidm_sigma_leader)}" sigmagap="{_f(st.eidm_sigma_gap)}" '
            f'sigmaerror="{_f(st.eidm_sigma_error)}" '
        )
    if st.action_step_length is not None:
        extra += f'actionStepLength="{_f(st.action_step_length)}" '
    if st.lanes > 1:
        extra += f'laneChangeModel="{st.lc_model}" '
    head = (
        f'    <vType id="{type_id}" vClass="passenger" carFollowModel="{model.sumo_name}" accel="{_f(a)}" '
        f'decel="{_f(b)}" emergencyDecel="{_f(EMERGENCY_DECEL)}" apparentDecel="{_f(b)}" tau="{_f(T)}" '
        f'minGap="{_f(s0)}" {family}length="{_f(sc.vehicle_length)}" {speed}sigma="{sigma}" {extra}'
        f'collisionMinGapFactor="0" emissionClass="{sc.emission_class}" color="0.6,0.6,0.6"'
    )
    if not st.driver_state:
        return head + "/>"
    params = {
        "has.driverstate.device": "true",
        "device.driverstate.initialAwareness": _f(st.driver_awareness),
        "device.driverstate.errorTimeScaleCoefficient": _f(st.driver_error_time_scale),
        "device.driverstate.errorNoiseIntensityCoefficient": _f(st.driver_error_noise),
        "device.driverstate.speedDifferenceErrorCoefficient": _f(st.driver_speed_difference_error),
        "device.driverstate.headwayErrorCoefficient": _f(st.driver_headway_error),
    }
    rows = [f'        <param key="{k}" value="{v}"/>' for k, v in params.items()]
    return head + ">\n" + "\n".join(rows) + "\n    </vType>"
