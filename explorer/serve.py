"""The web viewer of a recording, served by the rerun binary on loopback: started as a child,
announced with the address that opens the recording (checked to answer first), and stopped on
exit, Ctrl-C or SIGTERM (the command then removes its temporary folder)."""

from __future__ import annotations

import signal
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

HOST = "127.0.0.1"


class ServeError(ValueError):
    """The viewer did not start or did not answer (a port in use, a missing binary): reported
    like a bad argument, one line and status 2."""


def viewer_url(web_port: int, grpc_port: int) -> str:
    """The page that opens the served recording (the bare page is rerun's empty welcome)."""
    proxy = f"rerun+http://{HOST}:{grpc_port}/proxy"
    return f"http://{HOST}:{web_port}/?url={urllib.parse.quote(proxy, safe='')}"


def rerun_binary() -> str:
    """The viewer binary itself (the ``rerun`` script on PATH is a Python wrapper that would
    outlive a stop signal as an orphaned child)."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / "rerun"
        if exe.is_file():
            return str(exe)
    except ImportError:
        pass
    raise FileNotFoundError("the rerun viewer binary (package rerun_cli of rerun-sdk) is missing")


def serve(rrd: str | Path, web_port: int, grpc_port: int, *, workdir: Path, what: str = "",
          timeout: float = 60.0) -> int:
    """Serves ``rrd`` (``what``: the runs it holds, for the message) until Ctrl-C or SIGTERM
    (status 0), keeping the viewer's output in ``workdir`` (the caller's, who removes it)."""
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    proc, log = None, open(workdir / "viewer.log", "wb")
    try:
        cmd = [rerun_binary(), "--bind", HOST, "--serve-web", "--web-viewer-port", str(web_port),
               "--port", str(grpc_port), str(rrd)]
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                preexec_fn=_die_with_parent)
        url = viewer_url(web_port, grpc_port)
        _wait_until_answering(proc, f"http://{HOST}:{web_port}/", workdir / "viewer.log", timeout)
        print(f"serving {what or rrd} at {url}\n(open that address; Ctrl-C stops)", flush=True)
        proc.wait()
        raise ServeError(f"the viewer stopped (exit {proc.returncode}): "
                         f"{_tail(workdir / 'viewer.log')}")
    except KeyboardInterrupt:
        return 0
    finally:
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        log.close()
        signal.signal(signal.SIGTERM, previous)


def make_workdir() -> Path:
    return Path(tempfile.mkdtemp(prefix="cgdf-explore-"))


def _wait_until_answering(proc, url: str, log: Path, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise ServeError(f"the viewer exited (code {proc.returncode}) before answering: "
                             f"{_tail(log)}")
        try:
            with urllib.request.urlopen(url, timeout=1) as reply:
                if reply.status == 200:
                    return
        except OSError:
            time.sleep(0.2)
    raise ServeError(f"the viewer did not answer at {url} within {timeout:.0f} s: {_tail(log)}")


def _tail(log: Path, lines: int = 5) -> str:
    try:
        text = log.read_text(errors="replace").strip().splitlines()
    except OSError:
        return "(no output)"
    return " | ".join(text[-lines:]) or "(no output)"


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _die_with_parent() -> None:
    """In the child: be killed if the explorer dies without stopping us (Linux)."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
