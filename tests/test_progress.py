"""Progress and logging (ringsumo.progress): the library is silent unless asked, ``progress=True`` shows the
work, ``-q`` silences the progress lines and ``-v`` adds debug lines on the real commands, a terminal gets a bar
with the total and the time left, and a worker process's lines reach the parent."""

import fcntl
import io
import logging
import multiprocessing
import os
import pty
import re
import struct
import termios
from concurrent.futures import ProcessPoolExecutor

import pytest

import ringsumo
from ringsumo import progress

SHORT = ["--set", "warmup_steps=200", "--set", "horizon_steps=200", "--no-figures"]
LOCAL = ["--controller", "idm", "--method", "local", "--maxiter", "2"]


def _optimize(**kw):
    sc = ringsumo.load_scenario("paper", warmup_steps=200, horizon_steps=200)
    return ringsumo.optimize(sc, "idm", method="local", maxiter=2, **kw)


def test_the_library_prints_nothing_unless_asked(capsys):
    _optimize()  # loads (or compiles) the kernels: a first compile says so on stderr (ringsumo._jit)
    capsys.readouterr()
    o = _optimize()
    assert o.nit >= 1
    assert capsys.readouterr() == ("", "")
    _optimize(progress=True)
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if " iter " in ln]
    assert out == "" and len(lines) == o.nit, err
    assert re.search(r"\[paper idm\] iter +1  objective .* m/s  \(\d+ s left\)$", lines[0]), lines[0]
    assert progress.handler() is None  # the handler was the call's only


def test_progress_true_leaves_a_configured_logging_alone(capsys):
    """A program that logs ringsumo itself gets the records once, through its own handler."""
    buf = io.StringIO()
    h = logging.StreamHandler(buf)
    log = logging.getLogger("ringsumo")
    log.addHandler(h)
    log.setLevel(logging.INFO)
    try:
        _optimize(progress=True)
    finally:
        log.removeHandler(h)
        log.setLevel(logging.NOTSET)
    assert buf.getvalue().count("[paper idm] iter   1 ") == 1
    assert capsys.readouterr().err == ""  # not a second time on stderr


def test_quiet_silences_the_progress_and_verbose_adds_debug_lines(cli, tmp_path):
    runs = {}
    for name, flag in (("normal", []), ("quiet", ["-q"]), ("verbose", ["-v"])):
        p = cli("optimize", *LOCAL, *SHORT, "--out", tmp_path / name, *flag)
        assert p.returncode == 0, p.stderr
        runs[name] = p
    normal = runs["normal"].stderr.splitlines()
    assert any(" iter   1" in ln for ln in normal) and not any(ln.startswith("debug ") for ln in normal)
    quiet = runs["quiet"].stderr.splitlines()
    assert quiet and all("warning" in ln for ln in quiet), quiet  # two iterations do not converge: it says so
    assert runs["quiet"].stdout == runs["normal"].stdout.replace("normal", "quiet")
    verbose = runs["verbose"].stderr.splitlines()
    assert any(" iter   1" in ln for ln in verbose)
    debug = [ln for ln in verbose if ln.startswith("debug ringsumo.")]
    assert any(ln.startswith("debug ringsumo.cli: ringsumo_version=") for ln in debug), verbose
    assert any(ln.startswith("debug ringsumo.io: wrote ") and "results.json" in ln for ln in debug), verbose


def test_quiet_and_verbose_exclude_each_other(cli, tmp_path):
    p = cli("simulate", *SHORT, "-q", "-v", "--out", tmp_path / "x")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--verbose" in p.stderr, p.stderr
    assert not (tmp_path / "x").exists()


def test_a_terminal_gets_a_bar_with_the_total_and_the_time_left():
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal's 24 x 100
    log = logging.getLogger("ringsumo.test")
    with open(slave, "w", closefd=True) as tty:
        with progress.to_stderr(progress.NORMAL, stream=tty) as h:
            assert h.terminal
            with progress.Task(log, "search", 10, "rollouts") as task:
                for k in range(1, 4):
                    task.update(k, f"line {k}", status=f"best {k}")
                log.info("a line above the bar")
            assert h.bars == 0
        tty.flush()
        text = os.read(master, 65536).decode(errors="replace")
    os.close(master)
    assert "search" in text and "3/10" in text and "rollouts" in text and "best 3" in text, text
    assert re.search(r"<\d\d:\d\d", text), text  # tqdm's time left
    assert "a line above the bar" in text
    assert "line 1" not in text  # on a terminal the plain lines are debug ones


def test_plain_lines_say_the_time_left_where_there_is_no_terminal():
    buf = io.StringIO()
    log = logging.getLogger("ringsumo.test")
    with progress.to_stderr(progress.NORMAL, stream=buf):
        with progress.Task(log, "points", 4, "points") as task:
            task.update(1, "point 1 done")
            task.update(2)  # no line for this one
            task.update(3, "point 3 done")
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2 and all(re.fullmatch(r"point \d done  \(\d+ s left\)", ln) for ln in lines), lines


def _log_in_worker(k: int) -> int:
    log = logging.getLogger("ringsumo.test")
    log.info(f"worker {os.getpid()} says {k}")
    log.debug("a debug line the parent did not ask for")
    return os.getpid()


@pytest.mark.parametrize("level", [progress.NORMAL, progress.QUIET])
def test_a_worker_process_logs_through_the_parent(level):
    buf = io.StringIO()
    ctx = multiprocessing.get_context("spawn")
    with progress.to_stderr(level, stream=buf), progress.from_workers(ctx) as logs:
        with ProcessPoolExecutor(1, mp_context=ctx, initializer=progress.worker_init, initargs=logs) as ex:
            pid = ex.submit(_log_in_worker, 7).result()
    assert pid != os.getpid()
    if level == progress.NORMAL:
        assert buf.getvalue() == f"worker {pid} says 7\n"
    else:
        assert buf.getvalue() == ""
