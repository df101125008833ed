"""The documentation site builds as docs/site.md says: warnings as errors, every gallery example run.

One Sphinx build (a subprocess, the command of docs/site.md) of a copy of ``docs/``,
``examples/`` and ``README.md`` in a temporary folder: sphinx-gallery writes its pages into
the source tree (``docs/auto_examples``), and the copy keeps the checkout clean and the
build fresh (sphinx-gallery skips examples it has already run in a folder).
"""

from __future__ import annotations

import inspect
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

for module in ("sphinx", "numpydoc", "sphinx_gallery", "myst_parser", "furo"):
    pytest.importorskip(module)  # the docs extra, which the test extra includes

ROOT = Path(__file__).resolve().parents[1]
#: One example per topic of the gallery.
TOPICS = {"plot_tracking", "plot_positioning", "plot_planned_positioning", "plot_study", "plot_sweep", "plot_compare",
          "plot_machine"}


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    work = tmp_path_factory.mktemp("site")
    skip = shutil.ignore_patterns("auto_examples", "sg_execution_times.rst", "__pycache__")
    shutil.copytree(ROOT / "docs", work / "docs", ignore=skip)
    shutil.copytree(ROOT / "examples", work / "examples", ignore=skip)
    shutil.copy2(ROOT / "README.md", work / "README.md")
    out = work / "site-build"
    started = time.perf_counter()
    build = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "docs", str(out)],
                           cwd=work, capture_output=True, text=True, timeout=1200,
                           env={**os.environ, "MPLBACKEND": "Agg"})
    elapsed = time.perf_counter() - started
    print(f"site built in {elapsed:.1f} s")
    return work, out, build


def test_site_builds_without_warnings(site):
    _, out, build = site
    assert build.returncode == 0, build.stderr[-6000:]
    assert "WARNING" not in build.stderr and "ERROR" not in build.stderr, build.stderr[-6000:]
    assert (out / "index.html").is_file()
    # every Markdown page of docs/ is a page of the site, with its images
    for page in sorted((ROOT / "docs").glob("*.md")):
        assert (out / f"{page.stem}.html").is_file(), page.name
    for image in ("sweep_status.png", "machine-ppr-path.png", "fig02_tracking_xi2.png"):
        assert (out / "_images" / image).is_file(), image
    index = (out / "index.html").read_text(encoding="utf-8")
    assert 'href="cli.html#the-engine"' in index  # the README's links to docs/ lead to the site's pages


def test_every_gallery_example_ran_and_made_figures(site):
    work, out, build = site
    examples = {p.stem for p in (ROOT / "examples").glob("plot_*.py")}
    assert examples == TOPICS
    ran = re.search(r"successfully executed (\d+) out of (\d+) file", build.stdout)
    assert ran and ran.group(1) == ran.group(2) == str(len(examples)), build.stdout[-3000:]
    times = (work / "docs" / "auto_examples" / "sg_execution_times.rst").read_text(encoding="utf-8")
    for name in sorted(examples):
        assert f"``{name}.py``" in times, name
        images = sorted((work / "docs" / "auto_examples" / "images").glob(f"sphx_glr_{name}_[0-9][0-9][0-9].png"))
        assert images, f"{name}: no figure"
        page = (out / "auto_examples" / f"{name}.html").read_text(encoding="utf-8")
        assert "sphx-glr-script-out" in page, f"{name}: no printed output"
        for image in images:
            assert image.name in page and (out / "_images" / image.name).is_file(), image.name


def _documented_name(obj) -> str | None:
    """``module.qualname`` of a function or class, where autodoc documents it."""
    if inspect.isclass(obj) or inspect.isfunction(obj):
        return f"{obj.__module__}.{obj.__qualname__}"
    return None  # constants: documented with their module, checked by the build only


def test_api_pages_document_the_public_api(site):
    import labc
    import labc.analysis
    import labc.interop
    import labc.report.figures

    _, out, build = site
    assert build.returncode == 0, build.stderr[-3000:]
    ids = set()
    for page in (out / "api").glob("*.html"):
        ids |= set(re.findall(r'<dt class="sig sig-object py" id="([^"]+)"', page.read_text(encoding="utf-8")))
    public = [getattr(labc, n) for n in labc.__all__]
    public += [getattr(labc.analysis, n) for n in labc.analysis.__all__]
    public += [getattr(labc.report.figures, n) for n in labc.report.figures.__all__]
    public += [getattr(labc.interop, n) for n in labc.interop.__all__]
    names = {n for n in map(_documented_name, public) if n is not None}
    assert "labc.simulate.simulate" in names and "labc.simulate.result.Result" in names
    missing = sorted(names - ids)
    assert not missing, f"not in the API pages: {missing}"
    assert {"labc.simulate.result.Result.plot", "labc.report.machine.machine_figure",
            "labc.analysis.compare.compare"} <= ids
