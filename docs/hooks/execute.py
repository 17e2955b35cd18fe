"""MkDocs hook: tutorials executed when the site is built, so that a stale one fails the build.

A page whose front matter says ``execute: true`` has its ```python blocks run in order, in one namespace, in a
temporary working folder; what each block prints is put under it as a ```text block. An exception stops the
build with the page and the block named. Only such pages run (today one, kept tiny: CI's time is short and
each new compiled kernel costs seconds; it uses what ``ringsumo warm`` compiled).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import re
import tempfile
import time

log = logging.getLogger("mkdocs.hooks.execute")
BLOCK = re.compile(r"^```python\n(.*?)^```\n", re.S | re.M)


class TutorialError(Exception):
    """A tutorial's code failed: the build stops (MkDocs reports a hook's exception as a build error)."""


def execute(markdown: str, name: str) -> str:
    """The page with each Python block followed by what it printed."""
    namespace: dict = {"__name__": "__tutorial__"}
    out, pos, start = [], 0, time.perf_counter()
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="ringsumo-tutorial-") as tmp:
        os.chdir(tmp)
        try:
            for k, m in enumerate(BLOCK.finditer(markdown), start=1):
                out.append(markdown[pos : m.end()])
                pos = m.end()
                printed = io.StringIO()
                try:
                    with contextlib.redirect_stdout(printed):
                        exec(compile(m.group(1), f"{name}, block {k}", "exec"), namespace)
                except Exception as e:
                    raise TutorialError(f"{name}: block {k} failed: {type(e).__name__}: {e}") from e
                if printed.getvalue().strip():
                    out.append("\n```text\n" + printed.getvalue().rstrip() + "\n```\n")
        finally:
            os.chdir(cwd)
    out.append(markdown[pos:])
    log.info("executed %s in %.1f s", name, time.perf_counter() - start)
    return "".join(out)


def on_page_markdown(markdown, page, config, files):
    if page.meta.get("execute"):
        return execute(markdown, page.file.src_uri)
    return markdown
