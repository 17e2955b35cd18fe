"""The kernels are compiled per choice (ringsumo.kernels.Choice: flavour, IDM form, geometry), and the controller
reaches them as a function value: an unknown choice fails in Python, in one line naming the choices, before
anything compiles; the kernels hold no run-time dispatch (the branches on a choice's codes are pruned before
numba types them); one kernel serves every controller."""

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ringsumo import kernels
from ringsumo.errors import ConfigError
from ringsumo.models.controllers import CONTROLLERS
from ringsumo.optimizer import adjoint, loss
from ringsumo.ring import Ring, RingSystem
from ringsumo.scenario import BUILTINS

UNKNOWN = 7  # no flavour, IDM form or geometry has this code
KNOWN = kernels.Choice(0, 0, kernels.RING)
FACTORIES = [
    kernels.rollout,
    kernels.gaps,
    kernels.advance_with,
    kernels.command_speeds,
    loss.horizon_loss,
    adjoint.loss_and_grad_rings,
]


@pytest.mark.parametrize("field", range(3))
@pytest.mark.parametrize("factory", FACTORIES, ids=lambda f: f.__name__)
def test_an_unknown_choice_fails_before_compiling_naming_the_choices(factory, field):
    choice = list(KNOWN)
    choice[field] = UNKNOWN
    with pytest.raises(ConfigError, match="the choices are") as e:
        factory[tuple(choice)]
    assert "\n" not in str(e.value)
    assert tuple(choice) not in factory.made  # nothing was made for it


def test_a_system_refuses_an_unknown_geometry_when_it_is_built():
    class Odd(Ring):
        code = UNKNOWN

    with pytest.raises(ConfigError, match="geometry: no kernels for code 7"):
        RingSystem(4, 0.1, 5.0, "forward-euler", Odd(100.0), np.tile([30, 1, 2, 1, 1.5, 4], (4, 1)))


def test_the_cli_names_an_unknown_flavour_in_one_line_with_status_2(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "ringsumo",
            "simulate",
            "--scenario",
            "paper",
            "--set",
            "flavour=rk4",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "flavour" in lines[0] and "forward-euler" in lines[0], r.stderr
    assert not out.exists()  # nothing partial left behind


_PRUNED = textwrap.dedent(
    """
    import numpy as np
    from ringsumo import kernels, lanes
    from ringsumo.dynamics import sumo_ballistic, sumo_euler
    from ringsumo.models import idm, krauss
    from ringsumo.ring import run
    from ringsumo.scenario import BUILTINS
    r = run(BUILTINS["paper"].replace(warmup_steps=5, horizon_steps=5), "fs")
    d = kernels.rollout[r.system.choice]
    ir = "".join(d.inspect_llvm(s) for s in d.signatures)
    # what the ring on forward Euler does not run, never typed nor compiled: the lanes' arithmetic, SUMO's IDM
    # form, the other flavours' steps, the Krauss humans; and nothing of theirs called from the kernel's code
    never = [lanes.leader_gap, lanes.next_lane_rearmost, lanes.wrap, idm.idm_sumo, sumo_euler.step,
             sumo_ballistic.step, kernels.krauss_lanes, krauss.follow_speed, krauss.finalize]
    others = ("sumo_euler", "sumo_ballistic", "krauss")
    calls = [ln for ln in ir.splitlines() if ("call " in ln or "invoke " in ln) and any(o in ln for o in others)]
    print(sum(len(f.overloads) for f in never), len(calls), "no branch" in ir)
    """
)


def test_a_specialised_kernel_compiles_only_its_choice(tmp_path):
    """The forward-Euler ring's rollout, compiled in a fresh process from an empty cache of its own (a kernel
    loaded from the cache compiles nothing, which would prove nothing): the lanes' arithmetic, SUMO's IDM form,
    the other flavours' steps and the Krauss humans are never compiled, the IR calls none of them and holds no
    "no branch" fallback."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "RINGSUMO_QUIET_COMPILE": "1"}
    r = subprocess.run([sys.executable, "-c", _PRUNED], capture_output=True, text=True, check=True, env=env)
    assert r.stdout.split() == ["0", "0", "False"], r.stdout + r.stderr


def test_one_kernel_serves_every_controller():
    """Controllers are function values in the record: fs, linear, idm, pi and none run through the very same
    compiled rollout (one specialisation, one signature)."""
    sc = BUILTINS["paper"].replace(warmup_steps=10, horizon_steps=10)
    from ringsumo.ring import run

    for c in ("none", "fs", "linear", "idm", "pi"):
        run(sc, c)
    d = kernels.rollout[kernels.Choice(0, 0, kernels.RING)]
    assert len([s for s in d.signatures if "float64" in str(s[1])]) == 1
    assert set(CONTROLLERS) >= {"fs", "linear", "idm", "pi"}


_COMMAND_SPEED = textwrap.dedent(
    """
    import logging, sys
    logging.basicConfig(stream=sys.stderr, level=logging.INFO, format="%(message)s")  # as a program shows them
    import numpy as np
    from ringsumo.ring import RingSystem
    from ringsumo.scenario import BUILTINS
    s = RingSystem.from_scenario(BUILTINS["sumo-twin"])
    print(s.command_speed(np.ones(2), np.ones(2)))
    """
)


def test_a_compile_says_what_and_how_long_and_a_cached_kernel_says_nothing(tmp_path):
    """The first use of a kernel in an empty cache prints one line before it compiles (what, for which choice)
    and one after (how long); the next process loads it from the cache and prints nothing."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    env.pop("RINGSUMO_QUIET_COMPILE", None)
    first = subprocess.run([sys.executable, "-c", _COMMAND_SPEED], capture_output=True, text=True, env=env, check=True)
    lines = [ln for ln in first.stderr.splitlines() if ln.startswith("ringsumo: compil")]
    what = "the SUMO coupling's command speeds for sumo, sumo IDM, lanes"
    assert lines[0].startswith(f"ringsumo: compiling {what}, once"), first.stderr
    assert re.fullmatch(rf"ringsumo: compiled {what} in \d+\.\d s", lines[1]), first.stderr
    again = subprocess.run([sys.executable, "-c", _COMMAND_SPEED], capture_output=True, text=True, env=env, check=True)
    assert "ringsumo: compil" not in again.stderr and again.stdout == first.stdout


_EXTERNAL_SAME_KERNEL = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, sys.argv[1])
    from ringsumo import kernels
    from ringsumo.ring import run
    from ringsumo.scenario import BUILTINS
    sc = BUILTINS["sumo-twin"].replace(warmup_steps=10, horizon_steps=10)
    a = run(sc, "fs")
    d = kernels.rollout[a.system.choice]
    before = (len(d.signatures), d.inspect_llvm(d.signatures[0]))
    b = run(sc, "my_controller:CONTROLLER")  # an external controller: its own two functions, the same kernel
    print(before[0], len(d.signatures), before[1] == d.inspect_llvm(d.signatures[0]), b.v.shape == a.v.shape)
    """
)


def test_an_external_controller_runs_the_built_ins_kernel():
    """A controller from outside (examples/my_controller, by module path) compiles its own two functions and runs
    through the very compiled rollout FollowerStopper ran: no new signature, the same machine code."""
    src = Path(__file__).resolve().parents[1] / "examples" / "my_controller" / "src"
    r = subprocess.run([sys.executable, "-c", _EXTERNAL_SAME_KERNEL, str(src)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["1", "1", "True", "True"], r.stdout


_SHARED_COMPILE = textwrap.dedent(
    """
    import os, sys, time
    import numpy as np
    from ringsumo import kernels
    from ringsumo.ring import RingSystem
    from ringsumo.scenario import BUILTINS
    s = RingSystem.from_scenario(BUILTINS["paper"].replace(n_vehicles=6))
    d = kernels.gaps[s.choice]
    go = sys.argv[1]
    while not os.path.exists(go):  # both processes imported: they call the uncompiled kernel at once
        time.sleep(0.01)
    s.gaps(np.arange(6.0)[None, :] * 10.0)
    print(sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values()))
    """
)


def test_two_processes_needing_one_uncompiled_kernel_compile_it_once(tmp_path):
    """Two processes call the same kernel, uncompiled, at the same moment, with an empty cache of their own: one
    compiles it (a cache miss), the other waits for that compile and loads it (a hit), instead of compiling it
    too (ringsumo._jit.SharedCompileCache)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "RINGSUMO_QUIET_COMPILE": "1"}
    go = tmp_path / "go"
    procs = [
        subprocess.Popen([sys.executable, "-c", _SHARED_COMPILE, str(go)], stdout=subprocess.PIPE, text=True, env=env)
        for _ in range(2)
    ]
    go.touch()
    outs = [p.communicate(timeout=300)[0].split() for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert sorted(outs) == [["0", "1"], ["1", "0"]], outs  # (hits, misses) of each: one compile, one load


def test_a_compile_that_fails_leaves_no_lock_held(tmp_path, monkeypatch):
    """A kernel whose typing fails (here: called with a string) saves nothing; the lock its compile took is
    released, so another process needing that kernel is not held back by this one."""
    import fcntl

    import numba

    from ringsumo import _jit

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    src = tmp_path / "failing_kernel.py"
    src.write_text("def twice(x):\n    return x * 2.0\n")
    sys.path.insert(0, str(tmp_path))
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    # the kernel registers with the core's (ringsumo._jit._KERNELS); taken out again below, or the layering
    # tests that run after it in the same worker find a kernel outside the core's sources
    monkeypatch.setattr(_jit, "_KERNELS", list(_jit._KERNELS))
    try:
        import failing_kernel

        d = _jit.njit(failing_kernel.twice)
        assert isinstance(d._cache, _jit.SharedCompileCache)
        with pytest.raises(numba.core.errors.TypingError):
            d("a string")
        locks = list(Path(d._cache._cache_path).glob("*twice*.lock"))
        assert locks and not d._cache._held
        for lock in locks:
            with open(lock) as f:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)  # raises BlockingIOError where still held
        assert d(1.5) == 3.0  # and the kernel still compiles (its entry saved, its lock released)
        assert not d._cache._held
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("failing_kernel", None)
