import dataclasses
import math

import numpy as np
import pytest

from ringsumo.errors import ConfigError
from ringsumo.scenario import BUILTINS, IDMParams, Scenario, load_scenario, scenario_from_dict


def test_paper_ring_length_from_equilibrium():
    sc = BUILTINS["paper"]
    h = sc.human
    s_eq = (h.s0 + h.T * 15.0) / math.sqrt(1 - (15.0 / h.v0) ** 4)
    assert sc.length == pytest.approx(41 * (s_eq + 2.0), abs=1e-9)
    assert round(sc.length, 3) == 919.355
    assert sc.equilibrium_speed == 15.0


def test_sumo_twin_differs_only_in_accel_and_flavour():
    a, b = BUILTINS["paper"], BUILTINS["sumo-twin"]
    assert b.human.a == 0.8 and b.flavour == "sumo"
    assert b.length == a.length  # the equilibrium gap does not involve a: the same ring
    assert b.n_vehicles == a.n_vehicles and b.dt == a.dt and b.warmup_steps == 25_000


def test_equilibrium_speed_from_ring_length_roundtrip():
    sc = Scenario(ring_length=BUILTINS["paper"].length, v_eq=None)
    assert sc.equilibrium_speed == pytest.approx(15.0, abs=1e-9)


@pytest.mark.parametrize(
    "changes, field",
    [
        (dict(n_vehicles=1), "scenario.n_vehicles"),
        (dict(ring_length=41 * 3.9, v_eq=None), "scenario.ring_length"),
        (dict(dt=0.0), "scenario.dt"),
        (dict(dt=-0.1), "scenario.dt"),
        (dict(v_eq=33.33), "scenario.v_eq"),
        (dict(v_eq=40.0), "scenario.v_eq"),
        (dict(flavour="rk4"), "scenario.flavour"),
        (dict(av_placement="front"), "scenario.av_placement"),
        (dict(av_policy="each"), "scenario.av_policy"),
        (dict(av_placement="indices", av_indices=(3, 3)), "scenario.av_indices"),
        (dict(av_placement="indices", av_indices=(41,)), "scenario.av_indices"),
        (dict(n_av=2), "scenario.n_av"),
        (dict(lane_speed=20.0), "scenario.lane_speed"),
        (dict(human=IDMParams(a=-1.0)), "scenario.human.a"),
        (dict(horizon_steps=0), "scenario.horizon_steps"),
    ],
)
def test_bad_scenarios_name_the_field(changes, field):
    with pytest.raises(ConfigError) as e:
        BUILTINS["paper"].replace(**changes)
    msg = str(e.value)
    assert msg.startswith(field + ":") and "\n" not in msg


def test_unknown_names_rejected():
    with pytest.raises(ConfigError, match=r"^scenario: must be a built-in"):
        load_scenario("nosuch")
    with pytest.raises(ConfigError, match=r"^scenario\.bogus: unknown field"):
        scenario_from_dict({"bogus": 1})
    with pytest.raises(ConfigError, match=r"^scenario\.human\.c9: unknown field"):
        scenario_from_dict({"human": {"c9": 1}})
    with pytest.raises(ConfigError, match=r"^scenario\.base"):
        scenario_from_dict({"base": "nosuch"})


def test_toml_file(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('base = "sumo-twin"\nn_vehicles = 30\nv_eq = 12.0\n[human]\na = 0.9\n')
    sc = load_scenario(f)
    assert sc.name == "mine" and sc.n_vehicles == 30 and sc.human.a == 0.9 and sc.flavour == "sumo"
    assert sc.equilibrium_speed == 12.0
    f.write_text("n_vehicles = [")
    with pytest.raises(ConfigError, match="cannot read TOML"):
        load_scenario(f)
    with pytest.raises(ConfigError, match="not found"):
        load_scenario(tmp_path / "missing.toml")


def test_overrides_replace_ring_definition():
    sc = load_scenario("paper", {"ring_length": 1000.0})
    assert sc.length == 1000.0 and sc.v_eq is None
    sc = load_scenario("paper", {"human": {"a": 0.8}, "horizon_steps": 10})
    assert sc.human.a == 0.8 and sc.horizon_steps == 10 and sc.human.b == 1.5


def test_resolved_scenario_toml_round_trips(tmp_path):
    for sc in (
        BUILTINS["paper"].replace(av_placement="indices", av_indices=(3, 9)),
        BUILTINS["sumo-twin"].replace(ring_length=1000.0, v_eq=None, human=IDMParams(a=0.9)),
        BUILTINS["paper"].replace(n_av=4, av_placement="even", av_policy="per-av"),
    ):
        f = tmp_path / "s.toml"
        f.write_text(sc.to_toml())
        assert load_scenario(f) == sc


def test_human_variation_fields_and_round_trip(tmp_path):
    from ringsumo.scenario import load_scenario, scenario_from_dict

    sc = scenario_from_dict({"base": "sumo-twin", "human_variation": {"v0": 0.1, "T": 0.2}, "human_seed": 7})
    assert sc.human_variation == (("T", 0.2), ("v0", 0.1))
    t1, t2 = sc.human_table(), sc.human_table()
    np.testing.assert_array_equal(t1, t2)  # one draw, the same wherever it is asked for
    assert not np.array_equal(t1, sc.replace(human_seed=8).human_table())
    f = tmp_path / "s.toml"
    f.write_text(sc.to_toml())
    back = load_scenario(f)
    assert back.human_variation == sc.human_variation and back.human_seed == 7
    np.testing.assert_array_equal(back.human_table(), t1)
    for bad, field in (
        ({"human_variation": {"x": 0.1}}, "human_variation.x"),
        ({"human_variation": {"a": 1.5}}, "human_variation.a"),
        ({"human_variation": {"v0": 0.8}}, "lane_speed"),
        ({"human_seed": -1}, "human_seed"),
    ):
        with pytest.raises(ConfigError, match=field):
            scenario_from_dict(bad)


def test_the_field_tables_have_every_field_with_its_default():
    """The tables the validators walk and the reference is written from (ringsumo.fields): one row per field
    of Scenario, IDMParams and SumoSettings, in the dataclass's order, with the dataclass's default; so that a
    new field cannot be added without its row."""
    from ringsumo.fields import check, defaults_of
    from ringsumo.scenario import IDM_FIELDS, SCENARIO_FIELDS
    from ringsumo.sumo_settings import SUMO_FIELDS, SumoSettings

    for cls, table in ((Scenario, SCENARIO_FIELDS), (IDMParams, IDM_FIELDS), (SumoSettings, SUMO_FIELDS)):
        assert [f.name for f in table] == [f.name for f in dataclasses.fields(cls)], cls.__name__
        defaults = defaults_of(cls)
        for f in table:
            assert f.default == defaults[f.name], f"{cls.__name__}.{f.name}"
            assert f.meaning, f"{cls.__name__}.{f.name}"
            check(f, f.default)  # the default is allowed


def test_a_field_names_what_it_must_be():
    """ringsumo.fields.check's one line: the field, what it must be in the table's words, the value given."""
    from ringsumo.fields import Field, check

    with pytest.raises(ConfigError, match=r"^x\.dt: must be in \(0, 2\] s \(got 0\)$"):
        check(Field("dt", float, "", 0.25, "s", 0.0, 2.0, lower_open=True), 0, "x.")
    with pytest.raises(ConfigError, match=r"^w: must be a number >= 0 \[1/g\] \(got -1\)$"):
        check(Field("w", float, "", 0.0, "1/g", 0.0), -1)
    with pytest.raises(ConfigError, match=r"^seeds\[1\]: must be an integer in \[0, 2\^31\) \(got -1\)$"):
        check(Field("seeds", tuple, "", (), items=Field("", int, "", lower=0, upper=2**31, upper_open=True)), (0, -1))
    with pytest.raises(ConfigError, match=r"^n: must be an integer >= 2 \(got True\)$"):
        check(Field("n", int, "", 2, "-", 2), True)
    with pytest.raises(ConfigError, match=r"^t\.c: unknown name; allowed: a, b$"):
        check(Field("t", tuple, "", (), items=Field("", float, ""), keys=("a", "b"), pairs=True), (("c", 1.0),))
