"""File helpers: PNG images, figures, text files, JSON-plain values."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest
from PIL import Image

from pdcmap.errors import DataError
from pdcmap.io_utils import read_text, to_plain, write_figure, write_image_png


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


def test_write_figure_picks_the_format_from_the_suffix(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 1))
    fig.add_subplot().plot([0, 1], [1, 0])
    for name, fmt in (("a.png", "PNG"), ("b.jpg", "JPEG"), ("c.JPEG", "JPEG")):
        with Image.open(write_figure(tmp_path / name, fig)) as image:
            assert image.format == fmt
    with pytest.raises(DataError, match=r"cannot write a figure as '.gif': name it .png, .jpg, .jpeg"):
        write_figure(tmp_path / "d.gif", fig)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.jpg", "c.JPEG"]


def test_read_text_names_the_file_and_the_problem(tmp_path):
    (tmp_path / "ok.txt").write_text("fine\n")
    assert read_text(tmp_path / "ok.txt") == "fine\n"
    (tmp_path / "binary.txt").write_bytes(b"abc\xff\xfe")
    for path, problem in ((tmp_path / "missing.txt", "index file does not exist"),
                          (tmp_path, "expected the index file, found a folder"),
                          (tmp_path / "binary.txt", "index file is not text (byte 3 is not UTF-8)")):
        with pytest.raises(DataError) as err:
            read_text(path, "index file")
        assert str(err.value) == f"{path}: {problem}"
