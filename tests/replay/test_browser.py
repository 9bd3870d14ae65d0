"""The web viewer that `cgdf-explore --serve` starts, opened in a real headless Chromium (Debian's
package, driven by Playwright, WebGL through the SwiftShader software rasteriser).

The viewer draws everything on one canvas, so the page's DOM says nothing about what it shows.
The test checks what a user would see: the page fetches the recording from the explorer's gRPC
proxy, and the viewport fills with the run (coloured gripper markers, energy curves), which a
viewer that is still loading, or failed to connect, does not draw.
"""

from __future__ import annotations

import io
import shutil
import time

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def _coloured_pixels(png: bytes) -> int:
    """Strongly coloured pixels in the views (below the top bar, right of the side panel)."""
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    views = rgb[40:600, 200:980]
    return int((views.max(-1) - views.min(-1) > 100).sum())


def test_headless_chromium_renders_the_served_recording(runs, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    if not shutil.which(CHROMIUM):
        pytest.skip("no chromium on this machine (tools/dev.sh installs Debian's package)")
    from tests.replay.test_serve import serving

    with serving(runs["a"], tmp_path) as (url, _, grpc):
        with playwright.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            fetched = []
            page.on("response", lambda r: fetched.append((r.url, r.status)))
            page.goto(url)  # exactly what the explorer told the user to open
            # Compiling the 40 MB viewer in software takes 10–30 s: wait for content.
            coloured, deadline = 0, time.monotonic() + 120
            while coloured < 500 and time.monotonic() < deadline:
                time.sleep(2)
                coloured = _coloured_pixels(page.screenshot())
            browser.close()
    assert any(f":{grpc}/" in u and "ReadMessages" in u and status == 200
               for u, status in fetched), "the viewer never read the recording from the proxy"
    assert coloured >= 500, f"the viewer drew no run ({coloured} coloured pixels)"
