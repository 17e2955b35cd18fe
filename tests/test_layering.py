"""optimizer/ depends on ringsumo's model layer only; the model layer knows nothing of SUMO, optimizer or CLI."""

import ast
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODEL_LAYER = (
    "ringsumo.scenario",
    "ringsumo.models",
    "ringsumo.dynamics",
    "ringsumo.ring",
    "ringsumo.kernels",
    "ringsumo.lanes",
    "ringsumo.soa",
    "ringsumo._jit",
    "ringsumo.errors",
    "ringsumo.metrics",
    "ringsumo.geometry",  # ring or road: what depends on the shape, chosen once (imports no SUMO)
    "ringsumo.sumo_settings",  # the [sumo] table: plain data, read by the SUMO coupling, imports no SUMO
)


def within(mod, packages) -> bool:
    """``mod`` is one of ``packages`` or inside one (ringsumo.sumo_settings is not inside ringsumo.sumo)."""
    return any(mod == p or mod.startswith(p + ".") for p in packages)


def _imports(path: Path, package: str):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative to ``package``, the module's own name ("pkg.x" for a module x of pkg)
                base = package.split(".")
                base = base[: len(base) - node.level]
                yield ".".join(base + ([node.module] if node.module else []))
            else:
                yield node.module


def test_optimizer_imports_only_the_model_layer():
    for f in (ROOT / "optimizer").glob("*.py"):
        for mod in _imports(f, "ringsumo.optimizer.x"):
            if within(mod, ("ringsumo",)) and not within(mod, ("ringsumo.optimizer",)):
                assert within(mod, MODEL_LAYER), f"{f.name} imports {mod}"


def test_nothing_imports_a_top_level_optimizer():
    """The optimiser installs as ringsumo.optimizer; importing it as `optimizer` too would load it twice."""
    for folder in ("ringsumo", "optimizer", "tests", "benchmarks", "examples"):
        for f in (ROOT / folder).rglob("*.py"):
            for mod in _imports(f, "x.x"):
                assert mod is None or mod.split(".")[0] != "optimizer", f"{f} imports {mod}"


APPLICATION_LAYER = ("ringsumo.cli", "ringsumo.jobs", "ringsumo.pipeline", "ringsumo.sweep", "ringsumo.api")


def _modules(folder: Path, package: str):
    """(file, its module name, the package its relative imports start from) for every module under a folder."""
    for f in folder.rglob("*.py"):
        parts = f.relative_to(folder).with_suffix("").parts
        inner = parts[:-1] if parts[-1] == "__init__" else parts
        yield f, ".".join((package, *inner)), ".".join((package, *parts[:-1], "x"))


def test_only_the_application_layer_imports_the_cli():
    """Folders, not file lists: anything in ringsumo/ outside the application layer never imports the CLI,
    the jobs, the pipeline or the sweeps (they join the simulator, the optimiser and SUMO)."""
    for f, here, pkg in _modules(ROOT / "ringsumo", "ringsumo"):
        if within(here, APPLICATION_LAYER) or here in ("ringsumo", "ringsumo.__main__"):
            continue  # the package's front door (the API) and `python -m ringsumo` open onto the CLI layer
        for mod in _imports(f, pkg):
            assert not within(mod or "", APPLICATION_LAYER), f"{f.relative_to(ROOT)} imports {mod}"


def test_model_layer_imports_no_sumo_optimizer_or_cli():
    for name in MODEL_LAYER:
        p = ROOT / name.replace(".", "/")
        files = list(p.glob("*.py")) if p.is_dir() else [p.with_suffix(".py")]
        for f in files:
            pkg = name + ".x" if p.is_dir() else name
            for mod in _imports(f, pkg):
                assert not within(
                    mod,
                    (
                        "ringsumo.optimizer",
                        "optimizer",
                        "ringsumo.sumo",
                        "ringsumo.cli",
                        "ringsumo.jobs",
                        "ringsumo.pipeline",
                        "libsumo",
                    ),
                ), f"{f} imports {mod}"


def test_every_kernel_lives_in_a_core_source():
    """ringsumo._jit flushes numba's cache when a core source changes: it must know every kernel's file."""
    import ringsumo.optimizer.adjoint  # noqa: F401  (registers the optimizer's kernels)
    from ringsumo import _jit, warm  # noqa: F401

    files = {p.resolve() for p in _jit.core_files()}
    assert _jit._KERNELS
    for d in _jit._KERNELS:
        assert Path(d.py_func.__code__.co_filename).resolve() in files, d.py_func.__qualname__


def test_every_kernel_file_has_its_own_cache_stamp():
    """The stamp is per source file: with one per cache folder, the second file of a folder kept stale entries."""
    import ringsumo.optimizer.adjoint  # noqa: F401
    from ringsumo import _jit

    digest = _jit._digest()
    for d in _jit._KERNELS:
        folder = Path(d._cache._cache_path)
        stem = Path(d.py_func.__code__.co_filename).stem
        if os.access(folder, os.W_OK):
            assert (folder / f"ringsumo-core-{stem}-{digest}.stamp").exists(), d.py_func.__qualname__


def test_geometry_is_asked_not_branched_on():
    """What depends on the shape (ring or road) is the geometry object's (ringsumo.geometry, Scenario.geo):
    no module branches on the geometry's name or on ``is_road``; each geometry has its SUMO network."""
    from ringsumo.geometry import GEOMETRIES
    from ringsumo.sumo.netgen import NETWORKS

    assert set(NETWORKS) == set(GEOMETRIES)
    for f in (ROOT / "ringsumo").rglob("*.py"):
        text = f.read_text()
        assert ".is_road" not in text, f"{f.relative_to(ROOT)} branches on is_road: ask sc.geo"
        assert 'geometry == "road"' not in text, f"{f.relative_to(ROOT)} branches on the geometry's name"
