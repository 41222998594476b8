"""Input frames: conversions and clear refusals."""

import numpy as np
import pytest
import tifffile

import pairs_cl
from pairs_cl import InputError
from pairs_cl.images import check_pair, read_image


def test_shapes_must_match():
    with pytest.raises(InputError, match=r"different shapes.*\(64, 64\).*\(64, 32\)"):
        check_pair(np.zeros((64, 64)), np.zeros((64, 32)))


def test_not_2d_is_refused():
    with pytest.raises(InputError, match="2-D grey image"):
        check_pair(np.zeros((4, 64, 64)), np.zeros((4, 64, 64)))


def test_colour_is_converted_with_a_warning():
    rgb = np.zeros((32, 32, 3), np.uint8)
    rgb[..., 1] = 90
    with pytest.warns(UserWarning, match="colour image"):
        a, _ = check_pair(rgb, rgb)
    assert a.shape == (32, 32) and a[0, 0] == pytest.approx(30.0)


def test_nan_is_refused():
    a = np.ones((32, 32))
    a[3, 4] = np.nan
    with pytest.raises(InputError, match="1 NaN"):
        check_pair(a, a)


def test_window_larger_than_image():
    a = np.random.default_rng(0).random((48, 48), np.float32)  # not blank: that is refused first
    with pytest.raises(InputError, match="larger than the image"):
        pairs_cl.piv(a, a, "accurate", backend="numpy")


def test_read_tiff16_and_png(tmp_path):
    img = (np.arange(64 * 48, dtype=np.uint16).reshape(48, 64) * 17)
    tifffile.imwrite(tmp_path / "a.tif", img)
    back = read_image(tmp_path / "a.tif")
    assert back.dtype == np.uint16 and np.array_equal(back, img)
    import imageio.v3 as iio

    iio.imwrite(tmp_path / "a.png", (img >> 8).astype(np.uint8))
    assert read_image(tmp_path / "a.png").shape == (48, 64)


def test_unreadable_files(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_image(tmp_path / "nope.tif")
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    with pytest.raises(InputError, match="cannot read image"):
        read_image(junk)


@pytest.mark.parametrize("bad", [np.inf, -np.inf, 1e300, -4e38])
def test_values_float32_cannot_hold_are_refused_unconverted(bad):
    # the engine checks frames without converting them: a finite float64 beyond float32's
    # range would otherwise reach the device as inf
    a = np.zeros((32, 32))
    a[5, 7] = bad
    with pytest.raises(InputError, match="1 NaN, infinite or out-of-float32-range"):
        check_pair(a, a, convert=False)
