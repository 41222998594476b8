"""``image_request`` (1.5) through a real daemon on loopback: the preview equals the block
mean computed here pixel by pixel, the full shape and dtype come back, and the path rules
(outside the allowed dirs, a symlink, a missing file, a non-image, an oversized file, a
bad max_size) answer with the right error; and (1.5) who submitted a job or a task."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pairs_cl.daemon import Client, RemoteError


def _block_mean_loop(img, k):
    """The expected preview, written independently of daemon.images.downsample."""
    h, w = img.shape
    out = np.zeros((-(-h // k), -(-w // k)))
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = img[i * k:(i + 1) * k, j * k:(j + 1) * k].astype(float).mean()
    return out


@pytest.fixture
def tiff16(data_dir):
    import tifffile

    rng = np.random.default_rng(3)
    img = rng.integers(0, 65535, size=(301, 517), dtype=np.uint16)
    p = data_dir / "frame16.tif"
    tifffile.imwrite(p, img)
    return p, img


@pytest.mark.parametrize("max_size,k", [(1024, 1), (128, 5), (100, 6), (16, 33)])
def test_preview_is_the_block_mean(client, tiff16, max_size, k):
    p, img = tiff16
    small, info = client.image(p, max_size=max_size)
    assert info["shape"] == [301, 517] and info["dtype"] == "uint16" and info["factor"] == k
    assert max(small.shape) <= max_size and small.dtype == np.float32
    np.testing.assert_allclose(small, _block_mean_loop(img, k), rtol=1e-6, atol=1e-2)
    assert info["min"] == img.min() and info["max"] == img.max()


@pytest.mark.parametrize("what", ["outside", "relative", "missing", "symlink", "dir"])
def test_path_rules(client, tmp_path, data_dir, tiff16, what):
    outside = tmp_path / "elsewhere.tif"
    outside.write_bytes(tiff16[0].read_bytes())
    path = {"outside": outside, "relative": "frame16.tif", "missing": data_dir / "nope.tif",
            "dir": data_dir}.get(what)
    if what == "symlink":
        path = data_dir / "link.tif"
        path.symlink_to(outside)
    with pytest.raises(RemoteError) as e:
        client.image(path)
    assert e.value.ename == "PathError", e.value


def test_not_an_image(client, data_dir):
    p = data_dir / "notes.png"
    p.write_text("not a PNG at all")
    with pytest.raises(RemoteError) as e:
        client.image(p)
    assert e.value.ename == "ContentError" and "notes.png" in e.value.evalue


@pytest.mark.parametrize("bad,ename", [(8, "LimitError"), (5000, "LimitError"),
                                       ("big", "ContentError"), (True, "ContentError")])
def test_max_size_is_bounded(client, tiff16, bad, ename):
    with pytest.raises(RemoteError) as e:
        client.request("image", {"path": str(tiff16[0]), "max_size": bad})
    assert e.value.ename == ename


def test_file_over_the_size_limit(tmp_path, data_dir, tiff16):
    from _daemon_helpers import start_server

    from pairs_cl.daemon.protocol import Limits

    srv = start_server(tmp_path, name="small", limits=Limits(max_array_bytes=100_000))
    try:
        with Client(srv.connection_file, timeout=5.0) as c:
            with pytest.raises(RemoteError) as e:
                c.image(tiff16[0])  # 311 kB
            assert e.value.ename == "LimitError" and "max_array_bytes" in e.value.evalue
    finally:
        srv.stop()


def test_a_compressed_file_that_decodes_over_the_limit(tmp_path, data_dir):
    """A small file on disk (zlib) whose pixels are over max_array_bytes: LimitError from
    its header, before decoding; the same image within the limit is previewed (control)."""
    import tifffile
    from _daemon_helpers import start_server

    from pairs_cl.daemon.protocol import Limits

    p = data_dir / "zeros.tif"
    tifffile.imwrite(p, np.zeros((600, 600), np.uint16), compression="zlib")
    assert p.stat().st_size < 100_000  # 720 kB of pixels in a few kB
    for limit, ok in ((100_000, False), (1_000_000, True)):
        srv = start_server(tmp_path, name=f"lim{limit}", limits=Limits(max_array_bytes=limit))
        try:
            with Client(srv.connection_file, timeout=5.0) as c:
                if ok:
                    assert c.image(p)[1]["shape"] == [600, 600]
                    continue
                with pytest.raises(RemoteError) as e:
                    c.image(p)
                assert e.value.ename == "LimitError" and "decodes to 720000 bytes" in \
                    e.value.evalue
        finally:
            srv.stop()


def test_a_16bit_megapixel_preview_is_quick(client, data_dir):
    """Latency of a 1 MPx 16-bit preview over loopback (printed; a loose bound)."""
    import tifffile

    img = np.random.default_rng(0).integers(0, 4096, (1024, 1024), dtype=np.uint16)
    p = data_dir / "mpx.tif"
    tifffile.imwrite(p, img)
    client.image(p, max_size=512)  # warm (imports)
    times = []
    for size in (512, 1024):
        t0 = time.perf_counter()
        small, _ = client.image(p, max_size=size)
        times.append(time.perf_counter() - t0)
        assert small.shape == (size, size)
    print(f"\nimage_request 1 MPx uint16: max_size 512 {times[0] * 1e3:.0f} ms, "
          f"1024 {times[1] * 1e3:.0f} ms")
    assert max(times) < 5.0


def test_jobs_and_tasks_say_which_client_submitted_them(server, data_dir, pair):
    with Client(server.connection_file, timeout=5.0) as a, \
            Client(server.connection_file, timeout=5.0) as b:
        p = data_dir / "a0.tif"
        job = a.submit([(p, data_dir / "b0.tif")])
        tid = b.calibrate([{"path": str(p), "z": 0.0}], options={"pitch": 10.0}, fit=False)
        st = b.request("status", {}, channel="control").content
        jobs = {j["job_id"]: j for j in st["jobs"]}
        tasks = {t["task_id"]: t for t in st["tasks"]}
        assert jobs[job]["client"] == a.session.session != b.session.session
        assert tasks[tid]["client"] == b.session.session
