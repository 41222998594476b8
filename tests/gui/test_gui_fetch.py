"""gui_tk.fetch.LatestFetcher without a display: work runs in its worker thread, results
reach the caller only through ``post``; a request replaced before it is taken is never run;
one replaced while running ends but is told it is stale."""

from __future__ import annotations

import queue
import threading

from pairs_cl.gui_tk.fetch import LatestFetcher


def _drain(posted, n, timeout=5.0):
    out = []
    for _ in range(n):
        out.append(posted.get(timeout=timeout))
    return out


def test_newest_request_wins_and_stale_ones_are_marked():
    posted: queue.Queue = queue.Queue()
    clients = []
    f = LatestFetcher(lambda: clients.append(object()) or clients[-1], posted.put)
    release = threading.Event()
    ran, got = [], []
    main = threading.get_ident()

    def work(name, wait=False):
        def w(client):
            assert threading.get_ident() != main  # never on the caller's thread
            ran.append(name)
            if wait:
                release.wait(5)
            return name
        return w

    def done(result, error, current):
        got.append((result, error, current))

    f.submit("input", work("first", wait=True), done)
    while not ran:  # "first" is running
        threading.Event().wait(0.01)
    f.submit("input", work("second"), done)  # replaced before it is taken: never run
    f.submit("input", work("third"), done)
    f.submit("calvi", work("other slot"), done)
    release.set()
    for fn in _drain(posted, 3):
        fn()  # as the Tk thread does
    assert ran == ["first", "other slot", "third"] or ran == ["first", "third", "other slot"]
    assert ("first", None, False) in got  # ended, but stale
    assert ("third", None, True) in got and ("other slot", None, True) in got
    assert all(r != "second" for r, _, _ in got)
    assert len(clients) == 1  # one client, made in the worker
    f.close()


def test_errors_are_handed_to_done():
    posted: queue.Queue = queue.Queue()
    f = LatestFetcher(lambda: None, posted.put)
    got = []

    def boom(client):
        raise OSError("network down")

    f.submit("s", boom, lambda r, e, c: got.append((r, e, c)))
    _drain(posted, 1)[0]()
    assert got[0][0] is None and isinstance(got[0][1], OSError) and got[0][2]
    f.close()
    f.submit("s", boom, lambda *a: got.append(a))  # closed: ignored
    assert posted.empty()
