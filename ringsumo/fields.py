"""The configuration's fields as data: a :class:`Field` says what one field of a scenario, of its ``[sumo]`` table
or of a sweep file is (its type, unit, default, allowed values and meaning), and :func:`check` holds a value to
it. A table of them (``scenario.SCENARIO_FIELDS``, ``sumo_settings.SUMO_FIELDS``, ``sweep.spec.SWEEP_FIELDS``)
is what the validator walks (:func:`check_table`) and what the documentation's field reference is written from
(docs/hooks/reference.py). What one field cannot say alone (a gap that depends on the length and the number of
vehicles, AV indices below the vehicle count) is a :class:`Rule`: code, listed beside the table with a sentence
that the reference prints.

A bad value is a :class:`~ringsumo.errors.ConfigError` naming the field and what it must be, one line, as every
check of the configuration reports it (the CLI: that line on stderr, exit status 2). A leaf: it imports
nothing of ringsumo but the shared predicates and the error, so that every validator can import it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

from .checks import integer, number
from .errors import ConfigError


class _NoDefault:
    def __repr__(self) -> str:
        return "NO_DEFAULT"


NO_DEFAULT: Any = _NoDefault()  # a field every file must give (an element of a list, a nested table's entry)
UNITLESS = ("", "-")  # a count or a ratio: no unit in the messages


@dataclass(frozen=True)
class When:
    """Where a field is read, and so checked: ``test(values)`` on the table's values (the rows above it in the
    table are checked already); ``text`` says it in the reference ("road, stop-and-go profile")."""

    text: str
    test: Callable[[Any], bool]


@dataclass(frozen=True)
class Field:
    """One field: its ``name``, Python ``type`` (or a tuple of the types it may have), a one-line ``meaning``,
    ``default`` and ``unit`` ("-" for a count or a ratio), and what it allows: a range (``lower`` / ``upper``,
    each end closed unless ``*_open``) or ``choices``.

    Containers: a list (``list``, as TOML reads one; ``tuple`` in a frozen dataclass, which must hash) whose
    elements are each ``items``, at least ``min_items`` of them, none twice if ``unique``; a table (``dict``; in
    a frozen dataclass, with ``pairs``, a tuple of (name, value) pairs) whose values are each ``items`` and whose
    names are ``keys`` (None: any); a nested table, a dataclass ``type`` whose own fields are ``fields``.
    ``optional``: None is allowed too (the field is then derived from others). ``when``: checked only there."""

    name: str
    type: Any
    meaning: str
    default: Any = NO_DEFAULT
    unit: str = ""
    lower: float | None = None
    upper: float | None = None
    lower_open: bool = False
    upper_open: bool = False
    choices: tuple = ()
    optional: bool = False
    items: Field | None = None
    min_items: int = 0
    unique: bool = False
    keys: tuple[str, ...] | None = None
    pairs: bool = False
    fields: tuple[Field, ...] = ()
    when: When | None = None

    @property
    def is_table(self) -> bool:
        return self.type is dict or self.pairs


@dataclass(frozen=True)
class Rule:
    """A check that reads several fields (or one field against another): ``check(values, need)`` calls
    ``need(ok, field, why)``, which raises the ConfigError naming the field; ``says`` is the sentence the
    reference prints under each of ``fields``."""

    fields: tuple[str, ...]
    says: str
    check: Callable[[Any, Callable[[bool, str, str], None]], None]


# -- what a field allows, in words: the messages and the reference say it the same way -------------------------


def number_text(x) -> str:
    """A bound as the messages write it: 2^31 rather than 2147483648, 0.5 and 2 rather than 0.50 and 2.0."""
    if integer(x) and x >= 2**16 and x & (x - 1) == 0:
        return f"2^{x.bit_length() - 1}"
    return f"{x:g}" if isinstance(x, float) else str(x)


def range_text(f: Field) -> str:
    """``in (0, 2]``, ``>= 0``, ``< 1``, or "" for a field without bounds."""
    lo = None if f.lower is None else number_text(f.lower)
    hi = None if f.upper is None else number_text(f.upper)
    if lo is not None and hi is not None:
        return f"in {'(' if f.lower_open else '['}{lo}, {hi}{')' if f.upper_open else ']'}"
    if lo is not None:
        return f"{'>' if f.lower_open else '>='} {lo}"
    if hi is not None:
        return f"{'<' if f.upper_open else '<='} {hi}"
    return ""


def unit_text(unit: str) -> str:
    """The unit after a bound: plain for one of letters and a slash (``2 s``, ``15 m/s``); in brackets where it
    could be read as part of the number (``0 [1/g]``) or its powers make it long (``0 [m^2/s^4]``)."""
    if unit in UNITLESS:
        return ""
    if unit[0].isdigit() or "^" in unit.split("/")[0]:
        return f" [{unit}]"
    return f" {unit}"


def describe(f: Field, plural: bool = False) -> str:
    """What ``f`` must be, as the message after "must be" says it: "an integer in [1, 4]", "in [0, 1]", "a
    number >= 0 [1/g]", "one of idm, krauss", "a list of integers in [0, 2^31)"; ``plural``: of each element
    of a list ("integers in [0, 2^31)")."""
    if isinstance(f.type, tuple):
        return ", or ".join(describe(dataclasses.replace(f, type=t), plural) for t in f.type)
    bounds = range_text(f)
    unit = unit_text(f.unit) if bounds else ""
    if f.choices:
        return "one of " + ", ".join(map(str, f.choices))
    if f.type is bool:
        return "true or false"
    if f.type is int:
        return ("integers" if plural else "an integer") + (f" {bounds}" if bounds else "") + unit
    if f.type is float:
        if f.lower is not None and f.upper is not None and not plural:
            return bounds + unit
        return ("numbers" if plural else "a number") + (f" {bounds}" if bounds else "") + unit
    if f.type is str:
        return "strings" if plural else "a string"
    if f.is_table:
        text = "tables" if plural else "a table"
        text += f" of {describe(f.items, plural=True)}" if f.items else ""
        return text + (f" named {', '.join(f.keys)}" if f.keys is not None else "")
    if f.type in (list, tuple):
        text = ("non-empty lists" if plural else "a non-empty list") if f.min_items else "lists" if plural else "a list"
        return text + (f" of {describe(f.items, plural=True)}" if f.items else "")
    if f.fields:
        return ("tables" if plural else "a table") + " of " + ", ".join(g.name for g in f.fields)
    return f"a {getattr(f.type, '__name__', f.type)}"


def type_text(f: Field) -> str:
    """The type column of the reference: int, float, str, bool, list of int, table, float or none."""
    if isinstance(f.type, tuple):
        text = " or ".join(type_text(dataclasses.replace(f, type=t, optional=False)) for t in f.type)
    elif f.is_table or f.fields:
        text = "table"
    elif f.type in (list, tuple):
        text = "list" + (f" of {type_text(f.items)}" if f.items else "")
    else:
        text = getattr(f.type, "__name__", str(f.type))
    return text + (" or none" if f.optional else "")


def allowed_text(f: Field) -> str:
    """The allowed column of the reference: the range or the choices, without the type ("(0, 2]", ">= 0",
    "one of ..."); "" where the type says all (a string, a nested table)."""
    if isinstance(f.type, tuple) or f.choices or f.type is bool:
        return describe(f)
    if f.type in (int, float):
        return range_text(f).removeprefix("in ") or ("any integer" if f.type is int else "any number")
    parts = ["non-empty"] if f.min_items else []
    if f.items is not None:
        each = describe(f.items) if f.items.type in (list, tuple, dict) else allowed_text(f.items)
        if each and not each.startswith("any "):
            parts.append(f"each {each}")
    if f.unique:
        parts.append("no repeats")
    if f.keys is not None:
        parts.append("names " + ", ".join(f.keys))
    return "; ".join(parts)


# -- the checks -------------------------------------------------------------------------------------------------


def _fits(f: Field, value) -> bool:
    """The value has the field's type and lies in its range or among its choices (a scalar or a list)."""
    if isinstance(f.type, tuple):
        return any(_fits(dataclasses.replace(f, type=t), value) for t in f.type)
    if f.choices:
        return isinstance(value, f.type) and value in f.choices
    if f.type is int:
        ok = integer(value)
    elif f.type is float:
        ok = number(value)
    elif f.type in (list, tuple) and not f.pairs:
        return isinstance(value, f.type) and len(value) >= f.min_items
    else:
        return isinstance(value, f.type)
    if not ok:
        return False
    if f.lower is not None and not (value > f.lower if f.lower_open else value >= f.lower):
        return False
    return f.upper is None or (value < f.upper if f.upper_open else value <= f.upper)


def _entries(f: Field, value, name: str) -> list[tuple[str, Any]]:
    """A table's (name, value) entries: a dict's items, or a tuple of pairs, each name once."""
    if f.type is dict and not f.pairs:
        return list(value.items())
    if not all(isinstance(kv, tuple) and len(kv) == 2 and isinstance(kv[0], str) for kv in value):
        raise ConfigError(name, f"must be {describe(f)}, as (name, value) pairs (got {value!r})")
    names = [k for k, _ in value]
    twice = next((k for k in names if names.count(k) > 1), None)
    if twice is not None:
        raise ConfigError(name, f"names {twice} twice")
    return list(value)


def check(f: Field, value, where: str = "") -> None:
    """``value`` held to ``f``: a ConfigError ``{where}{name}: must be ... (got value)`` if it does not fit; a
    list's element, a table's entry and a nested table's field named by themselves (``seeds[2]``,
    ``human_variation.v0``, ``human.a``)."""
    name = where + f.name
    if value is None and f.optional:
        return
    if not _fits(f, value):
        raise ConfigError(name, f"must be {describe(f)} (got {value!r})")
    if isinstance(f.type, tuple):  # the first type it has: a list's elements are checked as a list's
        f = dataclasses.replace(f, type=next(t for t in f.type if _fits(dataclasses.replace(f, type=t), value)))
    if f.is_table:
        for k, v in _entries(f, value, name):
            if f.keys is not None and k not in f.keys:
                raise ConfigError(f"{name}.{k}", f"unknown name; allowed: {', '.join(f.keys)}")
            if f.items is not None:
                check(dataclasses.replace(f.items, name=k), v, name + ".")
    elif f.type in (list, tuple):
        if f.items is not None:
            for i, x in enumerate(value):
                check(dataclasses.replace(f.items, name=f"[{i}]"), x, name)
        if f.unique and len(set(value)) != len(value):
            raise ConfigError(name, f"must not repeat a value (got {list(value)!r})")
    elif f.fields:
        check_table(value, f.fields, name + ".")


def value_of(values, f: Field):
    """The field's value: an attribute of a dataclass, or a key of a dict (a file's table), its default where
    the file leaves it out."""
    if isinstance(values, dict):
        return values.get(f.name, None if f.default is NO_DEFAULT else f.default)
    return getattr(values, f.name)


def check_table(values, fields: tuple[Field, ...], where: str = "") -> None:
    """Every field of ``fields`` in ``values`` (a dataclass or a dict), in the table's order; a field with a
    ``when`` only where it holds."""
    for f in fields:
        if f.when is None or f.when.test(values):
            check(f, value_of(values, f), where)


def need_for(where: str) -> Callable[[bool, str, str], None]:
    """The ``need(ok, field, why)`` a :class:`Rule` is handed: a ConfigError ``{where}{field}: {why}`` unless ok."""

    def need(ok: bool, fld: str, why: str) -> None:
        if not ok:
            raise ConfigError(f"{where}{fld}", why)

    return need


def check_rules(values, rules: tuple[Rule, ...], where: str = "") -> None:
    """Each rule in turn (a later one may rely on what an earlier one checked)."""
    need = need_for(where)
    for rule in rules:
        rule.check(values, need)


def defaults_of(cls) -> dict[str, Any]:
    """A dataclass's defaults by field name (a default_factory called): what a table's defaults must equal."""
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out
