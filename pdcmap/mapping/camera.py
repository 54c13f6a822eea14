"""The camera of one frame as the map's kernels take it: intrinsics, image size, pose.

Pinhole model with OpenCV axes (x right, y down, z forward) and pixel centres at
integer coordinates: a camera-frame point p projects to u = fx x / z + cx,
v = fy y / z + cy. Poses come in as camera-to-world matrices T_WC; the integrator
works in the camera frame (p_C = R_CW p_W + t_CW), the ray marcher in the world frame
(p_W = c_W + R_WC p_C).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Camera(NamedTuple):
    """A posed pinhole camera (the compiled kernels unpack the fields they use).

    Attributes
    ----------
    fx, fy, cx, cy : float
        Focal lengths and principal point (pixels).
    width, height : int
        Image size (pixels).
    R_CW : (3, 3) float64
        World-to-camera rotation.
    t_CW : (3,) float64
        World-to-camera translation (m).
    R_WC : (3, 3) float64
        Camera-to-world rotation (R_CW transposed).
    c_W : (3,) float64
        Camera centre in the world (m).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    R_CW: np.ndarray
    t_CW: np.ndarray
    R_WC: np.ndarray
    c_W: np.ndarray

    @classmethod
    def from_pose(cls, R_CW: np.ndarray, t_CW: np.ndarray, intrinsics: tuple[float, float, float, float],
                  width: int, height: int) -> "Camera":
        """The camera from a validated world-to-camera pose and (fx, fy, cx, cy).

        See :func:`pose_world_to_camera` and :func:`intrinsics_tuple` for validation.
        """
        fx, fy, cx, cy = intrinsics
        R_WC = np.ascontiguousarray(R_CW.T)
        c_W = np.ascontiguousarray(-R_WC @ t_CW)
        return cls(fx, fy, cx, cy, int(width), int(height), R_CW, t_CW, R_WC, c_W)


def pose_world_to_camera(T_WC: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_CW, t_CW) of a camera-to-world pose, validated."""
    T_WC = np.asarray(T_WC, dtype=np.float64)
    if T_WC.shape != (4, 4) or not np.isfinite(T_WC).all():
        raise ValueError(f"T_WC must be a finite 4x4 matrix, got shape {T_WC.shape}")
    if not np.allclose(T_WC[3], [0, 0, 0, 1], atol=1e-9):
        raise ValueError(f"T_WC's last row must be [0, 0, 0, 1], got {T_WC[3]}")
    R = T_WC[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise ValueError("T_WC's rotation is not orthonormal with determinant +1")
    R_CW = np.ascontiguousarray(R.T)
    return R_CW, np.ascontiguousarray(-R_CW @ T_WC[:3, 3])


def intrinsics_tuple(intrinsics) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) from a tuple or an object with those attributes."""
    if all(hasattr(intrinsics, a) for a in ("fx", "fy", "cx", "cy")):
        vals = (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)
    else:
        vals = tuple(intrinsics)[:4]
        if len(vals) != 4:
            raise ValueError("intrinsics must be (fx, fy, cx, cy) or have those attributes")
    fx, fy, cx, cy = (float(v) for v in vals)
    if not all(np.isfinite(v) for v in (fx, fy, cx, cy)) or fx <= 0 or fy <= 0:
        raise ValueError(f"invalid intrinsics fx={fx}, fy={fy}, cx={cx}, cy={cy}")
    return fx, fy, cx, cy
