"""report.html in a real browser: Debian's headless Chromium loads the report of a recorded run
(a synthetic bag with the transform tree, analysed and reported as ``scripts/analyse`` does)
with the network off (targeting_bag.browser: every connection to a closed loopback port, no
name resolution) and must make no request outside the file, log no console error, and draw
the error plot and the 3-D view of the cell: their screenshots, as Chromium painted them, are
not blank. A page with an external image and a console error shows that both are caught.

Nothing is installed at run time: ``chromium`` comes from the system (``.ci/run`` installs
the Debian package when it is missing).
"""

from __future__ import annotations

import io
import shutil

import numpy as np
import pytest
from matplotlib import image as mpimg

from targeting_bag import analysis, browser, report, synthetic

pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    shutil.which(browser.CHROMIUM) is None, reason="chromium is not installed (.ci/run installs it)")]


def drawn_fraction(png: bytes) -> tuple[float, int]:
    """Share of pixels that are not (near) white, and the number of distinct colours."""
    pixels = mpimg.imread(io.BytesIO(png), format="png")[..., :3]
    inked = np.any(pixels < 0.9, axis=-1)
    colours = len(np.unique((pixels.reshape(-1, 3) * 255).astype(np.uint8), axis=0))
    return float(inked.mean()), colours


@pytest.fixture(scope="module")
def report_html(tmp_path_factory):
    folder = tmp_path_factory.mktemp("report")
    messages, _, _ = synthetic.simulate_run([synthetic.GoalSpec(0.0), synthetic.GoalSpec(30.0)], transforms=True)
    synthetic.write_bag(folder / "bag", messages)
    files = report.write_report(analysis.analyse_bag(folder / "bag"), folder / "report")
    assert "cell" in files
    return files["html"]


@pytest.fixture(scope="module")
def chromium():
    with browser.Browser() as opened:
        yield opened


def test_report_renders_offline_without_errors(chromium, report_html):
    page = chromium.load(report_html, ("errors", "cell"))
    assert page.requests and all(url.startswith(("file:", "data:")) for url in page.requests), page.requests
    assert page.external_requests == []
    assert page.errors == [], page.console
    drawn = {image.alt: image for image in page.images}
    for alt in ("errors", "path", "cell"):
        assert drawn[alt].natural_width > 0 and drawn[alt].width > 300, drawn[alt]
    for alt, png in page.screenshots.items():
        inked, colours = drawn_fraction(png)
        assert inked > 0.02 and colours > 20, (alt, inked, colours)


def test_external_resources_and_console_errors_are_caught(chromium, tmp_path):
    page_file = tmp_path / "bad.html"
    page_file.write_text("<!DOCTYPE html><html><body><img alt='remote' src='http://example.invalid/x.png'>"
                         "<script>console.error('drawn wrong')</script></body></html>")
    page = chromium.load(page_file)
    assert page.external_requests == ["http://example.invalid/x.png"]
    assert any("drawn wrong" in e for e in page.errors)
    assert any("example.invalid" in text for level, text in page.console if level == "error"), page.console
