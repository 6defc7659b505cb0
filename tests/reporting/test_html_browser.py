"""The HTML report in a real browser: headless Chromium (Debian's ``chromium`` package, which
``tools/system-packages.sh`` installs) lays the page out at laptop window widths, and the page
must not scroll sideways: a wide table scrolls inside its own box, a figure shrinks.

The page measures itself: a script added to a copy of ``report.html`` writes the document's
scroll width and its viewport width into the DOM that Chromium dumps.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

CHROMIUM = next(
    (p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None
)
pytestmark = pytest.mark.skipif(
    CHROMIUM is None,
    reason="no Chromium on this machine (tools/system-packages.sh installs Debian's chromium "
    "as root with apt-get)",
)

PROBE = (
    "<script>window.addEventListener('load', () => { const d = document.documentElement;"
    " document.body.setAttribute('data-widths', d.scrollWidth + ' ' + d.clientWidth); });"
    "</script>"
)


def _widths(html: str, width: int, tmp_path) -> tuple[int, int]:
    """(scroll width, viewport width) of the page in a ``width`` pixels wide window."""
    page = tmp_path / f"probe-{width}.html"
    page.write_text(html.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    profile = tmp_path / f"profile-{width}"
    done = subprocess.run(
        [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            "--disable-quic",
            f"--user-data-dir={profile}",
            f"--window-size={width},800",
            "--dump-dom",
            page.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    found = re.search(r'data-widths="(\d+) (\d+)"', done.stdout)
    assert found, f"Chromium gave no measurement: {done.stderr[-2000:]}"
    return int(found.group(1)), int(found.group(2))


@pytest.mark.parametrize("width", [1366, 1024, 800])
def test_the_report_does_not_scroll_sideways(demo, tmp_path, width):
    scroll, viewport = _widths(demo["html"].read_text(encoding="utf-8"), width, tmp_path)
    assert viewport > 0.9 * width - 40
    assert scroll == viewport, f"the page is {scroll - viewport} px wider than a {width} px window"


def test_the_measurement_sees_a_page_that_overflows(demo, tmp_path):
    """Negative control: a block wider than the window must show in the measurement."""
    html = demo["html"].read_text(encoding="utf-8")
    wide = html.replace("</body>", '<div style="width:3000px">wide</div></body>')
    scroll, viewport = _widths(wide, 1024, tmp_path)
    assert scroll > viewport
