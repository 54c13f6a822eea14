"""Analytic test scenes for the mapping tests: a box room with a few boxes, ray cast.

Independent of pdcmap.data (the map takes plain arrays): depth images come from exact
ray / axis-aligned-box intersections, so the tests know the true geometry.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class BoxRoom:
    """The inside of ``room`` (an axis-aligned box, m) holding solid ``boxes``."""

    room_lo: tuple = (-2.0, -1.5, 0.0)
    room_hi: tuple = (2.0, 1.5, 2.5)
    boxes: tuple = field(default_factory=lambda: (
        ((0.5, -1.0, 0.0), (1.2, -0.3, 0.75)),   # table
        ((-1.8, 0.8, 0.0), (-1.3, 1.4, 1.8)),    # cabinet
        ((-0.4, 0.2, 1.0), (0.0, 0.6, 1.4)),     # a hanging box
    ))

    def inside(self, p: np.ndarray) -> np.ndarray:
        """Whether points (N, 3) are in the room's free space (not inside a box)."""
        p = np.asarray(p, np.float64)
        ok = np.all((p > self.room_lo) & (p < self.room_hi), axis=-1)
        for lo, hi in self.boxes:
            ok &= ~np.all((p > lo) & (p < hi), axis=-1)
        return ok


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world pose (OpenCV axes: x right, y down, z forward) at ``eye``."""
    eye = np.asarray(eye, np.float64)
    z = np.asarray(target, np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def render_depth(scene: BoxRoom, T_WC: np.ndarray, intrinsics, width: int, height: int) -> np.ndarray:
    """Exact depth (camera z, m) of the scene seen from ``T_WC``; float32 (H, W)."""
    fx, fy, cx, cy = intrinsics
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    d_cam = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    d = d_cam @ np.asarray(T_WC)[:3, :3].T  # world directions with camera-z component 1
    o = np.asarray(T_WC)[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t_hi = (np.asarray(scene.room_hi) - o) * inv
        t_lo = (np.asarray(scene.room_lo) - o) * inv
        t = np.min(np.maximum(t_hi, t_lo), axis=-1)  # exit from the room
        for lo, hi in scene.boxes:
            t1 = (np.asarray(lo) - o) * inv
            t2 = (np.asarray(hi) - o) * inv
            t_near = np.max(np.minimum(t1, t2), axis=-1)
            t_far = np.min(np.maximum(t1, t2), axis=-1)
            hit = (t_far >= t_near) & (t_near > 0)
            t = np.where(hit & (t_near < t), t_near, t)
    return t.astype(np.float32)


def orbit_poses(n: int, radius: float = 1.0, height: float = 1.3, centre=(0.0, 0.0)) -> list[np.ndarray]:
    """``n`` poses on a circle, each looking across the room and slightly down."""
    poses = []
    for i in range(n):
        a = 2 * np.pi * i / n
        eye = np.array([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), height])
        look = a + np.pi + 0.5  # across the room, past the centre
        target = eye + np.array([np.cos(look), np.sin(look), -0.35])
        poses.append(look_at(eye, target))
    return poses


def dropout_mask(height: int, width: int, frame: int) -> np.ndarray:
    """Deterministic discs of missing depth (True = invalid) that move with the frame."""
    v, u = np.mgrid[0:height, 0:width]
    rng = np.random.default_rng(frame)
    mask = np.zeros((height, width), bool)
    for _ in range(4):
        cu, cv = rng.uniform(0, width), rng.uniform(0, height)
        r = rng.uniform(0.03, 0.08) * width
        mask |= (u - cu) ** 2 + (v - cv) ** 2 < r * r
    return mask


def sequence(n_frames: int = 30, width: int = 320, height: int = 240, holes: bool = True,
             scene: BoxRoom | None = None):
    """(scene, intrinsics, [(depth, T_WC)]) of an orbit through a box room."""
    scene = scene or BoxRoom()
    f = 262.5 * width / 320
    intr = (f, f, (width - 1) / 2, (height - 1) / 2)
    frames = []
    for i, T in enumerate(orbit_poses(n_frames)):
        depth = render_depth(scene, T, intr, width, height)
        if holes:
            depth[dropout_mask(height, width, i)] = 0.0
        frames.append((depth, T))
    return scene, intr, frames
