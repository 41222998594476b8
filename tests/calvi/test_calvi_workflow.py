"""The steps the daemon's calibration tasks and the CalVi presenter share
(``pairs_cl.calvi.workflow``): options checked with one readable message each, the views
grouped by camera and plane with the mistakes a user makes refused."""

from __future__ import annotations

import numpy as np
import pytest

from pairs_cl.calvi import Detection
from pairs_cl.calvi.workflow import check_options, filtered, group_views, point_keys
from pairs_cl.errors import ConfigError


def _det(n=9, shape=(100, 120), name="d"):
    ij = np.array([(i, j) for i in range(3) for j in range(3)])[:n]
    return Detection(ij * 10.0 + 5, ij, np.c_[ij * 5.0, np.zeros(n)], shape, name=name)


def test_options_completed_and_refused_with_their_message():
    out = check_options({"pitch": "2.5", "model": "soloff"})
    assert out["pitch"] == 2.5 and out["alternate"] == "none" and out["poses"] == "known"
    for bad, words in [({"pitch": 0}, "target pitch must be a positive number"),
                       ({"model": "magic"}, "calibration model must be one of"),
                       ({"alternate": "rows"}, "needs its depth"),
                       ({"target": "chessboard", "alternate": "rows", "depth": 1},
                        "a chessboard has one level"),
                       ({"cylinder": {"axis_point": [0, 0, 0]}}, "missing axis_direction"),
                       ({"colour": 1}, "no option(s) colour")]:
        with pytest.raises(ConfigError, match=words.replace("(", r"\(").replace(")", r"\)")):
            check_options(bad)


def test_views_grouped_by_camera_and_increasing_z():
    items = [(1, 2.0, "b2", _det(name="b2")), (0, 0.0, "a0", _det(name="a0")),
             (1, -1.0, "b-1", _det(name="b-1"))]
    cams, views, sizes = group_views(items, [0, 1])
    assert cams == [0, 1] and sizes == [(120, 100), (120, 100)]
    assert [[v.name if v is not None else None for v in row] for row in views] == \
        [[None, "a0", None], ["b-1", None, "b2"]]
    with pytest.raises(ConfigError, match="camera 2 has two images at z 2"):
        group_views(items + [(1, 2.0, "again", _det())], [0, 1])
    with pytest.raises(ConfigError, match="camera 3 has no detected target"):
        group_views(items, [0, 1, 2])
    with pytest.raises(ConfigError, match="only 5 points left"):
        group_views([(0, 0.0, "few", _det(5))], [0])
    with pytest.raises(ConfigError, match="no detected target"):
        group_views([(0, 0.0, "none", None)], [0])


def test_points_left_out_by_their_keys():
    d = _det()
    keys = point_keys(d)
    assert keys[4] == (1, 1, 0) and len(keys) == 9
    keep = np.array([k != (1, 1, 0) for k in keys])
    f = filtered(d, keep)
    assert len(f) == 8 and (1, 1, 0) not in point_keys(f) and len(d) == 9
