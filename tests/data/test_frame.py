"""The sequence base class: typed attributes, and views of its first frames or of a range of frames."""

from __future__ import annotations

import numpy as np
import pytest

import conftest

from pdcmap.data.frame import FirstFrames, FrameRange, Sequence
from pdcmap.errors import ConfigError


def test_an_in_memory_sequence_has_the_documented_defaults():
    seq = conftest.make_holey_sequence()
    assert (seq.path, seq.depth_scale, seq.meta, seq.scene_mesh_path) == (None, None, None, None)
    assert seq.location == seq.name == "holey"


def test_first_frames_is_a_shorter_view_of_the_same_sequence():
    seq = conftest.make_holey_sequence(n_frames=5)
    first = seq.first(3)
    assert isinstance(first, FirstFrames) and isinstance(first, Sequence)
    assert len(first) == 3 and first.name == seq.name and first.intrinsics == seq.intrinsics
    np.testing.assert_array_equal(first.timestamps, seq.timestamps[:3])
    np.testing.assert_array_equal(first.poses, seq.poses[:3])
    np.testing.assert_array_equal(first[-1].depth, seq[2].depth)
    assert first.has_ground_truth and len(seq.first(10)) == 5
    with pytest.raises(IndexError):
        first[3]
    with pytest.raises(ConfigError, match="must be >= 1"):
        seq.first(0)


def test_a_frame_range_is_a_view_of_later_frames():
    seq = conftest.make_holey_sequence(n_frames=6)
    later = seq.between(2, 5)
    assert isinstance(later, FrameRange) and (later.start, later.stop) == (2, 5) and len(later) == 3
    np.testing.assert_array_equal(later.timestamps, seq.timestamps[2:5])
    np.testing.assert_array_equal(later.poses, seq.poses[2:5])
    np.testing.assert_array_equal(later[0].depth, seq[2].depth)
    np.testing.assert_array_equal(later[-1].rgb, seq[4].rgb)
    assert len(seq.between(4)) == 2 and len(seq.between(1, 99)) == 5  # to the end; clipped to it
    with pytest.raises(IndexError):
        later[3]
    for start, stop in ((6, None), (3, 3), (-1, 2)):
        with pytest.raises(ConfigError, match="hold no frame"):
            seq.between(start, stop)


def test_first_frames_of_a_layout_keep_its_files(tmp_path):
    from pdcmap.data.layout import read_layout, write_layout

    seq = conftest.make_holey_sequence()
    write_layout(tmp_path / "seq", list(seq), seq.intrinsics, depth_scale=2000.0)
    (tmp_path / "seq" / "meta.yaml").write_text("scene: {family: office}\n")
    layout = read_layout(tmp_path / "seq")
    first = layout.first(2)
    assert first.path == layout.path == first.location
    assert first.depth_scale == 2000.0 and first.meta == {"scene": {"family": "office"}}
    assert first.scene_mesh_path is None
