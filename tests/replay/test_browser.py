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
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _coloured_pixels(png: bytes) -> int:
    """Strongly coloured pixels in the views (below the top bar, right of the side panel)."""
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    views = rgb[40:600, 200:980]
    return int((views.max(-1) - views.min(-1) > 100).sum())


def test_headless_chromium_renders_the_served_recording(runs):
    playwright = pytest.importorskip("playwright.sync_api")
    if not shutil.which(CHROMIUM):
        pytest.skip("no chromium on this machine (tools/dev.sh installs Debian's package)")
    web, grpc = _free_port(), _free_port()
    server = subprocess.Popen([sys.executable, "-m", "explorer.cli", str(runs["a"]), "--serve",
                               "--web-port", str(web), "--grpc-port", str(grpc)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with playwright.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            fetched = []
            page.on("response", lambda r: fetched.append((r.url, r.status)))
            proxy = f"rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
            for _ in range(60):  # the server starts within seconds
                try:
                    page.goto(f"http://127.0.0.1:{web}/?url={proxy}&renderer=webgl")
                    break
                except playwright.Error:
                    time.sleep(0.5)
            # Compiling the 40 MB viewer in software takes 10–30 s: wait for content.
            coloured, deadline = 0, time.monotonic() + 120
            while coloured < 500 and time.monotonic() < deadline:
                time.sleep(2)
                coloured = _coloured_pixels(page.screenshot())
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=20)
    assert any(f":{grpc}/" in url and "ReadMessages" in url and status == 200
               for url, status in fetched), "the viewer never read the recording from the proxy"
    assert coloured >= 500, f"the viewer drew no run ({coloured} coloured pixels)"
