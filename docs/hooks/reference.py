"""MkDocs hook: the reference pages that must never be written by hand twice, generated at build time.

- ``reference/cli.md`` from the command line's own parser (``ringsumo.cli.build_parser``): every command, its
  usage, and every option with its help text, default and choices, as ``ringsumo CMD --help`` gives them.
- ``reference/scenario.md`` from the tables the validators walk (``ringsumo.fields``): every field of the
  scenario (``scenario.SCENARIO_FIELDS``), its ``human`` table (``IDM_FIELDS``) and its ``[sumo]`` table
  (``sumo_settings.SUMO_FIELDS``) with its type, default, unit, allowed range or choices and meaning, and under
  each field the rules that check it against others (``SCENARIO_RULES``, the geometries' ``rules``,
  ``SUMO_RULES``); a range changed in a table changes here and in the validator at once.
- ``reference/sweep.md`` likewise from ``sweep.spec.SWEEP_FIELDS`` and ``SWEEP_RULES``.

tests/test_docs.py imports this file to check that every field and every command is listed.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import textwrap
from pathlib import Path

CLI_PAGE = "reference/cli.md"
SCENARIO_PAGE = "reference/scenario.md"
SWEEP_PAGE = "reference/sweep.md"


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


# -- the scenario fields, the [sumo] table, sweep files -----------------------------------------------------------


def _default(value) -> str:
    from ringsumo.fields import NO_DEFAULT

    if value is NO_DEFAULT:
        return "required"
    if value is None:
        return "none"
    if dataclasses.is_dataclass(value):
        return "(table below)"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f'`"{value}"`' if value else "empty"
    if isinstance(value, (tuple, list, dict)):
        return "empty" if not value else f"`{list(value)}`"
    return f"`{value}`"


def rules_by_field(rules, where: str = "") -> dict[str, list[str]]:
    """Field -> the sentences of the rules (ringsumo.fields.Rule) that check it, ``where`` before each."""
    out: dict[str, list[str]] = {}
    for rule in rules:
        for name in rule.fields:
            out.setdefault(name, []).append(f"{where}{rule.says}")
    return out


def allowed(f, rules: dict[str, list[str]]) -> str:
    """A field's allowed values: its own (range, choices; where it is read), then the rules that check it."""
    from ringsumo.fields import allowed_text

    own = allowed_text(f)
    if own.startswith("any ") and f.name in rules:  # the rules say what it may be
        own = ""
    if f.when is not None:
        own = f"{f.when.text} only" + (f": {own}" if own else "")
    return "; ".join([own, *rules.get(f.name, [])] if own else rules.get(f.name, []))


def field_table(table, prefix: str, rules: dict[str, list[str]]) -> list[str]:
    """A table of ringsumo.fields.Field as Markdown: one row per field, in the table's order."""
    from ringsumo.fields import type_text

    rows = ["| field | type | default | unit | allowed | what it is |", "|---" * 6 + "|"]
    for f in table:
        rows.append(
            f"| `{prefix}{f.name}` | {_cell(type_text(f))} | {_cell(_default(f.default))} | {_cell(f.unit)} | "
            f"{_cell(allowed(f, rules))} | {_cell(f.meaning)} |"
        )
    return rows


def scenario_rules() -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """The rules of a scenario's fields (the geometries' included, each named by its geometry) and of its [sumo]
    table (the scenario's rules of sumo.* included), by field."""
    from ringsumo import geometry, scenario, sumo_settings

    rules = rules_by_field(scenario.SCENARIO_RULES)
    for name, geo in geometry.GEOMETRIES.items():
        for k, says in rules_by_field(geo.rules, f"{name}: ").items():
            rules.setdefault(k, []).extend(says)
    sumo_rules = rules_by_field(sumo_settings.SUMO_RULES)
    for k in [k for k in rules if k.startswith("sumo.")]:
        sumo_rules.setdefault(k.removeprefix("sumo."), []).extend(rules.pop(k))
    return rules, sumo_rules


def scenario_markdown() -> str:
    from ringsumo import scenario, sumo_settings

    rules, sumo_rules = scenario_rules()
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
        "Generated when the site is built (`docs/hooks/reference.py`) from the tables the validators walk",
        "(`ringsumo.fields`): `SCENARIO_FIELDS` and `IDM_FIELDS` in `ringsumo/scenario.py`, `SUMO_FIELDS` in",
        "`ringsumo/sumo_settings.py`. *allowed* is the field's own range or choices (and where it is read), then the",
        "rules that check it against other fields (`SCENARIO_RULES`, the geometries' `rules`, `SUMO_RULES`). A",
        "scenario file (TOML) or `--set key=value` sets these; a bad one fails in one line naming the field.",
        "",
        "## Built-in scenarios",
        "",
        "| name | fields that differ from the defaults below |",
        "|---|---|",
        *builtins,
        "",
        "## The scenario",
        "",
        *field_table(scenario.SCENARIO_FIELDS, "", rules),
        "",
        "## `human`: the IDM drivers",
        "",
        textwrap.dedent(scenario.IDMParams.__doc__ or "").strip(),
        "",
        *field_table(scenario.IDM_FIELDS, "human.", {}),
        "",
        "## `[sumo]`: how SUMO drives the humans",
        "",
        textwrap.dedent(sumo_settings.SumoSettings.__doc__ or "").strip()
        + " These settings reach the SUMO coupling only (`validate`, `watch`, the environments' SUMO backend).",
        "",
        *field_table(sumo_settings.SUMO_FIELDS, "sumo.", sumo_rules),
    ]
    return "\n".join(out) + "\n"


def sweep_markdown() -> str:
    from ringsumo.sweep import spec

    out = [
        "# Sweep files",
        "",
        "Generated when the site is built (`docs/hooks/reference.py`) from `SWEEP_FIELDS` and `SWEEP_RULES` in",
        "`ringsumo/sweep/spec.py`, the table `ringsumo sweep FILE.toml` checks the file's `[sweep]` table with",
        "([Sweeps](../guide/sweeps.md) shows one whole). Every grid point must also be a valid scenario",
        "([Scenario fields](scenario.md)); a bad key fails in one line naming it, before any point runs.",
        "",
        *field_table(spec.SWEEP_FIELDS, "sweep.", rules_by_field(spec.SWEEP_RULES)),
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

    for uri, make in ((CLI_PAGE, cli_markdown), (SCENARIO_PAGE, scenario_markdown), (SWEEP_PAGE, sweep_markdown)):
        files.append(File.generated(config, uri, content=make()))
    return files
