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
    "ringsumo._jit",
    "ringsumo.errors",
    "ringsumo.metrics",
)


def _imports(path: Path, package: str):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                yield ".".join(base + ([node.module] if node.module else []))
            else:
                yield node.module


def test_optimizer_imports_only_the_model_layer():
    for f in (ROOT / "optimizer").glob("*.py"):
        for mod in _imports(f, "ringsumo.optimizer.x"):
            if mod.startswith("ringsumo") and not mod.startswith("ringsumo.optimizer"):
                assert mod.startswith(MODEL_LAYER), f"{f.name} imports {mod}"


def test_nothing_imports_a_top_level_optimizer():
    """The optimiser installs as ringsumo.optimizer; importing it as `optimizer` too would load it twice."""
    for folder in ("ringsumo", "optimizer", "tests", "benchmarks", "examples"):
        for f in (ROOT / folder).rglob("*.py"):
            for mod in _imports(f, "x.x"):
                assert mod is None or mod.split(".")[0] != "optimizer", f"{f} imports {mod}"


def test_model_layer_imports_no_sumo_optimizer_or_cli():
    for name in MODEL_LAYER:
        p = ROOT / name.replace(".", "/")
        files = list(p.glob("*.py")) if p.is_dir() else [p.with_suffix(".py")]
        for f in files:
            pkg = name + ".x" if p.is_dir() else name
            for mod in _imports(f, pkg):
                assert not mod.startswith(
                    (
                        "ringsumo.optimizer",
                        "optimizer",
                        "ringsumo.sumo",
                        "ringsumo.cli",
                        "ringsumo.jobs",
                        "ringsumo.pipeline",
                        "libsumo",
                    )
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
