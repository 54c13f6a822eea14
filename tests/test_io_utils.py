"""File helpers: PNG images, JSON-plain values."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from PIL import Image

from pdcmap.io_utils import to_plain, write_image_png


def test_write_image_png_round_trips_and_leaves_no_temporary(tmp_path):
    rgb = np.random.default_rng(0).integers(0, 256, (7, 9, 3)).astype(np.uint8)
    path = write_image_png(tmp_path / "sub" / "image.png", rgb)
    np.testing.assert_array_equal(np.asarray(Image.open(path)), rgb)
    assert [p.name for p in path.parent.iterdir()] == ["image.png"]


def test_to_plain_gives_json_values():
    @dataclass
    class Inner:
        t: tuple = (1, 2)
        x: float = float("inf")

    plain = to_plain({"a": Inner(), 3: np.arange(3), "b": np.float32(0.5), "n": [np.int64(4), None]})
    assert plain == {"a": {"t": [1, 2], "x": "inf"}, "3": [0, 1, 2], "b": 0.5, "n": [4, None]}
    assert json.loads(json.dumps(plain)) == plain
