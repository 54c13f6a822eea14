"""Sequence summaries (what ``pdcmap info`` prints)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pdcmap.data.frame import (
    HOLE_GRAZING,
    HOLE_MATERIAL,
    HOLE_NONE,
    HOLE_RANGE,
    Frame,
    InMemorySequence,
    Intrinsics,
)
from pdcmap.data.layout import read_layout, write_layout
from pdcmap.data.summary import summarize

K = Intrinsics(fx=55.0, fy=55.0, cx=31.5, cy=23.5, width=64, height=48)


def synthetic_frames(n=4):
    frames = []
    for i in range(n):
        depth = np.full((48, 64), 1.0 + i, np.float32)  # frame medians 1, 2, 3, 4 m
        holes = np.zeros((48, 64), np.uint8)
        depth[:, :8] = 0.0
        holes[:, :8] = HOLE_RANGE  # 1/8 of the pixels
        depth[:6, 8:] = np.nan
        holes[:6, 8:] = HOLE_MATERIAL  # 6/48 * 56/64
        depth[6:9, 8:16] = 0.0
        holes[6:9, 8:16] = HOLE_NONE  # invalid but unlabelled
        holes[40:, 40:] = HOLE_GRAZING  # labelled, but the depth is valid there: not counted
        T = np.eye(4)
        T[0, 3] = 0.5 * i  # 1.5 m path
        frames.append(Frame(rgb=np.zeros((48, 64, 3), np.uint8), depth=depth, T_WC=T, timestamp=i / 30,
                            intrinsics=K, depth_gt=np.full((48, 64), 2.0, np.float32), hole_cause=holes))
    return frames


def test_summary_numbers():
    s = summarize(InMemorySequence(synthetic_frames(), name="toy"))
    pixels = 48 * 64
    invalid = 48 * 8 + 6 * 56 + 3 * 8
    assert s.frames == 4 and s.frames_read == 4
    assert (s.width, s.height, s.fx) == (64, 48, 55.0)
    assert s.valid_share == pytest.approx(1 - invalid / pixels)
    assert s.depth_min == pytest.approx(1.0) and s.depth_max == pytest.approx(4.0)
    assert s.frame_median_depth == pytest.approx(2.5)
    assert s.depth_median == pytest.approx(2.5)  # pooled, equal counts per frame: between 2 and 3
    assert s.trajectory_length_m == pytest.approx(1.5)
    assert s.duration_s == pytest.approx(0.1) and s.frame_rate_hz == pytest.approx(30.0)
    assert s.gt_valid_share == pytest.approx(1.0)
    causes = s.invalid_by_cause
    assert causes["range"] == pytest.approx(48 * 8 / pixels)
    assert causes["material"] == pytest.approx(6 * 56 / pixels)
    assert causes["unlabelled"] == pytest.approx(3 * 8 / pixels)
    assert "grazing" not in causes
    assert sum(causes.values()) == pytest.approx(1 - s.valid_share)
    text = s.format()
    assert "invalid depth" in text and "range" in text and "1.50 m" in text
    json.dumps(s.to_dict())  # JSON-friendly


def test_pooled_median_is_exact_to_a_millimetre():
    rng = np.random.default_rng(0)
    frames = synthetic_frames(1)
    frames[0].depth = rng.uniform(0.5, 8.0, (48, 64)).astype(np.float32)
    s = summarize(InMemorySequence(frames))
    assert s.depth_median == pytest.approx(float(np.median(frames[0].depth)), abs=1e-3)
    assert s.invalid_by_cause == {}


def test_stride_and_max_frames_and_layout_round_trip(tmp_path):
    write_layout(tmp_path / "seq", synthetic_frames(6), K, depth_scale=2000)
    seq = read_layout(tmp_path / "seq")
    full = summarize(seq)
    assert full.invalid_by_cause["range"] == pytest.approx(1 / 8)
    assert full.depth_scale == 2000 and full.has_ground_truth
    part = summarize(seq, stride=2, max_frames=2)
    assert part.frames == 6 and part.frames_read == 2
    assert part.depth_max == pytest.approx(3.0)  # frames 0 and 2 only
    assert "2 read for the statistics" in part.format()
    with pytest.raises(ValueError):
        summarize(seq, stride=0)


def test_every_reader_summarises(tmp_path):
    # Fixtures of the reader tests, in their own layouts.
    from test_interiornet import write_scene
    from test_matterport import write_house
    from test_rosbag import write_ros1_bag

    from pdcmap.data.open import open_sequence

    write_scene(tmp_path / "interiornet")
    write_house(tmp_path / "matterport")
    write_ros1_bag(tmp_path / "rgbd.bag")
    expected = {"interiornet": ("InteriorNetSequence", 3), "matterport": ("MatterportSequence", 2),
                "rgbd.bag": ("RosbagSequence", 4)}
    for name, (kind, frames) in expected.items():
        s = summarize(open_sequence(tmp_path / name))
        assert (s.kind, s.frames) == (kind, frames)
        assert 0 < s.valid_share <= 1 and s.depth_median > 0
        text = s.format()
        assert f"frames          {frames}" in text
        assert ("duration" in text) == (kind != "MatterportSequence")  # single views have no time axis
