"""InteriorNet: a tiny scene written in the ViSim layout and read back."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pdcmap.data.frame import Intrinsics, validate_pose
from pdcmap.data.interiornet import GL_TO_CV, InteriorNetSequence, is_interiornet, ray_length_to_z
from pdcmap.data.open import detect_kind, open_sequence
from pdcmap.data.poses import matrix_to_quat
from pdcmap.errors import DataError

W, H = 64, 48
F, CX, CY = 60.0, 32.0, 24.0
STAMPS_NS = [31666668, 71666664, 111666664]


def yaw(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def opencv_pose(i):
    """The camera pose we expect (OpenCV axes): moving along x, turning about world z."""
    T = np.eye(4)
    T[:3, :3] = yaw(0.3 * i) @ np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # optical axis along world y
    T[:3, 3] = [0.5 * i, 0.0, 1.2]
    return T


def write_scene(root, wall_z=2.5, ccam=True, gt_in_sibling=True):
    traj = root / "original_1_1"
    (traj / "cam0" / "data").mkdir(parents=True)
    (traj / "depth0" / "data").mkdir(parents=True)
    gt_dir = root / "velocity_angular_1_1" if gt_in_sibling else traj
    gt_dir.mkdir(exist_ok=True)
    intr = Intrinsics(F, F, CX, CY, W, H)
    lines = ["#timestamp [ns], position.x [m], position.y [m], position.z [m], quaternion.w [], "
             "quaternion.x [], quaternion.y [], quaternion.z []"]
    ccam_lines = ["#VISim camera format version:", "2", "#Camera No.", str(len(STAMPS_NS)), "#<list of cameras>",
                  "#<camera info: f, cx, cy, dist.coeff[0],dist.coeff[1],dist.coeff[2]> <orientation: w,x,y,z> "
                  "<position: x,y,z> <image resolution: width, height>"]
    rng = np.random.default_rng(0)
    for i, ns in enumerate(STAMPS_NS):
        name = f"{ns:019d}.png"
        # A fronto-parallel wall at z = wall_z, stored as ray lengths in millimetres.
        ray = wall_z / ray_length_to_z(np.ones((H, W)), intr)
        cv2.imwrite(str(traj / "depth0" / "data" / name), np.rint(ray * 1000).astype(np.uint16))
        cv2.imwrite(str(traj / "cam0" / "data" / name), rng.integers(0, 255, (H, W, 3), dtype=np.uint8))
        T_gl = opencv_pose(i) @ GL_TO_CV  # what ViSim stores: an OpenGL-style camera
        q = matrix_to_quat(T_gl[:3, :3])  # x y z w
        p = T_gl[:3, 3]
        lines.append(f"{ns},{p[0]:.9f},{p[1]:.9f},{p[2]:.9f},{q[3]:.9f},{q[0]:.9f},{q[1]:.9f},{q[2]:.9f}")
        ccam_lines.append(f"{F} {CX} {CY} 0 0 0 {q[3]} {q[0]} {q[1]} {q[2]} {p[0]} {p[1]} {p[2]} {W} {H}")
    (gt_dir / "cam0_gt.visim").write_text("\n".join(lines) + "\n")
    if ccam:
        (gt_dir / "cam0.ccam").write_text("\n".join(ccam_lines) + "\n")
    return traj


def test_scene_reads_with_z_depth_and_opencv_poses(tmp_path):
    write_scene(tmp_path / "3FO4K5G1L00B")
    scene = tmp_path / "3FO4K5G1L00B"
    assert is_interiornet(scene) and detect_kind(scene) == "interiornet"
    seq = open_sequence(scene)
    assert isinstance(seq, InteriorNetSequence)
    assert len(seq) == 3
    assert seq.intrinsics == Intrinsics(F, F, CX, CY, W, H)
    assert np.allclose(seq.timestamps, np.array(STAMPS_NS) * 1e-9)
    for i, frame in enumerate(seq):
        # Ray lengths became z-depth: the wall is flat at 2.5 m (to the mm quantisation).
        assert np.abs(frame.depth - 2.5).max() < 1e-3
        validate_pose(frame.T_WC)
        assert np.allclose(frame.T_WC, opencv_pose(i), atol=1e-7)
        # The optical axis (camera +z) points along world +y turned by the yaw.
        assert np.allclose(frame.T_WC[:3, 2], yaw(0.3 * i) @ [0, 1, 0], atol=1e-7)


def test_trajectory_folder_with_poses_inside(tmp_path):
    traj = write_scene(tmp_path / "scene", ccam=False, gt_in_sibling=False)
    seq = open_sequence(traj)
    assert len(seq) == 3
    # Without cam0.ccam: InteriorNet's camera (f = 600 at 640x480) scaled to the 64x48 images.
    assert seq.intrinsics.fx == pytest.approx(60.0) and seq.intrinsics.shape == (H, W)
    raw = InteriorNetSequence(traj, depth_is_ray_length=False)
    # Without the conversion the corner pixels read the longer ray length.
    assert raw[0].depth[0, 0] > raw[0].depth[H // 2, W // 2]


def test_missing_pieces(tmp_path):
    traj = write_scene(tmp_path / "scene")
    with pytest.raises(DataError, match="no random_1_1/depth0/data"):
        InteriorNetSequence(tmp_path / "scene", light="random")
    victim = sorted((traj / "cam0" / "data").glob("*.png"))[1]
    victim.unlink()
    with pytest.raises(DataError) as err:
        InteriorNetSequence(traj)
    assert victim.name in str(err.value) and "does not exist" in str(err.value)
    (tmp_path / "scene" / "velocity_angular_1_1" / "cam0_gt.visim").unlink()
    with pytest.raises(DataError, match="cam0_gt.visim"):
        InteriorNetSequence(traj)
