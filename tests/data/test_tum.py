"""The TUM RGB-D reader: association, pose interpolation, intrinsics, undistortion, real data."""

from __future__ import annotations


import cv2
import numpy as np
import pytest
from _readers_helpers import write_tum_folder

from pdcmap.data.frame import Intrinsics, validate_pose
from pdcmap.data.imageio import DataWarning
from pdcmap.data.open import detect_kind, open_sequence
from pdcmap.data.poses import quat_to_matrix, slerp
from pdcmap.data.summary import summarize
from pdcmap.data.tum import TUM_CAMERAS, TumSequence, associate, detect_tum_camera, read_tum
from pdcmap.errors import DataError


# ------------------------------------------------------------------------ real data
def test_teddy_every_frame_gets_a_pose(teddy_path):
    seq = read_tum(teddy_path)
    assert len(seq) == 95
    assert seq.skipped_no_pose == 0 and seq.skipped_no_rgb == 0
    assert seq.intrinsics == Intrinsics(535.4, 539.2, 320.1, 247.6, 640, 480)
    assert seq.depth_scale == 5000
    for T in seq.poses:
        validate_pose(T)
    stamps = seq.timestamps
    assert np.all(np.diff(stamps) > 0)
    assert stamps[0] == pytest.approx(1341841873.405990)  # the depth timestamp
    assert detect_kind(teddy_path) == "tum"


def test_teddy_pose_is_slerp_of_the_bracketing_ground_truth(teddy_path):
    seq = read_tum(teddy_path)
    gt = np.array([[float(v) for v in ln.split()] for ln in (teddy_path / "groundtruth.txt").read_text().splitlines()
                   if ln and not ln.startswith("#")])
    for k in (1, 40, 94):
        t = seq.timestamps[k]
        i = np.searchsorted(gt[:, 0], t)
        a, b = gt[i - 1], gt[i]
        s = (t - a[0]) / (b[0] - a[0])
        assert 0 < s < 1
        expected_t = (1 - s) * a[1:4] + s * b[1:4]
        expected_R = quat_to_matrix(slerp(a[4:8], b[4:8], s))
        T = seq.poses[k]
        assert np.allclose(T[:3, 3], expected_t, atol=1e-9)
        assert np.allclose(T[:3, :3], expected_R, atol=1e-6)
    # The first depth frame precedes the first pose by 9 ms (< 20 ms): it gets that pose.
    assert seq.timestamps[0] < gt[0, 0]
    assert np.allclose(seq.poses[0][:3, 3], gt[0, 1:4])


def test_teddy_frames_and_statistics(teddy_path):
    seq = read_tum(teddy_path)
    frame = seq[0]
    assert frame.rgb.shape == (480, 640, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (480, 640) and frame.depth.dtype == np.float32
    assert frame.timestamp == seq.timestamps[0]
    s = summarize(seq)
    # Measured on the 95 frames: valid 76.8 %, median over frames of per-frame medians
    # 2.485 m (the "about 2.5 m" of the data README), pooled median 2.744 m,
    # range 0.567-9.870 m, camera path 2.35 m.
    assert s.frames == 95
    assert s.valid_share == pytest.approx(0.768, abs=0.01)
    assert s.frame_median_depth == pytest.approx(2.485, abs=0.03)
    assert s.depth_median == pytest.approx(2.744, abs=0.03)
    assert 0.5 < s.depth_min < 0.65 and 9.5 < s.depth_max < 10.0
    assert s.trajectory_length_m == pytest.approx(2.35, abs=0.1)


# ------------------------------------------------------------------ synthetic folders
def test_association_and_interpolated_poses(tmp_path):
    info = write_tum_folder(tmp_path / "seq", n=5, rgb_offset=0.004)
    seq = read_tum(info["root"])
    assert len(seq) == 5
    assert np.allclose(seq.timestamps, info["depth_t"])
    for t, T in zip(seq.timestamps, seq.poses):
        # Poses are sampled at 100 Hz offset from the depth times: interpolated, exact.
        assert np.allclose(T, info["truth"](t), atol=1e-8)
    frame = seq[2]
    assert frame.depth[0, 0] == pytest.approx(2.02, abs=1e-3)
    assert frame.extras["depth_path"].endswith(f"{info['depth_t'][2]:.6f}.png")


def test_colour_beyond_tolerance_is_skipped(tmp_path):
    info = write_tum_folder(tmp_path / "seq", n=3, rgb_offset=0.03)
    with pytest.warns(DataWarning, match="no colour image within 0.02 s"):
        with pytest.raises(DataError, match="no frame has both"):
            read_tum(info["root"])
    seq = read_tum(info["root"], tolerance=0.04)
    assert len(seq) == 3 and seq.skipped_no_rgb == 0


def test_associate_nearest_within_tolerance():
    ref = np.array([0.0, 0.1, 0.2])
    idx = associate(np.array([-0.05, 0.01, 0.149, 0.151, 0.5]), ref, 0.06)
    assert idx.tolist() == [0, 0, 1, 2, -1]
    assert associate(np.array([1.0]), np.array([]), 0.1).tolist() == [-1]


def test_intrinsics_from_file_argument_and_name(tmp_path):
    info = write_tum_folder(tmp_path / "rgbd_dataset_freiburg3_x", n=2)
    assert read_tum(info["root"]).intrinsics == Intrinsics(55, 55, 31.5, 23.5, 64, 48)
    override = Intrinsics(60, 61, 31, 23, 64, 48)
    assert read_tum(info["root"], intrinsics=override).intrinsics == override
    (info["root"] / "intrinsics.txt").unlink()
    seq = read_tum(info["root"], check_files=True)
    assert seq.intrinsics == TUM_CAMERAS["fr3"].intrinsics
    with pytest.raises(DataError, match="camera is 640x480"):
        seq[0]  # 64x48 images do not fit the fr3 camera: a clear error
    assert detect_tum_camera("rgbd_dataset_freiburg1_desk") == "fr1"
    assert detect_tum_camera("fr2_pioneer_360") == "fr2"
    assert detect_tum_camera("office") is None


def test_a_sequence_opened_as_dot_is_named_and_its_camera_found_from_the_resolved_path(tmp_path, monkeypatch):
    import warnings

    info = write_tum_folder(tmp_path / "rgbd_dataset_freiburg3_x", n=2, intrinsics_line=None)
    monkeypatch.chdir(info["root"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)  # no "unknown TUM camera"
        seq = open_sequence(".")
    assert seq.name == "rgbd_dataset_freiburg3_x" and seq.intrinsics == TUM_CAMERAS["fr3"].intrinsics
    monkeypatch.chdir(info["root"] / "depth")
    assert open_sequence("..").name == "rgbd_dataset_freiburg3_x"


def test_unknown_camera_warns_and_uses_default(tmp_path):
    info = write_tum_folder(tmp_path / "mystery", n=2, intrinsics_line=None)
    with pytest.warns(DataWarning, match="unknown TUM camera"):
        seq = read_tum(info["root"])
    assert seq.intrinsics.fx == 525.0


def test_freiburg1_is_undistorted_or_warned(tmp_path):
    info = write_tum_folder(tmp_path / "rgbd_dataset_freiburg1_xyz", n=1, width=640, height=480,
                            intrinsics_line=None)
    root = info["root"]
    # A checkerboard depth image with two values: nearest-neighbour undistortion may only
    # move values around, never blend them.
    depth_file = next((root / "depth").glob("*.png"))
    yy, xx = np.mgrid[:480, :640]
    board = np.where(((xx // 40) + (yy // 40)) % 2 == 0, 1.0, 3.0)
    cv2.imwrite(str(depth_file), np.rint(board * 5000).astype(np.uint16))
    seq = read_tum(root)
    assert seq.undistorter is not None
    d = seq[0].depth
    assert set(np.unique(d)) <= {0.0, 1.0, 3.0}
    assert not np.array_equal(d, board.astype(np.float32))  # pixels did move
    # Near the principal point distortion is negligible.
    cy, cx = int(seq.intrinsics.cy), int(seq.intrinsics.cx)
    assert np.array_equal(d[cy - 5:cy + 5, cx - 5:cx + 5], board[cy - 5:cy + 5, cx - 5:cx + 5])
    with pytest.warns(DataWarning, match="not undistorted"):
        raw = read_tum(root, undistort=False)
    assert np.array_equal(raw[0].depth, board.astype(np.float32))


def test_reading_is_lazy(tmp_path):
    info = write_tum_folder(tmp_path / "seq", n=3)
    seq = read_tum(info["root"])
    victim = next((info["root"] / "rgb").glob("*.png"))
    victim.unlink()  # after opening: only loading that frame fails
    assert seq[1].rgb.shape == (48, 64, 3)
    with pytest.raises(DataError, match="does not exist") as err:
        seq[0]
    assert victim.name in str(err.value)


def test_trajectory_override_and_missing_groundtruth(tmp_path):
    info = write_tum_folder(tmp_path / "seq", n=2)
    moved = tmp_path / "poses.txt"
    (info["root"] / "groundtruth.txt").rename(moved)
    with pytest.raises(DataError, match="no trajectory file"):
        read_tum(info["root"])
    seq = read_tum(info["root"], trajectory=moved)
    assert np.allclose(seq.poses[1], info["truth"](seq.timestamps[1]), atol=1e-8)
    assert isinstance(open_sequence(info["root"], trajectory=moved), TumSequence)
