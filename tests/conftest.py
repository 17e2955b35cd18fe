import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Property-based tests (tests/test_inputs.py): a bounded number of examples each, no per-example deadline (the
# machine is shared and a first call may compile), so the quick suite stays about a minute. HYPOTHESIS_PROFILE=
# thorough runs many more examples, for a search before a release: python -m pytest tests/test_inputs.py.
settings.register_profile(
    "quick", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True
)
settings.register_profile("thorough", parent=settings.get_profile("quick"), max_examples=2000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "quick"))


def flow_over_seeds(scenarios, tmp_path, controller: str = "none", params=()):
    """Validate each scenario (one a seed, where SUMO and the internal simulator draw their own numbers) with no
    control, or with ``controller`` at ``params``: rows of (internal mean speed, SUMO's, internal speed spread,
    SUMO's) [m/s]. Every run is safe."""
    import numpy as np

    from ringsumo.sumo import netgen
    from ringsumo.sumo.validate import validate

    rows = []
    for k, sc in enumerate(scenarios):
        assert not sc.twin
        d = netgen.write_scenario_files(sc, tmp_path / f"{controller}{k}")["sumocfg"].parent
        res = validate(sc, controller, np.asarray(params, dtype=float), d)
        assert res.safe, res.failures
        i, s = res.internal, res.sumo
        rows.append([i["mean_speed"], s["mean_speed"], i["speed_std"], s["speed_std"]])
    return np.array(rows)


def assert_same_flow(R, standard_errors: float = 4.0):
    """The mean speed and the speed spread of :func:`flow_over_seeds`' rows agree between the simulators within
    ``standard_errors`` standard errors of their difference over the seeds."""
    import numpy as np

    m = R.shape[0]
    for k in (0, 2):
        internal, sumo = R[:, k], R[:, k + 1]
        se = np.sqrt(internal.var(ddof=1) / m + sumo.var(ddof=1) / m)
        assert abs(internal.mean() - sumo.mean()) <= standard_errors * se + 1e-9, (k, internal, sumo)


STRICT_XML_HINT = "a file the project writes must be well-formed XML (sumolib.xml.parse and SUMO's tools parse it)"


def parse_xml_strictly(path):
    """The root element of an XML file, read by a strict (non-validating) parser, ElementTree: unlike
    sumolib.xml.parse_fast, which matches lines by regular expression, it rejects a file that is not well-formed
    (a "--" inside a comment, a forbidden character, an unclosed element)."""
    import xml.etree.ElementTree as ET

    try:
        return ET.parse(path).getroot()
    except ET.ParseError as e:
        raise AssertionError(f"{path}: {e}; {STRICT_XML_HINT}") from None


ROOT = Path(__file__).resolve().parents[1]


def cli_env(path=()):
    """The environment of a command run from the tests: this checkout first on the path (then ``path``)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *map(str, path), env.get("PYTHONPATH", "")])
    return env


def run_doc_example(containing: str = "", doc: str = "README.md") -> dict:
    """Execute the first Python example of ``doc`` (the README, or a page of docs/) that contains
    ``containing``, as it stands; its namespace."""
    import re

    blocks = [b for b in re.findall(r"```python\n(.*?)```", (ROOT / doc).read_text(), re.S) if containing in b]
    assert blocks, f"{doc} has a Python example with {containing!r}"
    namespace: dict = {}
    exec(compile(blocks[0], doc, "exec"), namespace)
    return namespace


def run_cli(*args, cwd=None, path=()):
    """Run the real command line in a fresh interpreter (exit codes and stderr as a user sees them)."""
    return subprocess.run(
        [sys.executable, "-m", "ringsumo", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        env=cli_env(path),
        timeout=900,
    )


def start_cli(*args, cwd=None):
    """The real command started in a fresh interpreter, its output piped (for tests that signal or wait)."""
    return subprocess.Popen(
        [sys.executable, "-m", "ringsumo", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=cwd or ROOT,
        env=cli_env(),
    )


def run_cli_here(*args, cwd=None, path=()):
    """The command line's ``main`` called in this process, its exit status and output captured as a user would see
    them (``main`` is written to be called from Python: it returns the status, prints one line on an error and
    leaves the caller's signal handlers as they were). A fresh interpreter costs a second or more a call (imports,
    loading the cached kernels again); the tests that need one (signals, the module entry, a first compile, the
    import path) call :func:`run_cli`. With ``path`` (an import path for a plug-in) this is :func:`run_cli`."""
    import contextlib
    import io

    if path:
        return run_cli(*args, cwd=cwd, path=path)
    from ringsumo.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(cwd or ROOT)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main([str(a) for a in args])
            except SystemExit as e:  # argparse's usage errors (2), --help and --version (0)
                status = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
                if isinstance(e.code, str):
                    print(e.code, file=sys.stderr)
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(["ringsumo", *map(str, args)], status, out.getvalue(), err.getvalue())


@pytest.fixture
def cli():
    return run_cli_here
