"""Sphinx configuration of petlab's documentation site (``make docs``).

The source directory is the repository root (so the README, the notebooks and the
reproduction report are rendered where they live); ``include_patterns`` picks the pages.
Notebooks are rendered from their stored outputs (``make figures`` executes them), never
re-executed here.
"""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

import petlab  # noqa: E402

project = "petlab"
author = "petlab developers"
copyright = "petlab developers"
release = version = petlab.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_nb",
    "petlab_docs",
]

root_doc = "docs/index"
include_patterns = ["README.md", "docs/**", "notebooks/[0-9][0-9]_*.ipynb", "figures/reproduction.md"]
exclude_patterns = ["docs/_ext/**", "docs/_templates/**", "**/.ipynb_checkpoints", "app/**"]
templates_path = ["_templates"]  # relative to this folder

# -- warnings: the build runs with -W -n; every reference to a petlab object must resolve
nitpicky = True
suppress_warnings = []

# -- autodoc / numpydoc
autodoc_typehints = "none"  # the numpydoc sections carry the types
autodoc_member_order = "bysource"
autosummary_generate = False  # the API pages are generated in memory (petlab_docs), nothing is written
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks = set()

# -- MyST / myst-nb
nb_execution_mode = "off"
nb_merge_streams = True
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3
suppress_warnings += ["mystnb.unknown_mime_type"]

# -- HTML
html_theme = "pydata_sphinx_theme"
html_context = {"default_mode": "light"}
html_title = f"petlab {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}
html_static_path = []
# the root document is docs/index (the source directory is the repository): index.html sends there
html_additional_pages = {"index": "redirect.html"}
html_last_updated_fmt = None
html_show_sourcelink = False
