"""Sphinx configuration of the patopt documentation.

Build (what CI runs; any warning fails it, every example is executed)::

    pip install -e ".[docs]"
    sphinx-build -W --keep-going -b html docs docs/_build/html

Pages are MyST Markdown. Pages with a ``file_format: mystnb`` front matter are executed by
myst-nb (their ``{code-cell}`` blocks run in a kernel started at the repository root, and
an error in any of them fails the build); ``docs/guides/*.md`` are globbed into the
table of contents; the API reference comes from the docstrings (numpydoc) and the
config reference from the declarative settings (``docs/_ext/config_reference.py``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS / "_ext"))
sys.path.insert(0, str(ROOT))  # `objectives` is a top-level package of the checkout
# the executed pages run small, quick versions of the shipped configs where they say so
os.environ.setdefault("PATOPT_NOTEBOOK_QUICK", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("PATOPT_ROOT", str(ROOT))  # where the executed pages run

project = "patopt"
author = "the patopt developers"
copyright = "2026, the patopt developers"
release = version = "0.1.0"

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "config_reference",
]

# reference/_generated_config.md is {include}d by reference/config.md, not a page itself
exclude_patterns = ["_build", "reference/_generated*", "**.ipynb_checkpoints", ".DS_Store"]
# .rst first: autosummary writes its generated API pages with the first suffix
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}

root_doc = "index"

# -- MyST and execution ----------------------------------------------------------------
myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 3
nb_execution_mode = "force"
nb_execution_raise_on_error = True
nb_execution_timeout = 600
nb_execution_show_tb = True
nb_merge_streams = True
# progress lines and the kernel's own warnings (tqdm without ipywidgets) are not examples
nb_output_stderr = "remove"

# -- API reference ---------------------------------------------------------------------
autosummary_generate = True
autodoc_default_options = {"members": False}
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# -- HTML ------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = "patopt"
html_static_path: list[str] = []
html_theme_options = {
    "navigation_depth": 2,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}
html_sidebars = {"index": []}
