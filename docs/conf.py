"""Sphinx configuration of the dip-swingup documentation.

Build with ``sphinx-build -W --keep-going -b html docs docs/_build/html`` (the ``docs``
extra installs what it needs). The API reference is generated at build time by autosummary
(``docs/api/generated/``) and the examples gallery is executed by sphinx-gallery
(``docs/auto_examples/``); neither is committed.
"""

import os
import sys
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Document the checked-out source, also where an installed copy sits on the path.
sys.path.insert(0, str(ROOT))
# MuJoCo renders headless in the gallery; importing dip_env sets this too, but only on Linux
# without a display.
os.environ.setdefault("MUJOCO_GL", "egl")
# autosummary imports every submodule of a package it recurses into, private ones included;
# importing ``dip_swingup.__main__`` would run the command (``sys.exit(main())``). It holds no
# API, so the build sees an empty module in its place.
sys.modules.setdefault("dip_swingup.__main__", types.ModuleType("dip_swingup.__main__"))

project = "dip-swingup"
author = "dip-swingup authors"
copyright = "dip-swingup authors, MIT licence"
release = "0.1.0"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
templates_path = ["_templates"]
# examples/ holds the gallery's sources, which sphinx-gallery reads itself.
exclude_patterns = ["_build", "examples", "Thumbs.db", ".DS_Store"]

# MyST: anchors for headings down to ###, so pages can link to sections.
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath", "colon_fence"]

# API reference.
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"
# The rl extra is optional: its modules import these lazily, and the reference is built without
# them.
autodoc_mock_imports = ["torch", "stable_baselines3", "sb3_contrib"]
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False

# Examples gallery: every plot_*.py in examples/ is run at build time.
sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "image_scrapers": ("matplotlib",),
    "matplotlib_animations": False,
    "abort_on_example_error": False,
}

html_theme = "furo"
html_title = "dip-swingup"
