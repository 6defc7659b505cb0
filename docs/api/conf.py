"""Sphinx configuration of the valveid API reference (``docs/api``).

Built from the numpydoc docstrings by autodoc and numpydoc; ``tests/test_docs.py`` builds it
with warnings as errors. Build it by hand with::

    .venv/bin/python -m sphinx -W -b html docs/api docs/api/_build
"""

from __future__ import annotations

import valveid

project = "valveid"
author = "valveid developers"
release = version = valveid.__version__
extensions = ["sphinx.ext.autodoc", "numpydoc"]
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_static_path: list[str] = []

autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
numpydoc_show_class_members = False
numpydoc_xref_param_type = False
