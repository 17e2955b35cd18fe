"""pandas for the typed results' ``to_frame()``: an optional extra (``pip install "ringsumo[pandas]"``),
imported only when a frame is asked for, so that nothing else in ringsumo needs it."""

from __future__ import annotations

from types import ModuleType

EXTRA = "pandas"  # pyproject's optional extra that brings pandas


def pandas() -> ModuleType:
    """The pandas module, or an ImportError that names the extra to install."""
    try:
        import pandas
    except ImportError as e:
        raise ImportError(f'to_frame() needs pandas: pip install "ringsumo[{EXTRA}]" (or pip install pandas)') from e
    return pandas
