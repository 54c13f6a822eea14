"""Hand-made box rooms with exact depth by ray casting, for the geometry and hybrid tests."""

from __future__ import annotations

import numpy as np

from pdcmap.completion.geometry import pixel_rays
from pdcmap.data.frame import Intrinsics

INTR = Intrinsics(fx=131.25, fy=131.25, cx=79.5, cy=59.5, width=160, height=120)
#: Colour of each face of the room (x-, x+, y-, y+, floor, ceiling) and of boxes.
COLOURS = np.array([[90, 90, 160], [200, 190, 120], [150, 60, 60], [60, 150, 60], [110, 110, 110],
                    [230, 230, 230], [40, 40, 40]], np.uint8)


def camera_pose(position, yaw_deg: float, pitch_deg: float = 0.0) -> np.ndarray:
    """Camera looking along world +x rotated by yaw about z, pitched down by pitch (z up)."""
    yaw, pitch = np.deg2rad(yaw_deg), np.deg2rad(pitch_deg)
    forward = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    T = np.eye(4)
    T[:3, :3] = np.stack([right, np.cross(forward, right), forward], axis=1)
    T[:3, 3] = position
    return T


def render_room(T_WC, lo=(-2.0, -1.5, 0.0), hi=(9.0, 1.5, 2.6), boxes=()):
    """Depth, face id and colour image of an axis-aligned room with solid boxes inside."""
    shape = (INTR.height, INTR.width)
    d = pixel_rays(INTR, shape) @ T_WC[:3, :3].T
    c = T_WC[:3, 3]
    depth = np.full(shape, np.inf)
    face = np.full(shape, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, (a, b) in enumerate(zip(lo, hi)):
            for side, bound in enumerate((a, b)):
                t = (bound - c[axis]) / d[..., axis]
                hit = (t > 0) & (t < depth)
                depth, face = np.where(hit, t, depth), np.where(hit, [1, 3, 4][axis] - 1 + side if axis < 2
                                                                else 4 + side, face)
        for blo, bhi in boxes:
            t0, t1 = (np.asarray(blo) - c) / d, (np.asarray(bhi) - c) / d
            near, far = np.minimum(t0, t1).max(axis=-1), np.maximum(t0, t1).min(axis=-1)
            hit = (near < far) & (near > 0) & (near < depth)
            depth, face = np.where(hit, near, depth), np.where(hit, 6, face)
    face = np.where(face >= 0, face, 6)
    return depth, face, COLOURS[face]


def corridor_frame(cut_m: float = 5.0):
    """A long room seen along its length, depth beyond ``cut_m`` hidden (a range hole)."""
    T = camera_pose([0.0, 0.2, 1.3], 0.0, 5.0)
    truth, face, rgb = render_room(T)
    raw = np.where(truth < cut_m, truth, 0.0)
    return T, truth, face, rgb, raw
