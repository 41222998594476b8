"""Folder-watch live mode (the presenter, no display): complete new pairs are pushed once,
files still being written wait, old pairs are skipped, and a real daemon's preview answers."""

from __future__ import annotations

import numpy as np
import pytest
import tifffile
from _gui_helpers import wait_until, write_pairs

from pairs_cl.gui_tk.inputs import InputSpec
from pairs_cl.gui_tk.watch import FolderWatch


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _watch(folder, pushes, clock, **kw):
    spec = InputSpec(folder=str(folder))  # the default patterns *_a.tif / *_b.tif
    return FolderWatch(spec, lambda a, b: pushes.append((a, b)) or True, clock=clock,
                       stable_s=0.3, **kw)


def test_new_complete_pairs_are_pushed_once_and_partial_files_wait(tmp_path, frames):
    folder = write_pairs(tmp_path / "acq", frames, n=1)  # there before the watch
    pushes, clock = [], Clock()
    w = _watch(folder, pushes, clock)
    assert w.poll_once() == 0 and not pushes  # existing pairs are not previewed
    p = frames[1]
    tifffile.imwrite(folder / "run_001_a.tif", p.frame_a)
    data = (folder / "run_000_b.tif").read_bytes()
    (folder / "run_001_b.tif").write_bytes(data[: len(data) // 3])  # still being written
    clock.t = 1.0
    assert w.poll_once() == 0
    clock.t = 2.0
    tifffile.imwrite(folder / "run_001_b.tif", p.frame_b)  # finished: a new size
    assert w.poll_once() == 0  # changed since the last look: not stable yet
    clock.t = 2.1
    assert w.poll_once() == 0  # stable for 0.1 s only
    clock.t = 2.5
    assert w.poll_once() == 1 and len(pushes) == 1
    a, b = pushes[0]
    assert np.array_equal(a, p.frame_a.astype(a.dtype)) and np.array_equal(
        b, p.frame_b.astype(b.dtype))
    clock.t = 3.0
    assert w.poll_once() == 0 and len(pushes) == 1  # never twice
    assert (w.found, w.pushed, w.skipped, w.errors) == (1, 1, 0, 0)
    assert "1 new pairs, pushed 1" in w.text()


def test_a_burst_pushes_the_newest_and_counts_the_rest_skipped(tmp_path, frames):
    folder = tmp_path / "acq"
    folder.mkdir()
    pushes, clock = [], Clock()
    w = _watch(folder, pushes, clock, burst=1)
    assert w.poll_once() == 0 and w.state == "waiting" and "waiting" in w.text()
    write_pairs(folder, frames, n=4)
    w.poll_once()
    clock.t = 1.0
    assert w.poll_once() == 1
    assert (w.found, w.pushed, w.skipped) == (4, 1, 3)
    newest = frames[3 % len(frames)].frame_a
    assert np.array_equal(pushes[0][0], newest.astype(pushes[0][0].dtype))


def test_unreadable_and_refused_pairs_are_counted(tmp_path, frames):
    folder = tmp_path / "acq"
    folder.mkdir()
    clock = Clock()
    answers = iter([False, True])
    w = FolderWatch(InputSpec(folder=str(folder)), lambda a, b: next(answers), clock=clock,
                    stable_s=0.0, include_existing=True, burst=3)
    write_pairs(folder, frames, n=2)
    (folder / "run_002_a.tif").write_bytes(b"not a tiff at all")
    (folder / "run_002_b.tif").write_bytes(b"not a tiff at all")
    w.poll_once()
    clock.t = 1.0
    w.poll_once()
    assert w.found == 3 and w.errors == 1 and "run_002_a.tif" in w.last_error
    assert w.pushed + w.dropped == 2 and w.dropped == 1


def test_watch_through_a_real_daemon_s_preview(tmp_path, frames, client):
    """The watcher's pushes come back as preview results to the window's LiveFeed."""
    from pairs_cl.gui_tk.live import LiveFeed

    folder = tmp_path / "acq"
    folder.mkdir()
    feed = LiveFeed(client)
    feed.start()
    wait_until(lambda: feed.poll() is not None or feed.state == "on", timeout=10)
    pv = client.preview()
    w = FolderWatch(InputSpec(folder=str(folder)), pv.push, poll_s=0.05, stable_s=0.1)
    w.start()
    try:
        shown = []
        for i in range(2):  # an acquisition writing a pair every half second
            write_pairs(folder / ".." / "tmp", frames[i:], n=1)
            for f in sorted((folder / ".." / "tmp").glob("*.tif")):
                f.rename(folder / f.name.replace("run_000", f"run_{i:03d}"))
            try:
                wait_until(lambda i=i: shown.append(feed.poll()) or w.pushed > i, timeout=20)
            except AssertionError:
                raise AssertionError((i, w.text(), w.state, w.last_error,
                                      sorted(p.name for p in folder.iterdir()))) from None
        # the daemon may drop a pair that a newer one overtook: all arrive, one at least
        # is processed and shown
        wait_until(lambda: shown.append(feed.poll()) or (
            feed.received >= 2 and feed.results >= 1), timeout=20)
        ds = [d for d in shown if d is not None][-1]
        assert ds.u.shape[0] > 0, (feed.text(), w.text())
        assert w.pushed == 2 and w.found == 2 and w.errors == 0, w.text()
    finally:
        w.stop()
        pv.close()
        feed.stop()
    assert w.state == "stopped" and not w._thread.is_alive()


@pytest.mark.parametrize("n", [3])
def test_sequence_template_pairs_are_watched(tmp_path, frames, n):
    folder = tmp_path / "seq"
    folder.mkdir()
    pushes, clock = [], Clock()
    spec = InputSpec(folder=str(folder), mode="sequence", template="img_{:03d}.tif",
                     pairing="time-resolved")
    w = FolderWatch(spec, lambda a, b: pushes.append(1) or True, clock=clock, stable_s=0.0)
    w.poll_once()
    for i in range(n):
        tifffile.imwrite(folder / f"img_{i:03d}.tif", frames[0].frame_a)
    w.poll_once()
    clock.t = 1.0
    w.poll_once()
    assert w.found == n - 1 and len(pushes) == n - 1  # 0-1, 1-2
