"""Completion methods by name and the shape check of their output."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.completion.methods import check_completion_shape, complete_many, load_method, method_names
from pdcmap.errors import DataError


def test_method_names_and_baselines_by_name():
    assert method_names() == ["network", "geometry", "hybrid", "residual", "ipbasic", "nearest", "telea"]
    rgb = np.zeros((12, 16, 3), np.uint8)
    depth = np.full((12, 16), 2.0, np.float32)
    depth[4:8, 4:8] = 0
    (d, s), = complete_many(load_method(" IPBasic "), [rgb], [depth], "ipbasic")
    assert d.dtype == np.float32 and s.dtype == np.float32 and d.shape == depth.shape
    assert np.all(d[4:8, 4:8] > 0)


def test_complete_many_refuses_outputs_of_another_shape():
    class Cropping:
        def complete(self, rgb, depth):
            return depth[1:], depth[1:]

    depth = np.ones((12, 16), np.float32)
    with pytest.raises(DataError, match="cropping: completed depth is 16x11 .sigma 16x11. but the raw depth "
                                        "is 16x12"):
        complete_many(Cropping(), [np.zeros((12, 16, 3), np.uint8)], [depth], "cropping")
    check_completion_shape(depth, depth, (12, 16), "fine")  # no error
