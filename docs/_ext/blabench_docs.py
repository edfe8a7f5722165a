"""Sphinx extension of blabench's docs: pages made from the code, and checks of the pages.

Directives (their content comes from the code, so it cannot drift from it):

``.. blabench-cli::``
    Every command of the ``blabench`` typer app: its usage, its help text and a table of
    its arguments and options (names, types, defaults, help), read from the app itself.
``.. blabench-methods::``
    The registered solver methods of every family with their parameters, from
    :func:`solvers.available`.
``.. blabench-options::``
    The simulator's world options (:data:`blabench.world.WORLD_OPTIONS`) and each motion
    controller's own, with defaults and ranges.
``.. blabench-store-columns::``
    The columns of the results store's ``cells`` table, in the store's own order, each
    with its description below; a column without one is a build warning.

Role ``:repo:`path``` writes a repository path as code and warns when the repository has
no such file or folder.  Besides, every inline literal of the hand-written pages that
looks like a repository path (it starts with a top-level folder of the repository, or
is a top-level file) is checked the same way: with ``-W`` a page that names a missing
file fails the build.  Literals in docstrings are not checked (they are the code's);
those that cite a file the repository does not hold are listed at the end of the build.
"""

from __future__ import annotations

import re
from pathlib import Path

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles

logger = logging.getLogger(__name__)

REPO = Path(__file__).resolve().parents[2]
DOCS = REPO / "docs"


# ----------------------------------------------------------------------------- helpers


def _escape(text: str) -> str:
    r"""Plain text as reST: inline markup characters escaped, no list or option syntax.

    The leading ``\ `` (an escaped space, which renders as nothing) keeps a line that
    starts with ``--json`` or ``1.`` from becoming an option list or an enumeration.
    """
    text = " ".join(str(text).split())
    text = re.sub(r"([\\`*_|<>\[\]])", r"\\\1", text)
    return "\\ " + text if text else text


def _paragraphs(text: str | None) -> list[str]:
    """A help text's paragraphs (blank-line separated), each joined into one line."""
    if not text:
        return []
    out, current = [], []
    for line in str(text).splitlines():
        if line.strip():
            current.append(line.strip())
        elif current:
            out.append(" ".join(current))
            current = []
    if current:
        out.append(" ".join(current))
    return out


def _table(header: list[str], rows: list[list[str]], widths: str = "auto") -> list[str]:
    """A list-table in reST (cells already escaped)."""
    lines = [".. list-table::", "   :header-rows: 1", f"   :widths: {widths}", ""]
    for row in [header, *rows]:
        lines.append(f"   * - {row[0] or ' '}")
        lines += [f"     - {cell or ' '}" for cell in row[1:]]
    return lines + [""]


class _ReSTDirective(SphinxDirective):
    """A directive that writes reST lines and parses them in place (titles allowed)."""

    has_content = False

    def lines(self) -> list[str]:  # pragma: no cover - interface
        raise NotImplementedError

    def run(self) -> list[nodes.Node]:
        node = nodes.section()
        node.document = self.state.document
        content = StringList(self.lines(), source=f"<{self.name}>")
        nested_parse_with_titles(self.state, content, node)
        return node.children


# ----------------------------------------------------------------------------- the CLI


def _help(args: list[str]) -> str:
    """What ``blabench ARGS --help`` prints, as plain text 80 columns wide."""
    from typer.testing import CliRunner

    from blabench.cli import app

    result = CliRunner().invoke(
        app, [*args, "--help"], env={"COLUMNS": "80", "NO_COLOR": "1", "TERM": "dumb"}
    )
    if result.exit_code != 0:
        raise RuntimeError(
            f"blabench {' '.join(args)} --help exited {result.exit_code}: {result.output}"
        )
    return result.output.rstrip()


def _commands() -> list[str]:
    """The app's commands in the order ``blabench --help`` lists them."""
    import typer.main

    from blabench.cli import app

    group = typer.main.get_command(app)
    return [
        name
        for name in group.list_commands(None)
        if not getattr(group.commands[name], "hidden", False)
    ]


def _literal(text: str) -> list[str]:
    body = ["    " + line if line.strip() else "" for line in text.splitlines()]
    return [".. code-block:: text", "", *body, ""]


class CliDirective(_ReSTDirective):
    """``.. blabench-cli::`` — every command's ``--help``, generated from the typer app."""

    def lines(self) -> list[str]:
        """The root's help, then a section per command."""
        out = ["``blabench --help``:", "", *_literal(_help([]))]
        for name in _commands():
            title = f"blabench {name}"
            help_text = _help([name])
            summary = _paragraphs(help_text.split("\n", 2)[-1])[:1]
            out += [f".. _cli-{name}:", "", title, "-" * len(title), ""]
            out += [_escape(p) for p in summary] + [""]
            out += _literal(help_text)
        return out


# ----------------------------------------------------------------------------- solvers


def _grid(values) -> str:
    return ", ".join(f"``{v}``" for v in values)


class MethodsDirective(_ReSTDirective):
    """``.. blabench-methods::`` — every registered method, from the solver registry."""

    def lines(self) -> list[str]:
        """One table of every family's methods."""
        import solvers
        from solvers.base import RUN_PARAMETERS

        rows = []
        for r in solvers.available():
            if r.family not in solvers.registry.FAMILIES:
                continue  # a plugin that failed to load here
            cls = solvers.registry.solver_class(r.family, r.name)
            params = "; ".join(f"``{k}``: {_grid(v)}" for k, v in r.parameters.items())
            exact = "" if r.family == "motion" else ("yes" if r.exact else "no")
            needs = ", ".join(f"``{p}``" for p in cls.requirements)
            rows.append([r.family, f"``{r.name}``", params, exact, needs, _escape(cls.summary)])
        out = _table(
            ["family", "method", "parameters (first: default)", "exact", "needs", "what"],
            rows,
            "10 20 22 7 11 30",
        )
        run = "; ".join(f"``{k}``: {_grid(v)}" for k, v in RUN_PARAMETERS.items())
        out += [
            f"Every method also takes the run parameters {run} (``two-direction[threads=1]``).",
            "",
        ]
        return out


class OptionsDirective(_ReSTDirective):
    """``.. blabench-options::`` — world options and each controller's options."""

    def lines(self) -> list[str]:
        """A table for the world, then one for each controller that has options."""
        import solvers
        from blabench.world import WORLD_OPTIONS
        from solvers import registry

        def rows(options):
            # an integer default marks a count or a switch: only whole values are taken
            return [
                [
                    f"``{k}``",
                    f"``{d:g}``",
                    ("an integer in " if isinstance(d, int) else "") + f"[{lo:g}, {hi:g}]",
                ]
                for k, (d, lo, hi) in options.items()
            ]

        out = ["**World** (every controller)", ""]
        out += _table(["option", "default", "range"], rows(WORLD_OPTIONS), "30 20 50")
        for r in solvers.available("motion"):
            cls = registry.solver_class("motion", r.name)
            if cls.options:
                out += [f"**Controller** ``{r.name}``", ""]
                out += _table(["option", "default", "range"], rows(cls.options), "30 20 50")
        return out


STORE_COLUMNS = {
    "suite": "the suite's name (``name`` in its TOML file)",
    "instance": "``name@tag``: the instance's name and the first 16 hex digits of its "
    "content digest",
    "kind": "``paths``, ``assign`` or ``simulate``",
    "method": "the canonical method string; a simulate row's is ``assignment+controller`` "
    "(``bottleneck-linear+moment``)",
    "status": "``ok``, ``failed``, ``timeout`` or ``unavailable``",
    "message": "why a row is not ``ok`` (empty when it is)",
    "repeats": "timed repeats of the cell",
    "median_s": "median of the ``total`` seconds of the timed repeats (NULL without a result)",
    "spread_s": "interquartile range of the same",
    "metrics": "JSON object of what the cell measured (see below)",
    "finished_at": "UTC time the cell finished, ISO 8601",
    "run": "id of the run that wrote the row (table ``runs``)",
    "times": 'JSON ``{"total": [...], "<phase>": [...]}``: seconds of every timed repeat',
}


def _store_columns() -> list[str]:
    """The columns of a new results store's ``cells`` table, as SQLite reports them."""
    import sqlite3
    import tempfile

    from blabench.store import STORE_NAME, Store

    with tempfile.TemporaryDirectory() as folder:
        Store(folder).close()
        db = sqlite3.connect(Path(folder) / STORE_NAME)
        try:
            return [row[1] for row in db.execute("PRAGMA table_info(cells)")]
        finally:
            db.close()


class StoreColumnsDirective(_ReSTDirective):
    """``.. blabench-store-columns::`` — the ``cells`` table's columns, checked with the code."""

    def lines(self) -> list[str]:
        """The columns in the store's order, warning about any without a description."""
        columns = _store_columns()
        for c in columns:
            if c not in STORE_COLUMNS:
                logger.warning(
                    "the results store has a column %r that the docs do not "
                    "describe (docs/_ext/blabench_docs.py, STORE_COLUMNS)",
                    c,
                    location=(self.env.docname, self.lineno),
                )
        for c in STORE_COLUMNS:
            if c not in columns:
                logger.warning(
                    "the docs describe a store column %r that the store does not have",
                    c,
                    location=(self.env.docname, self.lineno),
                )
        return _table(
            ["column", "what"], [[f"``{c}``", STORE_COLUMNS.get(c, "")] for c in columns], "20 80"
        )


# ----------------------------------------------------------------------------- file checks

_TOP = sorted(
    p.name for p in REPO.iterdir() if not p.name.startswith(".") or p.name in (".ci", ".gitignore")
)
_PATHLIKE = re.compile(r"^[A-Za-z0-9_.\-/]+$")
_PLACEHOLDER = re.compile(r"^[A-Z][A-Z_]*[A-Z](\.[a-z]+)?$")  # NAME, TAG.json, PAIR_NAME
_REAL_CAPS = {"README", "LICENSE", "CHANGELOG", "DESIGN", "ALGORITHMS", "STYLE"}
_OUTSIDE = re.compile(r"\b(DESIGN|ALGORITHMS|STYLE)\.md\b")


def _repo_path(text: str) -> Path | None:
    """The repository path a literal names, or None if it does not look like one."""
    text = text.strip().rstrip("/")
    if not text or not _PATHLIKE.match(text) or ".." in text:
        return None
    parts = text.split("/")
    placeholder = any(_PLACEHOLDER.match(p) and p.split(".")[0] not in _REAL_CAPS for p in parts)
    if placeholder or (parts[0] == "reports" and len(parts) > 1 and parts[1] != "README.md"):
        return None  # a placeholder (instances/TAG.json) or a generated report
    head = parts[0]
    if head not in _TOP or (head == text and "." not in text and not (REPO / text).is_dir()):
        return None
    return REPO / text


def _tracked() -> set[str] | None:
    """The repository's files and folders as git knows them (the index), or None without git."""
    import subprocess

    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True
        ).stdout.decode()
    except (OSError, subprocess.CalledProcessError):
        return None
    files = {f for f in out.split("\0") if f}
    folders = {str(Path(f).parents[k]) for f in files for k in range(len(Path(f).parts) - 1)}
    return files | folders


_TRACKED = _tracked()


def in_repository(text: str) -> bool:
    """Whether a repository path (``blabench/cli.py``, ``tests/data/``) exists and is tracked.

    Tracked means in git's index (committed or added); without git, on disk.
    """
    rel = text.strip().rstrip("/")
    if not (REPO / rel).exists():
        return False
    return _TRACKED is None or rel in _TRACKED


def _source(node, doctree) -> str | None:
    """The file a node was read from: its own source or its nearest ancestor's."""
    while node is not None:
        if getattr(node, "source", None):
            return node.source
        node = node.parent
    return doctree.get("source")


def _is_page(source: str | None) -> bool:
    """Whether a node comes from a hand-written page (not from a docstring)."""
    if not source or "docstring of" in source or source.startswith("<"):
        return False
    try:
        Path(source).resolve().relative_to(DOCS)
    except ValueError:
        return False
    return True


def repo_role(name, rawtext, text, lineno, inliner, options=None, content=None):
    """``:repo:`path``` — a repository path, checked to exist."""
    node = nodes.literal(rawtext, text, repo_checked=True)
    if not in_repository(text):
        msg = inliner.reporter.warning(
            f"the repository has no {text!r} (or git does not track it)", line=lineno
        )
        return [node], [msg]
    return [node], []


def check_paths(app, doctree, docname) -> None:
    """Warn about every repository path a page names that does not exist."""
    for node in doctree.findall(nodes.literal):
        text = node.astext()
        source = _source(node, doctree)
        if _is_page(source) and not node.get("repo_checked"):
            path = _repo_path(text)
            if path is not None and not in_repository(str(path.relative_to(REPO))):
                logger.warning(
                    "the page names %r, which the repository does not hold (or git does not track)",
                    text,
                    location=node,
                )
        if _OUTSIDE.search(text):
            app.env.blabench_outside.add((docname, text, source or ""))
    for node in doctree.findall(nodes.Text):
        parent = node.parent
        if isinstance(parent, nodes.literal):
            continue  # seen above
        source = _source(parent, doctree)
        found = _OUTSIDE.search(node.astext())
        if found and _is_page(source):
            logger.warning(
                "the page cites %r, a file outside the repository", found.group(0), location=parent
            )
        elif found:
            app.env.blabench_outside.add((docname, found.group(0), source or ""))


def check_examples(app) -> None:
    """Every example instance file of the docs loads and validates."""
    from blabench.instance import load_instance

    for path in sorted((DOCS / "examples").glob("*.json")):
        try:
            load_instance(path)
        except Exception as exc:  # noqa: BLE001 - reported as a build warning
            logger.warning("docs example %s does not load: %s", path.relative_to(REPO), exc)


def report_outside(app, exc) -> None:
    """List the docstrings that cite files outside the repository (the code's to fix)."""
    found = sorted(getattr(app.env, "blabench_outside", set()))
    if found and exc is None:
        logger.info("docstrings citing files outside the repository:")
        for docname, text, source in found:
            logger.info("  %s: %s (in %s)", source, text, docname)


_BARS = re.compile(r"(?<![\\|`\w])\|([^|\s`][^|`]*?)\|(?![|`\w])")
_LITERAL = re.compile(r"(``.+?``)")


def escape_bars(app, what, name, obj, options, lines) -> None:
    """Escape ``|x|`` (an absolute value) in docstrings, which reST reads as a substitution.

    Only outside double-backtick literals; the docstrings use no real substitutions.
    """
    for k, line in enumerate(lines):
        parts = _LITERAL.split(line)
        lines[k] = "".join(
            part if part.startswith("``") else _BARS.sub(r"\\|\1\\|", part) for part in parts
        )


def _import(dotted: str):
    """The object a dotted name names (a module, then attributes), or None."""
    import importlib

    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return None
        return obj
    return None


def _is_code(obj) -> bool:
    import functools

    return callable(obj) or isinstance(obj, property | functools.cached_property)


def _code_id(obj) -> int:
    """The identity of a function, class or property (a property by its getter)."""
    return id(getattr(obj, "fget", None) or getattr(obj, "func", None) or obj)


def _documented_code(env) -> dict[int, str]:
    """Documented functions, classes and properties by identity: an alias finds its entry."""
    cache = getattr(env, "_blabench_by_id", None)
    if cache is None:
        cache = {}
        for name in sorted(env.get_domain("py").objects):
            obj = _import(name)
            if _is_code(obj):
                cache.setdefault(_code_id(obj), name)
        env._blabench_by_id = cache
    return cache


def resolve_alias(app, env, node, contnode):
    """Resolve a Python reference the domain did not find, to the entry it means.

    Two spellings are at work in the docstrings: a name where it is defined
    (``blabench.generator.generate``) and where the API exports it
    (``blabench.generate``), and short names relative to the defining module
    (``narrowest_slot``) read in a page of another module.  So: the documented
    entry of the same Python object, else the one documented entry whose name
    ends with the target.
    """
    from sphinx.util.nodes import make_refnode

    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"].lstrip("~.")
    domain = env.get_domain("py")
    name = None
    obj = _import(target)
    if obj is None and node.get("py:module"):
        obj = _import(f"{node['py:module']}.{target}")
    if _is_code(obj):
        name = _documented_code(env).get(_code_id(obj))
    if name is None:
        ends = [n for n in domain.objects if n.endswith("." + target)]
        if len(ends) == 1:
            name = ends[0]
    if name is None:
        return None
    entry = domain.objects[name]
    return make_refnode(app.builder, node["refdoc"], entry.docname, entry.node_id, contnode, name)


def init_env(app, env, docnames) -> None:
    """Start the build's list of docstring citations afresh."""
    env.blabench_outside = set()


def setup(app):
    """Register the directives, the role and the checks."""
    app.add_directive("blabench-cli", CliDirective)
    app.add_directive("blabench-methods", MethodsDirective)
    app.add_directive("blabench-options", OptionsDirective)
    app.add_directive("blabench-store-columns", StoreColumnsDirective)
    app.add_role("repo", repo_role)
    app.connect("builder-inited", check_examples)
    app.connect("env-before-read-docs", init_env)
    app.connect("doctree-read", lambda app, doctree: check_paths(app, doctree, app.env.docname))
    app.connect("build-finished", report_outside)
    app.connect("autodoc-process-docstring", escape_bars, priority=400)
    app.connect("missing-reference", resolve_alias)
    return {"version": "1", "parallel_read_safe": False, "parallel_write_safe": True}
