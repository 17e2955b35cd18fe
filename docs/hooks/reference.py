"""MkDocs hook: the reference pages that must never be written by hand twice, generated at build time.

- ``reference/cli.md`` from the command line's own parser (``ringsumo.cli.build_parser``): every command, its
  usage, and every option with its help text, default and choices, as ``ringsumo CMD --help`` gives them.
- ``reference/scenario.md`` from the code that defines and validates a scenario: every field of
  ``Scenario``, its ``human`` table (``IDMParams``) and its ``[sumo]`` table (``SumoSettings``) with its type,
  default and unit (the unit is the ``[...]`` of the field's comment in the source), and its allowed values:
  the messages of the ``need(...)`` checks that validate the field (``scenario._validate``'s parts, the road's
  ``RoadGeometry.check``, ``sumo_settings._validate``), so a range changed in the code changes here.

tests/test_docs.py imports this file to check that every field and every command is listed.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import io
import re
import sys
import textwrap
import tokenize
import typing
from pathlib import Path

CLI_PAGE = "reference/cli.md"
SCENARIO_PAGE = "reference/scenario.md"


# -- the command line ------------------------------------------------------------------------------------------


def _cell(text: str) -> str:
    """Text for one Markdown table cell: one line, pipes escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _option_rows(parser: argparse.ArgumentParser) -> list[str]:
    formatter = parser._get_formatter()
    rows = []
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
            continue
        if action.option_strings:
            name = ", ".join(f"`{s}`" for s in action.option_strings)
            if action.nargs != 0:
                name += f" `{formatter._format_args(action, formatter._get_default_metavar_for_optional(action))}`"
        else:
            name = f"`{formatter._get_default_metavar_for_positional(action)}`"
        help_text = formatter._expand_help(action) if action.help else ""
        default = action.default
        shown = "" if default in (None, argparse.SUPPRESS, False, []) or action.nargs == 0 else f"`{default}`"
        choices = ", ".join(f"`{c}`" for c in action.choices) if action.choices else ""
        rows.append(f"| {_cell(name)} | {_cell(help_text)} | {_cell(shown)} | {_cell(choices)} |")
    return rows


def cli_markdown() -> str:
    """The CLI reference page: ``ringsumo``'s options, then each command in ``ringsumo --help``'s order."""
    from ringsumo.cli import build_parser

    parser = build_parser()
    commands = _subparsers(parser)
    out = [
        "# Command line",
        "",
        "Generated from the parser when the site is built (`docs/hooks/reference.py`): it is what",
        "`ringsumo COMMAND --help` prints, laid out as tables. `python -m ringsumo ...` runs the same commands.",
        "",
        "```text",
        parser.format_usage().strip(),
        "```",
        "",
        "| option | what it does | default | choices |",
        "|---|---|---|---|",
        *_option_rows(parser),
        "",
        "| command | what it does |",
        "|---|---|",
    ]
    helps = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
    out += [f"| [`{name}`](#{name}) | {_cell(helps.get(name, ''))} |" for name in commands]
    for name, sub in commands.items():
        out += ["", f"## {name}", ""]
        if sub.description:
            out += [textwrap.dedent(sub.description).strip(), ""]
        out += ["```text", sub.format_usage().strip(), "```", ""]
        rows = _option_rows(sub)
        if rows:
            out += ["| option | what it does | default | choices |", "|---|---|---|---|", *rows]
        if sub.epilog:
            out += ["", textwrap.dedent(sub.epilog).strip()]
    return "\n".join(out) + "\n"


# -- the scenario fields ---------------------------------------------------------------------------------------


def _field_comments(cls) -> dict[str, str]:
    """Each dataclass field's comment in the source: the comment on its line, after the comment block just above
    it (section rules like ``# -- the open road --`` excepted)."""
    source = textwrap.dedent(inspect.getsource(cls))
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
    lines = source.splitlines()
    out = {}
    names = {f.name for f in dataclasses.fields(cls)}
    for i, line in enumerate(lines, start=1):
        m = re.match(r"\s+(\w+)\s*:", line)
        if not m or m.group(1) not in names:
            continue
        above = []
        j = i - 1
        while j >= 1 and lines[j - 1].strip().startswith("#"):
            above.insert(0, comments.get(j, ""))
            j -= 1
        kept, in_rule = [], False
        for c in above:  # a section rule (# -- the open road ... --) may run over several lines
            in_rule = in_rule or c.startswith("--")
            if not in_rule:
                kept.append(c)
            if in_rule and c.endswith("--"):
                in_rule = False
        above = kept
        out[m.group(1)] = " ".join([*above, comments.get(i, "")]).strip()
    return out


def _unit(comment: str) -> str:
    """The unit a field's comment gives in brackets (``[m/s]``, ``[-]``), else empty."""
    m = re.search(r"\[([^\]\[]*(?:/|\bm\b|\bs\b|-)[^\]\[]*)\]", comment)
    return m.group(1) if m else ""


def _render_message(node: ast.expr, env: dict) -> str:
    """The text of a check's message (a string or an f-string), its values filled in where they are constants
    of the module or fields of the default scenario; what depends on the checked value itself is left out."""
    if isinstance(node, ast.Constant):
        text = str(node.value)
    elif isinstance(node, ast.JoinedStr):
        parts = []
        for value in node.values:
            if isinstance(value, ast.Constant):
                parts.append(str(value.value))
                continue
            assert isinstance(value, ast.FormattedValue)
            if value.conversion == ord("r"):  # the messages show the value given as {value!r}: not a bound
                parts.append("…")
                continue
            try:
                v = eval(compile(ast.Expression(value.value), "<check>", "eval"), env)
                spec = ast.unparse(value.format_spec)[2:-1] if value.format_spec else ""
                parts.append(format(v, spec))
            except Exception:  # a local of the check (the value being checked, a bound computed from it)
                parts.append("…")
        text = "".join(parts)
    else:
        return ""
    return re.sub(r"\s*\(got …\)", "", text).strip()


def _loop_names(tree: ast.AST) -> dict[int, tuple[str, list[str]]]:
    """For every ``for NAME in ("a", "b", ...)`` loop: the node ids inside it, mapped to the name and its values."""
    out: dict[int, tuple[str, list[str]]] = {}
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.For)
            and isinstance(node.target, ast.Name)
            and isinstance(node.iter, ast.Tuple)
            and all(isinstance(e, ast.Constant) for e in node.iter.elts)
        ):
            values = [e.value for e in node.iter.elts]  # type: ignore[attr-defined]
            for inner in ast.walk(node):
                out[id(inner)] = (node.target.id, values)
    return out


def _field_names(node: ast.expr, loops: dict) -> list[str]:
    """The field(s) a check names: a string, an f-string over a loop's values, or a loop's variable."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, ast.Name) and id(node) in loops and loops[id(node)][0] == node.id:
        return list(loops[id(node)][1])
    if isinstance(node, ast.JoinedStr):
        head = node.values[0]
        if isinstance(head, ast.Constant):
            prefix = str(head.value)
            tail = node.values[1] if len(node.values) > 1 else None
            if isinstance(tail, ast.FormattedValue) and isinstance(tail.value, ast.Name) and id(tail) in loops:
                return [prefix + v for v in loops[id(tail)][1]]
            return [prefix.rstrip(".[")]  # human_variation.{k}: the table itself
    return []


def checks(func, env: dict, where: str = "", error_prefix: str = "scenario.") -> dict[str, list[str]]:
    """Field -> the messages of the ``need(cond, field, message)`` checks in ``func``'s source, and of the
    ``ConfigError("scenario.FIELD", message)`` it raises outright (``error_prefix`` cut from the field)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    loops = _loop_names(tree)
    out: dict[str, list[str]] = {}
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and len(node.args) >= 2):
            continue
        if node.func.id == "need" and len(node.args) >= 3:
            names, message = _field_names(node.args[1], loops), _render_message(node.args[2], env)
        elif node.func.id == "ConfigError" and isinstance(node.args[0], ast.Constant):
            names = [str(node.args[0].value).removeprefix(error_prefix)]
            message = _render_message(node.args[1], env)
        else:
            continue
        for name in names:
            out.setdefault(name, [])
            text = f"{where}{message}" if message else ""
            if text and text not in out[name]:
                out[name].append(text)
    return out


def _type_name(tp) -> str:
    text = tp if isinstance(tp, str) else getattr(tp, "__name__", str(tp))
    return str(text).replace("typing.", "")


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
        if dataclasses.is_dataclass(value):
            return "(table below)"
    else:
        return ""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, tuple):
        return "empty" if not value else f"`{list(value)}`"
    return f"`{value}`"


def _named_choices(comment: str, module) -> str:
    """``one of FLAVOURS`` in a comment, with the module's FLAVOURS written out."""

    def values(m: re.Match) -> str:
        v = getattr(module, m.group(1), None)
        return "one of " + ", ".join(map(str, v)) if isinstance(v, tuple | dict) else m.group(0)

    return re.sub(r"one of ([A-Z][A-Z_]+)\b", values, comment)


def _field_table(cls, prefix: str, rules: dict[str, list[str]]) -> list[str]:
    module = inspect.getmodule(cls)
    comments = {k: _named_choices(v, module) for k, v in _field_comments(cls).items()}
    hints = typing.get_type_hints(cls)
    rows = ["| field | type | default | unit | allowed (the check's message) | what it is |", "|---" * 6 + "|"]
    for f in dataclasses.fields(cls):
        comment = comments.get(f.name, "")
        if not comment and f.default_factory is not dataclasses.MISSING:  # a nested table: its class says what
            comment = (inspect.getdoc(f.default_factory) or "").split("\n\n")[0].replace("\n", " ")
        allowed = "; ".join(rules.get(f.name, []))
        rows.append(
            f"| `{prefix}{f.name}` | {_cell(_type_name(hints.get(f.name, f.type)))} | {_cell(_default(f))} | "
            f"{_cell(_unit(comment))} | {_cell(allowed)} | {_cell(comment)} |"
        )
    return rows


def scenario_rules() -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """The checks of a scenario's fields (human.* included) and of its [sumo] table, by field."""
    from ringsumo import geometry, scenario, sumo_settings

    sc, settings = scenario.Scenario(), sumo_settings.SumoSettings()
    env = {**vars(scenario), "s": sc, "sc": sc, "h": sc.human}
    rules: dict[str, list[str]] = {}
    for part in scenario.SCENARIO_CHECKS:  # scenario._validate's parts, in its order
        _merge(rules, checks(part, env))
    _merge(rules, checks(geometry.RoadGeometry.check, {**vars(geometry), **env}, "road: "))
    sumo_env = {**vars(sumo_settings), "s": settings, "dt": sc.dt, "geometry": sc.geometry}
    sumo_rules = checks(sumo_settings._validate, sumo_env)
    _merge(sumo_rules, checks(sumo_settings.check_against_scenario, sumo_env, error_prefix="scenario.sumo."))
    return rules, sumo_rules


def _merge(rules: dict[str, list[str]], more: dict[str, list[str]]) -> None:
    for name, msgs in more.items():
        rules.setdefault(name, []).extend(m for m in msgs if m not in rules.get(name, []))


def scenario_markdown() -> str:
    from ringsumo import scenario, sumo_settings

    rules, sumo_rules = scenario_rules()
    human_rules = {k.removeprefix("human."): v for k, v in rules.items() if k.startswith("human.")}
    builtins = []
    for name, sc in scenario.BUILTINS.items():
        changed = [
            f"`{k}` = {v!r}" if not isinstance(v, dict) else ", ".join(f"`{k}.{kk}` = {vv!r}" for kk, vv in v.items())
            for k, v in _differences(scenario.Scenario(), sc).items()
            if k != "name"
        ]
        builtins.append(f"| `{name}` | {_cell(', '.join(changed) or 'the defaults')} |")
    out = [
        "# Scenario fields",
        "",
        "Generated when the site is built (`docs/hooks/reference.py`) from `ringsumo/scenario.py`,",
        "`ringsumo/geometry.py` and `ringsumo/sumo_settings.py`: the defaults are the dataclasses', the units the",
        "`[...]` of each field's comment, and *allowed* the messages of the checks that validate the field, as a",
        "bad value reports them (values shown for the defaults; `…` where the bound depends on the value given).",
        "A scenario file (TOML) or `--set key=value` sets these; a bad one fails in one line naming the field.",
        "",
        "## Built-in scenarios",
        "",
        "| name | fields that differ from the defaults below |",
        "|---|---|",
        *builtins,
        "",
        "## The scenario",
        "",
        *_field_table(scenario.Scenario, "", rules),
        "",
        "## `human`: the IDM drivers",
        "",
        textwrap.dedent(scenario.IDMParams.__doc__ or "").strip(),
        "",
        *_field_table(scenario.IDMParams, "human.", human_rules),
        "",
        "## `[sumo]`: how SUMO drives the humans",
        "",
        textwrap.dedent(sumo_settings.SumoSettings.__doc__ or "").strip()
        + " These settings reach the SUMO coupling only (`validate`, `watch`, the environments' SUMO backend).",
        "",
        *_field_table(sumo_settings.SumoSettings, "sumo.", sumo_rules),
    ]
    return "\n".join(out) + "\n"


def _differences(base, other) -> dict:
    """The fields of two dataclasses that differ (nested dataclasses by their own fields)."""
    out: dict = {}
    for f in dataclasses.fields(base):
        a, b = getattr(base, f.name), getattr(other, f.name)
        if a == b:
            continue
        out[f.name] = _differences(a, b) if dataclasses.is_dataclass(a) else b
    return out


# -- the hook --------------------------------------------------------------------------------------------------


def on_config(config):
    """Import the checkout being documented, not another installed copy: mkdocstrings reads this checkout's
    sources, and CI installs a copy too, while `ringsumo warm` (docker/install.sh, run from the checkout)
    filled the checkout's numba cache, which the executed tutorial (docs/hooks/execute.py) then loads."""
    root = str(Path(config.config_file_path).resolve().parent)
    if root not in sys.path:
        sys.path.insert(0, root)
    return config


def on_files(files, config):
    """Add the generated pages to the site as if they were files of docs/."""
    from mkdocs.structure.files import File

    for uri, make in ((CLI_PAGE, cli_markdown), (SCENARIO_PAGE, scenario_markdown)):
        files.append(File.generated(config, uri, content=make()))
    return files
