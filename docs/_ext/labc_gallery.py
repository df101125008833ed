"""Sphinx-gallery helpers of labc's documentation site (``docs/conf.py``).

labc's file-writing figure functions (:func:`labc.report.machine.machine_figure`,
:func:`labc.report.figures.histogram_figure`, :func:`labc.report.sweep_report.sweep_figures`,
:func:`labc.report.compare_report.compare_figures`) save PNG files and close their figures,
so sphinx-gallery's Matplotlib scraper never sees them. They return the paths they wrote;
:func:`file_scraper` embeds, after each code block of an example, every PNG file that a
variable of the example names (a :class:`~pathlib.Path`, or a list or tuple of them) and
that it has not embedded yet. Figures still open (``result.plot(...)``) are the Matplotlib
scraper's.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

#: Key of the set of files embedded so far, kept in the namespace of the example's run (one set per run).
_SEEN = "__labc_gallery_embedded__"


def _pngs(value: Any) -> list[Path]:
    """The PNG paths a variable names (a Path, or a list or tuple holding Paths)."""
    items = value if isinstance(value, (list, tuple)) else [value]
    return [p for p in items if isinstance(p, Path) and p.suffix.lower() == ".png"]


def file_scraper(block: Any, block_vars: dict[str, Any], gallery_conf: dict[str, Any]) -> str:
    """Embed the PNG files an example's variables name, once each, in the order of the variables.

    Parameters
    ----------
    block : tuple
        The code block (sphinx-gallery's ``Block``; not used).
    block_vars : dict
        sphinx-gallery's block variables: ``example_globals``, ``image_path_iterator``.
    gallery_conf : dict
        sphinx-gallery's configuration (``src_dir``).

    Returns
    -------
    str
        The reST of the images (empty when there is no new file).
    """
    from sphinx_gallery.scrapers import figure_rst

    namespace = block_vars["example_globals"]
    seen = namespace.setdefault(_SEEN, set())
    images = []
    for value in list(namespace.values()):
        for path in _pngs(value):
            path = path.resolve()
            if path in seen or not path.is_file():
                continue
            seen.add(path)
            target = Path(next(block_vars["image_path_iterator"]))
            shutil.copyfile(path, target)
            images.append(target)
    return figure_rst(images, gallery_conf["src_dir"]) if images else ""
