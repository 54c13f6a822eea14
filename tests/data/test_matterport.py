"""Matterport3D depth-completion layout: tiny fixtures written by the test and read back."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pdcmap.data.frame import validate_pose
from pdcmap.data.imageio import DataWarning
from pdcmap.data.matterport import MatterportSequence, is_matterport, read_conf
from pdcmap.data.open import detect_kind, open_sequence
from pdcmap.errors import DataError

W, H = 320, 256
HOUSE = "2t7WUuJeko7"
VIEWS = [("d92842ea395c4a4da5ff59a2b481e480", 1, 0), ("d92842ea395c4a4da5ff59a2b481e480", 2, 3)]


def write_house(root, conf=True, prefix="resize_"):
    house = root / HOUSE
    for sub in ("undistorted_color_images", "undistorted_depth_images", "render_depth"):
        (house / sub).mkdir(parents=True)
    rng = np.random.default_rng(0)
    truth = {}
    conf_lines = ["dataset matterport", f"n_images {len(VIEWS)}", "depth_directory undistorted_depth_images",
                  "color_directory undistorted_color_images"]
    for k, (uuid, cam, yaw) in enumerate(VIEWS):
        rendered = np.full((H, W), 1.5 + k, np.float64)
        raw = rendered.copy()
        raw[: H // 2] = 0.0  # the sensor missed the top half
        cv2.imwrite(str(house / "undistorted_depth_images" / f"{prefix}{uuid}_d{cam}_{yaw}.png"),
                    np.rint(raw * 4000).astype(np.uint16))
        cv2.imwrite(str(house / "render_depth" / f"{prefix}{uuid}_d{cam}_{yaw}_mesh_depth.png"),
                    np.rint(rendered * 4000).astype(np.uint16))
        rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        cv2.imwrite(str(house / "undistorted_color_images" / f"{prefix}{uuid}_i{cam}_{yaw}.png"), rgb[:, :, ::-1])
        # A camera-to-world matrix of the canonical (OpenGL) camera: looking along world +x.
        T_gl = np.array([[0, 0, -1, 1.0 + k], [-1, 0, 0, 2.0], [0, 1, 0, 1.5], [0, 0, 0, 1.0]])
        conf_lines.append(f"intrinsics_matrix {1000 + 10 * cam} 0 640 0 {1001 + 10 * cam} 512 0 0 1")
        conf_lines.append(f"scan {uuid}_d{cam}_{yaw}.png {uuid}_i{cam}_{yaw}.jpg " + " ".join(map(str, T_gl.ravel())))
        truth[k] = dict(rgb=rgb, raw=raw.astype(np.float32), rendered=rendered.astype(np.float32), T_gl=T_gl, cam=cam)
    if conf:
        (house / "undistorted_camera_parameters").mkdir()
        (house / "undistorted_camera_parameters" / f"{HOUSE}.conf").write_text("\n".join(conf_lines) + "\n")
    return house, truth


def test_house_with_camera_parameters(tmp_path):
    house, truth = write_house(tmp_path)
    assert is_matterport(house) and is_matterport(tmp_path)
    assert detect_kind(tmp_path) == "matterport"
    seq = open_sequence(tmp_path)
    assert isinstance(seq, MatterportSequence)
    assert len(seq) == 2 and seq.has_poses and seq.has_ground_truth
    for k, frame in enumerate(seq):
        t = truth[k]
        assert frame.rgb.shape == (H, W, 3) and np.array_equal(frame.rgb, t["rgb"])
        assert np.array_equal(frame.depth, t["raw"])  # uint16 / 4000, exact for these values
        assert np.array_equal(frame.depth_gt, t["rendered"])
        assert frame.valid_mask().mean() == pytest.approx(0.5)
        # Intrinsics of the 1280x1024 originals, scaled by 1/4 to the stored 320x256.
        assert frame.intrinsics.fx == pytest.approx((1000 + 10 * t["cam"]) / 4)
        assert frame.intrinsics.fy == pytest.approx((1001 + 10 * t["cam"]) / 4)
        assert frame.intrinsics.cx == pytest.approx((640 + 0.5) / 4 - 0.5)
        assert frame.intrinsics.shape == (H, W)
        validate_pose(frame.T_WC)
        # OpenCV camera looks along +z: the canonical camera looked down -z at world +x.
        assert np.allclose(frame.T_WC[:3, 2], [1, 0, 0])
        assert np.allclose(frame.T_WC[:3, 1], [0, 0, -1])  # image down = world down
        assert np.allclose(frame.T_WC[:3, 3], t["T_gl"][:3, 3])
        assert frame.extras["house"] == HOUSE
    assert seq.intrinsics == seq[0].intrinsics
    assert len(read_conf(house / "undistorted_camera_parameters" / f"{HOUSE}.conf")) == 2


def test_without_camera_parameters_and_resized(tmp_path):
    write_house(tmp_path, conf=False, prefix="")
    with pytest.warns(DataWarning, match="nominal Matterport intrinsics"):
        seq = MatterportSequence(tmp_path / HOUSE, size=(160, 128))
    assert not seq.has_poses
    frame = seq[1]
    assert frame.rgb.shape == (128, 160, 3) and frame.depth.shape == (128, 160)
    assert np.array_equal(frame.T_WC, np.eye(4))
    assert frame.intrinsics.shape == (128, 160)
    assert frame.intrinsics.fx == pytest.approx(1075.0 / 8)
    assert set(np.unique(frame.depth_gt)) == {2.5}  # nearest-neighbour resize keeps values


def test_missing_colour_and_bad_names(tmp_path):
    house, _ = write_house(tmp_path)
    victim = sorted((house / "undistorted_color_images").glob("*.png"))[0]
    victim.unlink()
    with pytest.raises(DataError, match="colour image of depth image .* does not exist"):
        MatterportSequence(house)
    (house / "undistorted_depth_images" / "oddname.png").write_bytes(b"")
    with pytest.raises(DataError, match="unexpected file name"):
        MatterportSequence(house)


def test_raw_and_rendered_size_mismatch(tmp_path):
    house, _ = write_house(tmp_path)
    victim = sorted((house / "render_depth").glob("*.png"))[0]
    cv2.imwrite(str(victim), np.ones((128, 160), np.uint16))
    seq = MatterportSequence(house)
    with pytest.raises(DataError) as err:
        seq[0]
    assert victim.name in str(err.value) and "160x128" in str(err.value)


def test_options_another_reader_takes_are_a_clear_error(tmp_path):
    from pdcmap.errors import ConfigError

    write_house(tmp_path)
    with pytest.raises(ConfigError, match="matterport reader does not take the option 'tolerance'"):
        open_sequence(tmp_path, tolerance=0.05)


def test_saturated_depth_is_no_measurement(tmp_path):
    house, _ = write_house(tmp_path)
    for path in sorted((house / "undistorted_depth_images").glob("*.png")):
        raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        raw[H // 2: H // 2 + 64] = 65535  # a quarter of the image
        cv2.imwrite(str(path), raw)
    seq = open_sequence(tmp_path)
    with pytest.warns(DataWarning, match=r"25\.0 % of the depth pixels hold 65535"):
        frames = list(seq)
    for frame in frames:
        assert frame.valid_mask().mean() == pytest.approx(0.25)
        assert frame.depth.max() < 10.0
