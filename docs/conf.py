"""Sphinx configuration of blabench's documentation.

Build it (warnings are errors) with::

    pip install -e ".[docs]"
    sphinx-build -W --keep-going -b html docs docs/_build/html
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))

project = "blabench"
author = "the blabench developers"
copyright = "the blabench developers, MIT licence"  # noqa: A001 - Sphinx's name


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("blabench")
    except PackageNotFoundError:  # pragma: no cover - the docs extra installs it
        return "unknown"


release = version = _version()

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "blabench_docs",  # the CLI reference from the typer app, and the repository-file check
]

root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
templates_path: list[str] = []
default_role = "literal"  # `x` in a docstring is code, as in the project's docstrings
pygments_style = "sphinx"
# Unresolved references render as code, as in scipy's docs: a docstring naming an object
# the pages do not document must not fail the build.  `-D nitpicky=1` lists them; the
# names below are private or documented only in prose, and kept out of that list.
nitpicky = False
nitpick_ignore_regex = [(r"py:.*", r"(.+\.)?_[A-Za-z0-9_]+")]  # private names
nitpick_ignore = [("py:attr", "options")]  # MotionSolver's Attributes section

# -- autodoc / autosummary / numpydoc ------------------------------------------------------

autosummary_generate = False  # the API pages call autodoc themselves: no generated stubs
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the numpydoc sections say the types in words
autodoc_preserve_defaults = True
autodoc_inherit_docstrings = False  # an interface method's docstring lives on the base class
numpydoc_show_class_members = False  # members are listed by autodoc on each page
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

# -- HTML ----------------------------------------------------------------------------------

html_theme = "pydata_sphinx_theme"
html_title = f"blabench {release}"
html_static_path: list[str] = []
html_show_sourcelink = False
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "navbar_align": "left",
    "header_links_before_dropdown": 6,
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
    "secondary_sidebar_items": ["page-toc"],
}
html_context = {"default_mode": "light"}
# The single pages have no section navigation: no empty left sidebar there.
html_sidebars = {
    page: []
    for page in (
        "index",
        "architecture",
        "instance-format",
        "solver-interface",
        "results-store",
        "cli",
        "guides/*",
    )
}
