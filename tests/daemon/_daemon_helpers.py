"""Helpers of the daemon tests (imported by the tests and by conftest.py)."""

from __future__ import annotations

import time

import numpy as np
import zmq

from pairs_cl.daemon import Server
from pairs_cl.daemon.testing import fake_engine_factory

KEY = "0123456789abcdef" * 4


def run_cli(argv, capsys, main=None):
    """``pairs-cl`` daemon subcommands in-process (or any ``main``, e.g. pairs_cl.cli's for
    ``piv --daemon``): (exit status, stdout, stderr)."""
    if main is None:
        from pairs_cl.daemon.cli import main

    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def start_server(tmp_path, *, key=KEY, delay=0.0, gate=None, allowed=None, name="state",
                 **kw) -> Server:
    allowed = [tmp_path / "data"] if allowed is None else allowed
    return Server(tmp_path / name, connection_file=tmp_path / f"{name}.json", key=key,
                  allowed_dirs=allowed, engine_factory=fake_engine_factory(delay, gate),
                  **kw).start()


class Raw:
    """A DEALER that sends arbitrary frames and waits for replies with deadlines."""

    def __init__(self, ctx: zmq.Context, url: str):
        self.sock = ctx.socket(zmq.DEALER)
        self.sock.linger = 0
        self.sock.connect(url)

    def send(self, frames, timeout: float = 2.0) -> None:
        if not self.sock.poll(int(timeout * 1000), zmq.POLLOUT):
            raise TimeoutError("cannot send")
        self.sock.send_multipart(frames, flags=zmq.NOBLOCK)

    def recv(self, timeout: float = 2.0):
        if not self.sock.poll(int(timeout * 1000), zmq.POLLIN):
            return None
        return self.sock.recv_multipart()

    def close(self):
        self.sock.close(linger=0)


def wait_until(pred, timeout: float = 5.0, step: float = 0.01):
    """Poll ``pred`` until true (returns it) or fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(step)
    raise AssertionError(f"condition not met within {timeout} s")


def frames_of(n, pair, dtype=np.uint16):
    a, b = pair
    return [(a.astype(dtype), b.astype(dtype)) for _ in range(n)]


def write_stereo_recording(d, size: int, truth, n_pairs: int, *, seed: int = 4):
    """``n_pairs`` stereo pairs of ``size`` px cameras at +-30 degrees moved by the uniform
    3C displacement ``truth`` (mm), the sheet 0.3 mm off the target plane, written into the
    folder ``d`` as TIFFs with the cameras' calibration file: ``(pairs, calibration)``,
    each pair ``[a1, b1, a2, b2]``."""
    import tifffile

    from pairs_cl import calvi
    from pairs_cl.stereo.synthetic import LaserSheet, Uniform3C, make_recording, make_rig

    rig = make_rig(30.0, image_shape=(size, size))
    recs = make_recording(rig, Uniform3C(*truth), LaserSheet(1.0, offset=0.3), seed=seed,
                          n_pairs=n_pairs)
    pairs = []
    for k, r in enumerate(recs):
        names = []
        for c in (0, 1):
            for f, frame in zip("ab", r.frames[c], strict=True):
                p = d / f"cam{c + 1}_{k}{f}.tif"
                tifffile.imwrite(p, frame)
                names.append(str(p))
        pairs.append(names)
    cal = d / "cams.json"
    calvi.save(list(rig.cameras), cal)
    return pairs, cal
