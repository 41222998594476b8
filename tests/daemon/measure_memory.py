"""Memory a peer can make the daemon use, measured on a daemon subprocess (fake engine).

Run: ``.venv/bin/python tests/daemon/measure_memory.py [--curve]``.  For each attack of
issue 16 a fresh daemon is started (signed, default limits), attacked once over loopback,
and its peak resident memory (``VmHWM``) compared with its resident memory before the
attack.  Prints one line per attack, in MiB.  Not a test (it takes ~1 GiB and ~30 s).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import msgpack
import zmq

KEY = "0123456789abcdef" * 4
MiB = 1 << 20


def _status(pid: int) -> dict[str, int]:
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        k, _, v = line.partition(":")
        if k in ("VmRSS", "VmHWM"):
            out[k] = int(v.split()[0]) * 1024
    return out


def _start(tmp: Path, curve: bool) -> tuple[subprocess.Popen, dict]:
    conn = tmp / "c.json"
    cmd = [sys.executable, "-m", "pairs_cl.daemon", "--backend", "fake", "--state-dir",
           str(tmp / "state"), "--connection", str(conn)]
    if curve:
        cmd.append("--curve")
    env = {**os.environ, "PAIRS_CL_DAEMON_KEY": KEY}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not conn.exists():
        if time.monotonic() > deadline or proc.poll() is not None:
            raise RuntimeError("the daemon did not start")
        time.sleep(0.05)
    time.sleep(1.0)  # imports settled
    return proc, json.loads(conn.read_text())


def _signed(session, content: bytes) -> list[bytes]:
    header = msgpack.packb(session.header("status_request"))
    parts = [header, b"\x80", content]
    return [b"<PAIRS|MSG>", session.sign(parts), *parts]


def attacks():
    from pairs_cl.daemon.protocol import Session

    big = [b"\1" * (30 * MiB) for _ in range(12)]
    s = Session(KEY)
    n = 7_600_000  # 7.6 MiB of empty maps, in arrays of 190 000 under 40 keys
    per, keys = n // 40, 40
    content = bytes([0xDE]) + keys.to_bytes(2, "big") + b"".join(
        msgpack.packb(f"k{i}") + b"\xdd" + per.to_bytes(4, "big") + b"\x80" * per
        for i in range(keys))
    yield "unsigned, 12 x 30 MiB frames after the delimiter", lambda: [
        b"<PAIRS|MSG>", b"0" * 64, b"\x80", b"\x80", b"\x80", *big]
    yield "unsigned, 12 x 30 MiB frames before the delimiter", lambda: [
        *big, b"<PAIRS|MSG>", b"0" * 64, b"\x80", b"\x80", b"\x80"]
    yield "signed, 7.6 MiB of msgpack empty maps", lambda: _signed(s, content)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--curve", action="store_true", help="the daemon runs with --curve; the "
                   "attacker has no client key")
    args = p.parse_args()
    for name, make in attacks():
        with tempfile.TemporaryDirectory() as tmp:
            proc, info = _start(Path(tmp), args.curve)
            try:
                frames = make()
                before = _status(proc.pid)["VmRSS"]
                ctx = zmq.Context()
                sock = ctx.socket(zmq.DEALER)
                sock.linger = 0
                if args.curve:  # a stranger: right server key, its own client keys
                    sock.curve_serverkey = info["curve_server_key"].encode()
                    sock.curve_publickey, sock.curve_secretkey = zmq.curve_keypair()
                sock.connect(f"tcp://127.0.0.1:{info['shell_port']}")
                try:
                    sock.send_multipart(frames, copy=False, flags=zmq.NOBLOCK)
                except zmq.Again:
                    pass  # the handshake never completes: nothing can be sent
                del frames
                time.sleep(4.0)
                st = _status(proc.pid)
                sock.close()
                ctx.term()
                print(f"{name}: peak +{(st['VmHWM'] - before) / MiB:.0f} MiB, "
                      f"after +{(st['VmRSS'] - before) / MiB:.0f} MiB"
                      + (" (curve on, attacker without the client key)" if args.curve else ""),
                      flush=True)
            finally:
                proc.terminate()
                proc.wait(30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
