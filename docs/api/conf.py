"""Sphinx configuration of the mmctl API reference (built by tests/test_docs.py with -W)."""

import os
import sys

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))

import mmctl  # noqa: E402

project = "mmctl"
author = "mmctl contributors"
release = version = mmctl.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
]
autosummary_generate = False
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # numpydoc's Parameters sections say the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
nitpicky = False
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_static_path = []
master_doc = "index"
suppress_warnings = ["autosectionlabel.*"]
