"""Sphinx configuration of labc's documentation site (docs/site.md says why Sphinx and how to build it).

Build from the repository root, warnings as errors::

    python3 -m pip install '.[docs]' && python3 -m sphinx -W --keep-going -b html docs site-build

The pages are the Markdown files of ``docs/`` (through MyST-Parser, unchanged: GitHub
renders the same files), the API reference is autodoc with numpydoc, and the gallery is
``examples/``, executed by sphinx-gallery on every build. Nothing is fetched from the
network: no intersphinx, no remote images.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))  # labc_gallery: the scraper of the PNG files labc's figure functions write

os.environ.setdefault("MPLBACKEND", "Agg")

import labc  # noqa: E402  the installed package, the one the gallery runs

project = "labc"
author = "the labc authors"
copyright = "the labc authors, MIT licence"
release = version = labc.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
# sg_execution_times.rst: sphx-gallery's timing pages load scripts from CDNs; the times stay in the
# files (tests/test_docs_site.py reads them) but the site does not link remote resources
exclude_patterns = ["_build", "_ext", "sg_execution_times.rst", "auto_examples/sg_execution_times.rst"]

# -- MyST: the Markdown pages as GitHub shows them ---------------------------------------------
# Links like [cli.md](cli.md#the-engine) need the GitHub-style slugs of headings.
myst_heading_anchors = 4

# -- autodoc and numpydoc ------------------------------------------------------------------------
autodoc_default_options = {"member-order": "bysource"}  # each automodule says :members: or :no-members:
autodoc_typehints = "none"  # the numpydoc sections state the types; the signatures stay readable
autodoc_class_signature = "separated"
numpydoc_show_class_members = False  # autodoc's :members: documents them, once
numpydoc_xref_param_type = False

# -- sphinx-gallery: examples/ executed on every build -----------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": str(HERE.parent / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",  # every example is executed
    "within_subsection_order": "FileNameSortKey",
    "image_scrapers": ("matplotlib", "labc_gallery.file_scraper"),
    "download_all_examples": False,
    "backreferences_dir": None,
    "show_memory": False,
    "remove_config_comments": True,
    "min_reported_time": 0,
    "abort_on_example_error": True,
    "capture_repr": (),
}

# -- HTML ----------------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"labc {release}"
html_static_path: list[str] = []
html_show_sourcelink = False
