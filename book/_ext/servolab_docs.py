"""Sphinx extension of the book: servolab's docstrings as they are written.

* The docstrings write norms and absolute values as ``|x|`` and ``||H1||``, which
  reStructuredText would parse as substitution references. ``escape_bars`` escapes every
  ``|`` outside inline literals, except on table rows, table borders and line blocks.
* A package re-exports names (``servolab.hardware.Rig`` is
  ``servolab.hardware.driver.Rig``); the API page documents each object once, where it is
  defined. ``resolve_reexports`` resolves a cross-reference to a re-exported name to that
  place.
* sphinx-thebe adds its inline configuration (``const THEBE_JS_URL = ...``) with
  ``add_js_file`` at each ``env-before-read-docs``, and this book's pages came out with two
  copies: the second is a SyntaxError in every page's console. ``drop_duplicate_scripts``
  keeps each script once.
* The book documents and runs the checkout it belongs to: ``checkout_first`` puts the
  repository's root first on ``sys.path`` (autodoc) and ``PYTHONPATH`` (the notebooks'
  kernels), so that ``derivations`` imports from the repository's folder (``pip install .``
  installs it as ``servolab_derivations``) and servolab is this checkout's, not an older
  installed copy.
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from pathlib import Path

#: The repository this book is part of (book/_ext/ is two levels below it).
ROOT = Path(__file__).resolve().parents[2]
_LITERAL = re.compile(r"(``.*?``)")
#: a line block or table row ("| text") or a table border ("+---", "+===")
_TABLE = re.compile(r"^\s*(\|(\s|$)|\+[-=])")


def _escape_line(line: str) -> str:
    if _TABLE.match(line):
        return line
    parts = _LITERAL.split(line)
    return "".join(p if p.startswith("``") else re.sub(r"(?<!\\)\|", r"\\|", p) for p in parts)


def escape_bars(app, what, name, obj, options, lines):
    """``autodoc-process-docstring`` handler: escape ``|`` in place."""
    lines[:] = [_escape_line(line) for line in lines]


def canonical_name(target: str) -> str | None:
    """``package.Name.attr`` -> ``defining.module.Name.attr`` (None if not importable)."""
    parts = target.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        rest = parts[i:]
        break
    else:
        return None
    owner, tail = None, []
    for n, attr in enumerate(rest):
        try:
            obj = getattr(obj, attr)
        except AttributeError:
            return None
        if hasattr(obj, "__module__") and hasattr(obj, "__qualname__"):
            owner, tail = obj, rest[n + 1 :]
    if owner is None:
        return None
    name = ".".join([owner.__module__, owner.__qualname__, *tail])
    return None if name == target else name


def resolve_reexports(app, env, node, contnode):
    """``missing-reference`` handler: retry a Python reference at the defining module."""
    if node.get("refdomain") != "py":
        return None
    name = canonical_name(node.get("reftarget", ""))
    if name is None:
        return None
    retry = node.deepcopy()
    retry["reftarget"] = name
    return env.get_domain("py").resolve_xref(
        env, node["refdoc"], app.builder, node["reftype"], name, retry, contnode
    )


def drop_duplicate_scripts(app, pagename, templatename, context, doctree):
    """``html-page-context`` handler: the page's scripts, each one once, in order."""
    seen, kept = set(), []
    for script in context.get("script_files", []):
        attributes = getattr(script, "attributes", {})
        # an inline script's filename is None or "" depending on how it was added
        key = (getattr(script, "filename", script) or "", tuple(sorted(attributes.items())))
        if key not in seen:
            seen.add(key)
            kept.append(script)
    if "script_files" in context:
        context["script_files"][:] = kept


def checkout_first() -> None:
    """The repository's root first on ``sys.path`` and ``PYTHONPATH`` (kernels inherit it)."""
    root = str(ROOT)
    if root not in sys.path:
        sys.path.insert(0, root)
    paths = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and p != root]
    os.environ["PYTHONPATH"] = os.pathsep.join([root, *paths])


def setup(app):
    checkout_first()
    # The notebooks' kernels inherit this: a page does not show the compile notices of the
    # machine that built it (servolab._jit.announce_first_use).
    os.environ.setdefault("SERVOLAB_COMPILE_NOTICE", "0")
    app.connect("autodoc-process-docstring", escape_bars)
    app.connect("missing-reference", resolve_reexports)
    app.connect("html-page-context", drop_duplicate_scripts)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
