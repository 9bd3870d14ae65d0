"""`cgdf-explore --serve`: it prints the address that opens the run, answers there on loopback
only, and leaves nothing behind (no listener, no temporary files) after Ctrl-C or SIGTERM."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

from explorer.serve import viewer_url


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def serving(run, tmp_path, stop=signal.SIGTERM, extra=()):
    """The explorer serving ``run`` (temporary files under ``tmp_path``): yields the URL it
    printed and its ports, then stops it with ``stop`` and checks it exited cleanly."""
    web, grpc = free_port(), free_port()
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    proc = subprocess.Popen([sys.executable, "-m", "explorer.cli", str(run), "--serve",
                             "--web-port", str(web), "--grpc-port", str(grpc), *extra],
                            stdout=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)  # its own group, to reap if it hangs
    try:
        match = None
        while match is None:  # the address is printed only once the viewer answers
            line = proc.stdout.readline()
            assert line, "the explorer ended without printing an address"
            match = re.search(r"(http://\S+)", line)
        yield match.group(1), web, grpc
    finally:
        proc.send_signal(stop)
        try:
            code = proc.wait(timeout=20)
        except subprocess.TimeoutExpired:  # fail, but leave no explorer or viewer running
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            raise
        finally:
            proc.stdout.close()
    assert code == 0


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT])
def test_serve_prints_the_url_that_opens_the_run_and_cleans_up(runs, tmp_path, stop):
    with serving(runs["a"], tmp_path, stop) as (url, web, grpc):
        assert url == viewer_url(web, grpc) and "?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A" in url
        assert list(tmp_path.glob("cgdf-explore-*/explore.rrd"))  # the recording it serves
        page = urllib.request.urlopen(url, timeout=5).read()
        assert b"<html" in page.lower()
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/re_viewer_bg.wasm", timeout=5) as w:
            assert w.status == 200
        listening = subprocess.run(["ss", "-ltn"], capture_output=True, text=True).stdout
        ours = [ln for ln in listening.splitlines() if f":{web} " in ln or f":{grpc} " in ln]
        assert len(ours) >= 2 and all("127.0.0.1" in ln for ln in ours)  # loopback only
    time.sleep(0.5)
    for port in (web, grpc):
        with socket.socket() as s:
            assert s.connect_ex(("127.0.0.1", port)) != 0, f"port {port} still listening"
    assert list(tmp_path.iterdir()) == []  # the temporary recording is gone


def test_serve_keeps_a_recording_the_user_named(runs, tmp_path):
    saved = tmp_path / "kept.rrd"
    with serving(runs["a"], tmp_path, extra=("--save", str(saved))):
        pass
    assert saved.stat().st_size > 0 and sorted(p.name for p in tmp_path.iterdir()) == ["kept.rrd"]


def test_a_port_in_use_is_reported(runs, tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "explorer.cli", str(runs["a"]), "--serve",
                              "--web-port", str(port), "--grpc-port", str(free_port())],
                             capture_output=True, text=True, timeout=90,
                             env={**os.environ, "TMPDIR": str(tmp_path)})
    assert out.returncode == 2 and "viewer" in out.stderr
    assert list(tmp_path.iterdir()) == []
