"""Quaternions, slerp, trajectory interpolation and TUM trajectory files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdcmap.data.frame import validate_pose
from pdcmap.data.poses import (
    Trajectory,
    interpolate_pose,
    matrix_to_quat,
    pose_from_tq,
    quat_to_matrix,
    read_tum_trajectory,
    slerp,
    trajectory_length,
    write_tum_trajectory,
)
from pdcmap.errors import DataError


def random_quaternions(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_quaternion_matrix_round_trip():
    q = random_quaternions(200)
    R = quat_to_matrix(q)
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    q2 = matrix_to_quat(R)
    # q and -q are the same rotation; matrix_to_quat picks qw >= 0.
    assert np.all(q2[:, 3] >= 0)
    assert np.allclose(np.abs(np.sum(q * q2, axis=1)), 1.0, atol=1e-12)
    assert np.allclose(quat_to_matrix(q2), R, atol=1e-12)


def test_known_rotation_and_near_half_turns():
    q = matrix_to_quat(rot_z(math.pi / 2))
    assert np.allclose(q, [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    # 180-degree rotations (trace -1) exercise the non-trace branches.
    for axis in np.eye(3):
        R = 2 * np.outer(axis, axis) - np.eye(3)
        assert np.allclose(quat_to_matrix(matrix_to_quat(R)), R, atol=1e-12)


def test_slerp_endpoints_midpoint_and_shortest_arc():
    q0 = matrix_to_quat(np.eye(3))
    q1 = matrix_to_quat(rot_z(math.radians(90)))
    assert np.allclose(slerp(q0, q1, 0.0), q0)
    assert np.allclose(slerp(q0, q1, 1.0), q1)
    assert np.allclose(quat_to_matrix(slerp(q0, q1, 0.5)), rot_z(math.radians(45)), atol=1e-12)
    # Constant angular speed: a quarter of the way is 22.5 degrees.
    assert np.allclose(quat_to_matrix(slerp(q0, q1, 0.25)), rot_z(math.radians(22.5)), atol=1e-12)
    # -q1 is the same rotation: slerp must take the short way, not the 270-degree one.
    assert np.allclose(quat_to_matrix(slerp(q0, -q1, 0.5)), rot_z(math.radians(45)), atol=1e-12)


def test_interpolate_pose_is_rigid():
    T0 = pose_from_tq([0, 0, 0], random_quaternions(1, 1)[0])
    T1 = pose_from_tq([1, 2, 3], random_quaternions(1, 2)[0])
    T = interpolate_pose(T0, T1, 0.3)
    validate_pose(T)
    assert np.allclose(T[:3, 3], [0.3, 0.6, 0.9])


def test_trajectory_interpolation_and_tolerance():
    stamps = np.array([0.0, 0.01, 0.02, 0.03])
    poses = np.stack([pose_from_tq([t * 100, 0, 0], matrix_to_quat(rot_z(t * 10))) for t in stamps])
    traj = Trajectory.from_poses(stamps, poses)
    assert np.allclose(traj.interpolate(0.01), poses[1])  # exact sample
    mid = traj.interpolate(0.015)
    assert np.allclose(mid[:3, 3], [1.5, 0, 0])
    assert np.allclose(mid[:3, :3], rot_z(0.15), atol=1e-12)
    # Just outside the span but within tolerance: the end pose, never extrapolated.
    assert np.allclose(traj.interpolate(0.035, tolerance=0.02), poses[-1])
    assert np.allclose(traj.interpolate(-0.005, tolerance=0.02), poses[0])
    assert traj.interpolate(0.06, tolerance=0.02) is None
    assert traj.interpolate(-0.03, tolerance=0.02) is None
    assert traj.length == pytest.approx(3.0)


def test_trajectory_interpolation_across_a_gap_needs_a_near_sample():
    stamps = np.array([0.0, 1.0])
    traj = Trajectory.from_poses(stamps, np.stack([np.eye(4), np.eye(4)]))
    assert traj.interpolate(0.5, tolerance=0.02) is None
    assert traj.interpolate(0.99, tolerance=0.02) is not None


def test_tum_trajectory_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(3)
    stamps = 1341841873.0 + np.arange(5) / 30.0
    poses = np.stack([pose_from_tq(rng.normal(size=3), q) for q in random_quaternions(5, 4)])
    path = tmp_path / "traj.txt"
    write_tum_trajectory(path, stamps, poses)
    traj = read_tum_trajectory(path)
    assert np.allclose(traj.timestamps, stamps, atol=1e-6)
    assert np.abs(traj.poses - poses).max() < 1e-14
    assert not list(tmp_path.glob("*.tmp"))


def test_trajectory_length():
    assert trajectory_length([[0, 0, 0], [3, 4, 0], [3, 4, 1]]) == pytest.approx(6.0)
    assert trajectory_length(np.zeros((1, 3))) == 0.0


def test_unsorted_and_duplicate_lines_are_sorted(tmp_path):
    path = tmp_path / "gt.txt"
    path.write_text("2 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n1 5 0 0 0 0 0 1\n")
    traj = read_tum_trajectory(path)
    assert traj.timestamps.tolist() == [1.0, 2.0]
    assert traj.positions[0, 0] == 1.0


@pytest.mark.parametrize(
    "line, message",
    [
        ("1.0 0 0 0 0 0 0 2", "not a unit quaternion"),
        ("1.0 0 0 0 nan 0 0 1", "NaN"),
        ("1.0 0 0 0 0 0 0", "expected 8 values"),
        ("1.0 0 0 zero 0 0 0 1", "not a number"),
        ("1.0 nan 0 0 0 0 0 1", "position is NaN"),
    ],
)
def test_bad_trajectory_lines_name_file_and_line(tmp_path, line, message):
    path = tmp_path / "groundtruth.txt"
    path.write_text("# header\n0.5 0 0 0 0 0 0 1\n" + line + "\n")
    with pytest.raises(DataError) as err:
        read_tum_trajectory(path)
    assert "groundtruth.txt" in str(err.value)
    assert "line 3" in str(err.value)
    assert message in str(err.value)


def test_missing_and_empty_trajectory(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        read_tum_trajectory(tmp_path / "nope.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(DataError, match="no poses"):
        read_tum_trajectory(tmp_path / "empty.txt")
