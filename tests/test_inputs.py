"""Inputs that cannot crash: any scenario or ensemble file, leader profile, --set or --params either loads or fails
with a one-line ConfigError naming the field (exit 2 through the command line, no traceback).

Property-based (Hypothesis): the generators start from the built-ins and change a few fields at a time, most of
them to values near the valid ranges and some to anything TOML can hold, so that the checks behind the first
ones are reached too. The number of examples is bounded by the profile in conftest.py.
"""

import datetime
import json
import math
import string
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli
from hypothesis import example, given
from hypothesis import strategies as st

from ringsumo.cli import bounds_from_args, overrides_from_args, params_from_args, params_from_run
from ringsumo.ensemble import load_ensemble
from ringsumo.errors import ConfigError, one_line
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer.optimize import check_start
from ringsumo.scenario import (
    AV_PLACEMENTS,
    AV_POLICIES,
    BUILTINS,
    FLAVOURS,
    GEOMETRIES,
    HUMAN_FIELDS,
    LEADER_PROFILES,
    Scenario,
    load_scenario,
    read_profile_csv,
)

SCENARIO_FIELDS = sorted(Scenario.__dataclass_fields__)
CHOICES = {
    "flavour": FLAVOURS,
    "geometry": tuple(GEOMETRIES),
    "av_placement": AV_PLACEMENTS,
    "av_policy": AV_POLICIES,
    "leader_profile": LEADER_PROFILES,
    "base": tuple(BUILTINS),
}


# -- TOML written from Python values (the test writes files, so it needs a writer; tomllib only reads) -----------
def toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_string(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    return v.isoformat()  # a date


def toml_document(fields: dict, tables: dict) -> str:
    lines = [f"{toml_string(k)} = {toml_value(v)}" for k, v in fields.items()]
    for name, table in tables.items():
        lines.append(f"[{name}]")
        lines += [f"{toml_string(k)} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


# -- generators ---------------------------------------------------------------------------------------------
scalars = st.one_of(
    st.integers(),
    st.floats(),  # nan, inf, -0.0, subnormals, 1e308 ...
    st.booleans(),
    st.text(max_size=12),
    st.dates(),
)
anything = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=6,
)
near_valid_numbers = st.one_of(st.integers(-3, 60), st.floats(-5.0, 60.0), st.floats(0.0, 1.0), st.integers(0, 8000))


def value_for(field: str):
    if field in CHOICES:
        return st.one_of(st.sampled_from(CHOICES[field]), st.text(max_size=8), anything)
    if field == "name":
        return st.one_of(st.text(max_size=12), anything)
    if field == "human":
        return st.one_of(
            st.dictionaries(
                st.sampled_from(HUMAN_FIELDS + ("c1",)), st.one_of(near_valid_numbers, anything), max_size=3
            ),
            anything,
        )
    if field == "human_variation":
        return st.one_of(
            st.dictionaries(st.sampled_from(HUMAN_FIELDS + ("x",)), st.one_of(st.floats(0, 1), anything), max_size=3),
            st.lists(st.lists(st.one_of(st.sampled_from(HUMAN_FIELDS), near_valid_numbers), max_size=3), max_size=2),
            anything,
        )
    if field == "human_per_vehicle":
        return st.one_of(
            st.dictionaries(
                st.sampled_from(HUMAN_FIELDS + ("x",)),
                st.one_of(st.lists(near_valid_numbers, min_size=40, max_size=42), anything),
                max_size=2,
            ),
            anything,
        )
    if field == "av_indices":
        return st.one_of(st.lists(st.integers(-2, 45), max_size=4), anything)
    return st.one_of(near_valid_numbers, anything)


def changes(keys=SCENARIO_FIELDS + ["base", "resolved_ring_length", "ensemble"], max_size=4):
    """A few fields set at once (a random key now and then), each to a value of its own kind or to anything."""
    key = st.one_of(st.sampled_from(keys), st.text(max_size=8))
    return st.lists(key, max_size=max_size, unique=True).flatmap(
        lambda ks: st.fixed_dictionaries({k: value_for(k) for k in ks})
    )


scenario_docs = st.tuples(st.sampled_from(tuple(BUILTINS)), changes())


def _one_line(e: ConfigError, *roots: str):
    """The house's error: one line, starting with the field it names."""
    text = str(e)
    assert len(text.splitlines()) == 1 and "\r" not in text, text
    assert e.field and e.message and text == one_line(f"{e.field}: {e.message}"), text
    assert e.field.split(".")[0].split("[")[0] in roots, text


def _check_loaded(sc: Scenario, folder: Path):
    """A scenario that loads is usable: a finite ring or road, and its own TOML loads back to it."""
    assert isinstance(sc, Scenario)
    assert math.isfinite(sc.length) and sc.length > 0 and math.isfinite(sc.equilibrium_speed)
    assert Path(sc.name).name == sc.name not in (".", "..")  # netgen and the pipeline make a folder of it
    again = folder / "again.toml"
    again.write_text(sc.to_toml())
    assert load_scenario(again) == sc


def _load(text: str, folder: Path):
    f = folder / "s.toml"
    f.write_bytes(text.encode("utf-8", "surrogatepass"))
    try:
        sc = load_scenario(f)
    except ConfigError as e:
        _one_line(e, "scenario")
        return None
    _check_loaded(sc, folder)
    return sc


# -- scenario files -----------------------------------------------------------------------------------------
@given(scenario_docs, st.booleans())
@example(("paper", {"human_variation": [1, 2]}), False)
@example(("paper", {"base": ["paper"]}), False)
@example(("paper", {"human": {"delta": 1e-300}}), False)
@example(("road", {"horizon_steps": 10**15}), False)
@example(("paper", {"name": "../elsewhere"}), False)
def test_any_scenario_file_loads_or_names_the_field(doc, as_table):
    base, fields = doc
    fields = {"base": base, **fields} if "base" not in fields else fields
    human = fields.pop("human") if as_table and isinstance(fields.get("human"), dict) else None
    with tempfile.TemporaryDirectory() as d:
        _load(toml_document(fields, {"human": human} if human is not None else {}), Path(d))


@given(st.text(max_size=80) | st.binary(max_size=80).map(lambda b: b.decode("latin-1")))
def test_any_text_as_a_scenario_file_loads_or_names_the_field(text):
    with tempfile.TemporaryDirectory() as d:
        _load(text, Path(d))


def test_unreadable_scenario_file_is_one_line(tmp_path):
    f = tmp_path / "s.toml"
    f.write_bytes(b"n_vehicles = 30\n\xff\xfe")  # not UTF-8
    with pytest.raises(ConfigError) as e:
        load_scenario(f)
    _one_line(e.value, "scenario")


DEEP = "[" * 600 + "]" * 600  # nested beyond what tomllib's and json's recursion can read


def test_deeply_nested_input_is_one_line(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(f"n_vehicles = {DEEP}\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(f)
    _one_line(e.value, "scenario")
    with pytest.raises(ConfigError) as e:  # the text kept as it is, then refused by the field
        load_scenario("paper", overrides_from_args([f"n_vehicles={DEEP}"]))
    assert e.value.field == "scenario.n_vehicles"
    (tmp_path / "results.json").write_text(DEEP)
    with pytest.raises(ConfigError) as e:
        params_from_run(str(tmp_path), "fs")
    _one_line(e.value, "params-from")


# -- ensembles ----------------------------------------------------------------------------------------------
member_keys = SCENARIO_FIELDS + [f"human.{k}" for k in HUMAN_FIELDS] + ["human.x", "human", "human.a.b", ""]
members = st.lists(st.one_of(changes(member_keys, 2), anything), max_size=3)
ensembles = st.one_of(
    st.fixed_dictionaries({}, optional={"train": st.one_of(members, anything), "holdout": members, "other": anything}),
    anything,
)


@given(st.sampled_from(["sumo-twin", "road"]), ensembles)
def test_any_ensemble_loads_or_names_the_field(base, table):
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "e.toml"
        f.write_text(f"base = {toml_string(base)}\nensemble = {toml_value(table)}\n")
        try:
            ens = load_ensemble(f)
        except ConfigError as e:
            _one_line(e, "ensemble", "scenario")
            return
        assert ens is not None and ens.split("train")
        for m in ens.members:
            assert math.isfinite(m.scenario.length) and m.label


# -- leader profiles (CSV) ----------------------------------------------------------------------------------
number_text = st.one_of(
    st.floats(0, 30).map(repr),
    st.integers(-1, 100).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e400", "-0", " 3 ", "1_0", "0x10", ""]),
    st.text(string.printable, max_size=5),
)
rows = st.lists(st.lists(number_text, max_size=3).map(",".join), max_size=6)
headers = st.sampled_from(
    ["time_s,speed_mps", " time_s , speed_mps ", "\ufefftime_s,speed_mps", "speed_mps,time_s", ""]
)


@st.composite
def profiles(draw):
    """A profile's text: often a valid one (times from 0, increasing; speeds >= 0) with something changed."""
    if draw(st.booleans()):
        speeds = draw(st.lists(st.floats(0, 30), min_size=1, max_size=6))
        body = [f"{2.0 * i!r},{v!r}" for i, v in enumerate(speeds)]
        if draw(st.booleans()):
            body[draw(st.integers(0, len(body) - 1))] = draw(st.lists(number_text, max_size=3).map(",".join))
    else:
        body = draw(rows)
    text = draw(st.sampled_from(["\n", "\r\n", "\r"])).join([draw(headers), *body])
    return text.encode() if draw(st.booleans()) else draw(st.binary(max_size=40)) + text.encode()


@given(profiles())
@example(b"time_s,speed_mps\n0,1\n\xff")
@example("time_s,speed_mps\n0,1\x0c2,3\n".encode())
def test_any_profile_loads_or_names_the_line(data):
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "lead.csv"
        f.write_bytes(data)
        try:
            t, v = read_profile_csv(f)
        except ConfigError as e:
            _one_line(e, "scenario")
            assert e.field == "scenario.leader_profile" and str(f) in e.message
            return
        assert t.dtype == v.dtype == float and t.shape == v.shape and t.size >= 1
        assert t[0] == 0.0 and np.all(np.diff(t) > 0) and np.all(np.isfinite(v)) and np.all(v >= 0)


@given(profiles(), changes(["lane_speed", "road_length", "v_eq", "horizon_steps", "dt"], 2))
def test_any_profile_on_a_road_loads_or_names_the_field(data, fields):
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "lead.csv").write_bytes(data)
        _load(toml_document({"base": "road", "leader_profile": "lead.csv", **fields}, {}), Path(d))


# -- the command line's --set and --params --------------------------------------------------------------------
set_keys = st.one_of(
    st.sampled_from(SCENARIO_FIELDS + [f"human.{k}" for k in HUMAN_FIELDS] + ["human_variation.v0", "base"]),
    st.text(max_size=10),
)
set_values = st.one_of(anything.map(toml_value), near_valid_numbers.map(str), st.text(max_size=12))
set_pairs = st.lists(st.one_of(st.tuples(set_keys, set_values).map("=".join), st.text(max_size=10)), max_size=3)


@given(st.sampled_from(tuple(BUILTINS)), set_pairs)
@example("paper", ["n_vehicles=30\nhuman = 5"])
@example("paper", ["=1"])
def test_any_set_options_load_or_name_the_field(base, pairs):
    try:
        sc = load_scenario(base, overrides_from_args(pairs))
    except ConfigError as e:
        _one_line(e, "set", "scenario")
        return
    with tempfile.TemporaryDirectory() as d:
        _check_loaded(sc, Path(d))


def test_set_value_that_is_more_than_one_toml_value_is_kept_whole():
    """``--set n_vehicles=30\nhuman = 5`` read as TOML is two keys: taking the first dropped the rest unseen."""
    assert overrides_from_args(["n_vehicles=30\nhuman = 5", "human.a=0.8"]) == {
        "n_vehicles": "30\nhuman = 5",
        "human": {"a": 0.8},
    }
    with pytest.raises(ConfigError) as e:
        load_scenario("paper", overrides_from_args(["n_vehicles=30\nhuman = 5"]))
    _one_line(e.value, "scenario")
    assert e.value.field == "scenario.n_vehicles"


params_text = st.one_of(
    st.lists(number_text, max_size=9).map(",".join),
    st.lists(st.floats(), max_size=9).map(lambda xs: ",".join(map(repr, xs))),
    st.text(max_size=20),
)
SC = BUILTINS["paper"].replace(warmup_steps=10, horizon_steps=10)
SC_PER_AV = SC.replace(n_av=2, av_placement="even", av_policy="per-av")


@given(st.sampled_from(tuple(CONTROLLERS)), st.sampled_from([SC, SC_PER_AV]), params_text)
def test_any_params_option_loads_or_names_the_field(controller, sc, text):
    try:
        p = params_from_args(sc, controller, text)
    except ConfigError as e:
        _one_line(e, "params")
        return
    assert p.ndim == 1 and np.all(np.isfinite(p))


@given(st.sampled_from([c for c in CONTROLLERS if c != "none"]), params_text)
def test_any_bounds_option_loads_or_names_the_field(controller, text):
    try:
        box = check_start(CONTROLLERS[controller], None, bounds_from_args(text))[1]
    except ConfigError as e:
        _one_line(e, "bounds", "x0")
        return
    assert all(lo < hi for lo, hi in box)


@given(st.sampled_from(tuple(CONTROLLERS)), anything)
@example("fs", {"params": 5})
@example("fs", {"params": ["a"], "controller": "fs"})
@example("fs", {"params": [1, None]})
def test_any_params_from_file_loads_or_names_the_field(controller, results):
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "results.json"
        f.write_text(json.dumps(results, default=str))
        try:
            p = params_from_run(str(f), controller)
        except ConfigError as e:
            _one_line(e, "params-from")
            return
        assert all(isinstance(x, float) for x in p)


# -- through the command: a few of the inputs above that crashed once, each in a fresh interpreter (~1 s) --------
@pytest.mark.parametrize(
    "args, files, field",
    [
        (["netgen", "--scenario", "s.toml"], {"s.toml": "human_variation = [1, 2]\n"}, "scenario.human_variation"),
        (
            ["netgen", "--scenario", "s.toml"],
            {"s.toml": 'base = "road"\nleader_profile = "lead.csv"\n', "lead.csv": b"time_s,speed_mps\n0,1\n\xff"},
            "scenario.leader_profile",
        ),
        (["netgen", "--set", "name=../elsewhere"], {}, "scenario.name"),
        (["simulate", "--params-from", "results.json"], {"results.json": '{"params": [1, null]}'}, "params-from"),
        (["simulate", "--controller", ":x"], {}, "controller"),  # ValueError: Empty module name
    ],
)
def test_bad_input_through_the_command_is_one_line_exit_2(tmp_path, args, files, field):
    for name, content in files.items():
        (tmp_path / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    p = run_cli(*args, "--out", tmp_path / "out", cwd=tmp_path)
    lines = [line for line in p.stderr.splitlines() if line.strip()]
    assert p.returncode == 2 and len(lines) == 1 and field in lines[0] and "Traceback" not in p.stderr, p.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "elsewhere").exists()


# -- the [sumo] table (ringsumo.sumo_settings) --------------------------------------------------------------
SUMO_KEYS = sorted(__import__("ringsumo.sumo_settings", fromlist=["FIELDS"]).FIELDS) + ["colour"]
any_toml = st.one_of(
    st.booleans(),
    st.integers(-5, 2**40),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.integers(-3, 30), max_size=4),
    st.lists(st.text(max_size=3), max_size=2),
    st.sampled_from(["idm", "eidm", "krauss", "idmm", "LC2013", "SL2015"]),
    st.sampled_from([0.25, 0.5, 0.3, 1, 2, 0.1]),
)


@given(st.dictionaries(st.sampled_from(SUMO_KEYS), any_toml, max_size=4))
@example({"human_model": ["idm"]})
@example({"lc_model": {"a": 1}})
@example({"seeds": [True]})
def test_sumo_table_loads_or_names_the_field(table):
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "s.toml"
        f.write_text('base = "sumo-twin"\n' + toml_document({}, {"sumo": table}))
        try:
            sc = load_scenario(str(f))
        except ConfigError as e:
            assert str(e).startswith("scenario.sumo") and "\n" not in str(e), str(e)
            return
        g = Path(d) / "back.toml"
        g.write_text(sc.to_toml())
        assert load_scenario(str(g)).sumo == sc.sumo


# -- sweep files ----------------------------------------------------------------------------------------------
SWEEP_VALUES = {
    "scenario": st.sampled_from(["sumo-twin", "paper"]),
    "controllers": st.lists(st.sampled_from(["fs", "idm", "pi", "none", "mpc"]), min_size=1, max_size=2),
    "n_av": st.lists(st.integers(0, 3), min_size=1, max_size=2),
    "mode": st.sampled_from(["optimize", "evaluate"]),
    "method": st.sampled_from(["local", "global", "multistart"]),
    "validate": st.one_of(st.booleans(), st.lists(st.integers(1, 3), max_size=2)),
    "params": st.dictionaries(st.sampled_from(["fs", "idm", "pi"]), st.lists(near_valid_numbers, max_size=8)),
    "grid": st.dictionaries(
        st.sampled_from(["human.a", "horizon_steps", "v_eq", "x"]), st.lists(near_valid_numbers, max_size=2)
    ),
}
SWEEP_KEYS = sorted(SWEEP_VALUES) + ["starts", "budget", "maxiter", "seed", "workers", "scheduler", "robustness"]


@given(
    st.lists(st.sampled_from(SWEEP_KEYS), max_size=4, unique=True).flatmap(
        lambda ks: st.fixed_dictionaries({k: st.one_of(SWEEP_VALUES.get(k, near_valid_numbers), anything) for k in ks})
    )
)
@example({"mode": "evaluate", "controllers": ["fs"], "params": {"fs": "x"}})
@example({"mode": "evaluate", "controllers": ["fs"], "params": {"fs": [[1.0]]}})
@example({"controllers": [1]})
@example({"controllers": [":x"]})
@example({"n_av": [True]})
@example({"robustness": "no"})
@example({"budget": True})
@example({"validate": [1.5]})
@example({"scheduler": 5})
@example({"av_placement": 5})
@example({"grid": {"human.a": [[0.8]]}})
@example({"grid": {"": [datetime.date(2000, 1, 1)]}})  # crashed the points' JSON digest
def test_any_sweep_file_loads_or_names_the_field(table):
    from ringsumo.sweep import load_sweep

    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "s.toml"
        f.write_text(toml_document({}, {"sweep": table}))
        try:
            spec = load_sweep(f)
        except ConfigError as e:
            _one_line(e, "sweep", "scenario", "controller")
            return
        assert spec.controllers and all(k >= 1 for k in spec.n_av)


@pytest.mark.parametrize(
    "table, field",
    [
        ({"controllers": []}, "sweep.controllers"),  # a sweep of no points
        ({"controllers": [":x"]}, "sweep.controllers"),  # ValueError from importlib
        ({"mode": "evaluate", "controllers": ["fs"], "params": {"fs": "x"}}, "sweep.params.fs"),  # ValueError
        ({"n_av": [True]}, "sweep.n_av[0]"),  # true is no AV count (the element named: ringsumo.fields.check)
        ({"validate": [1.5]}, "sweep.validate[0]"),  # validated nothing, silently
        ({"robustness": "no"}, "sweep.robustness"),  # bool("no") is True
        ({"scheduler": 5}, "sweep.scheduler"),
    ],
)
def test_sweep_values_once_taken_or_crashing_are_one_line(tmp_path, table, field):
    from ringsumo.sweep import load_sweep

    f = tmp_path / "s.toml"
    f.write_text(toml_document({}, {"sweep": table}))
    with pytest.raises(ConfigError) as e:
        load_sweep(f)
    _one_line(e.value, "sweep")
    assert e.value.field == field


def test_a_huge_seed_count_names_the_field():
    """Found by Hypothesis: `seeds = N` expanded 0 .. N-1 before any bound, and a huge N ran out of memory."""
    from ringsumo.errors import ConfigError
    from ringsumo.sumo_settings import MAX_SEEDS, settings_from_dict

    with pytest.raises(ConfigError, match=r"scenario\.sumo\.seeds.*\[1, 10000\]"):
        settings_from_dict({"seeds": 10**15})
    assert len(settings_from_dict({"seeds": MAX_SEEDS}).seeds) == MAX_SEEDS


def test_errors_cross_a_process_pool_as_themselves():
    """Bad input found in a worker (the pipeline's, a sweep's, ``warm``'s) reaches the parent as the same
    ConfigError, one line naming the field, not as a BrokenProcessPool: each error pickles from its own
    arguments."""
    import multiprocessing
    import pickle
    from concurrent.futures import ProcessPoolExecutor

    from ringsumo.errors import ConfigError, Interrupted
    from ringsumo.scenario import load_scenario
    from ringsumo.sumo.runner import SumoStartError

    for e in (ConfigError("scenario.dt", "must be > 0"), Interrupted(15), SumoStartError("sumo ended", "its output")):
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is type(e) and str(back) == str(e) and vars(back) == vars(e)
    with pytest.raises(ConfigError) as here:
        load_scenario("paper", {"dt": -1.0})
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as ex:
        with pytest.raises(ConfigError) as there:
            ex.submit(load_scenario, "paper", {"dt": -1.0}).result()
    assert str(there.value) == str(here.value) and there.value.field == "scenario.dt"
