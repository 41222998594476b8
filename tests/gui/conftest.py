"""Fixtures of the front-end tests: synthetic image folders, a daemon on loopback with the
fake engine (in-process, random ports), its client."""

from __future__ import annotations

import time

import pytest
from _gui_helpers import start_server, write_pairs

from pairs_cl.daemon import Client
from pairs_cl.synthetic import Uniform, make_pair


@pytest.fixture(autouse=True)
def _collect_tk_garbage():
    """Collect after each test in the main thread: Tk objects of a closed window whose
    __del__ ran later in a background thread would raise there."""
    import gc

    yield
    gc.collect()


@pytest.fixture(scope="session")
def frames():
    """Two seeded 128x128 synthetic pairs (uniform shifts 2 and 3 px along x)."""
    return [make_pair((128, 128), Uniform(2.0 + i, -1.0), seed=10 + i) for i in range(2)]


@pytest.fixture
def image_dir(tmp_path, frames):
    return write_pairs(tmp_path / "data" / "images", frames)


@pytest.fixture
def server(tmp_path):
    srv = start_server(tmp_path)
    yield srv
    srv.stop()


@pytest.fixture
def slow_server(tmp_path):
    """Each pass of the fake engine takes 0.3 s."""
    srv = start_server(tmp_path, delay=0.3)
    yield srv
    srv.stop()


@pytest.fixture
def client(server):
    with Client(server.connection_file, timeout=5.0) as c:
        yield c




# -- a display for the view tests ---------------------------------------------------------
_SHOTS: list = []


def _free_display() -> int:
    import os

    for n in range(90, 200):
        if not os.path.exists(f"/tmp/.X{n}-lock") and not os.path.exists(f"/tmp/.X11-unix/X{n}"):
            return n
    raise RuntimeError("no free X display number between :90 and :199")


@pytest.fixture(scope="session")
def display():
    """An X display: $DISPLAY if set, else an Xvfb started here (killed at the end)."""
    import os
    import shutil
    import subprocess

    if os.environ.get("DISPLAY"):
        yield os.environ["DISPLAY"]
        return
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("no DISPLAY and no Xvfb (apt-get install xvfb): the view tests need an "
                    "X server")
    n = _free_display()
    proc = subprocess.Popen([xvfb, f":{n}", "-screen", "0", "1600x1000x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sock = f"/tmp/.X11-unix/X{n}"
    deadline = time.monotonic() + 15
    while not os.path.exists(sock):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            proc.wait(5)
            pytest.fail(f"Xvfb :{n} did not start within 15 s")
        time.sleep(0.05)
    os.environ["DISPLAY"] = f":{n}"
    try:
        yield f":{n}"
    finally:
        del os.environ["DISPLAY"]
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


@pytest.fixture(scope="session")
def shots_dir(tmp_path_factory):
    """Where the screenshots go (outside the repository): $PAIRS_CL_GUI_SHOTS or a
    temporary folder; printed at the end of the run."""
    import os
    from pathlib import Path

    d = os.environ.get("PAIRS_CL_GUI_SHOTS")
    path = Path(d) if d else tmp_path_factory.mktemp("gui-screenshots")
    path.mkdir(parents=True, exist_ok=True)
    _SHOTS.append(path)
    print(f"\nGUI screenshots in {path}")
    return path


def pytest_terminal_summary(terminalreporter):
    for p in _SHOTS:
        terminalreporter.write_line(f"GUI screenshots in {p}")
