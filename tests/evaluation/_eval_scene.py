"""A tiny analytic scene for evaluation tests: a camera turning inside a box room.

Ground-truth depth is the exact distance to the room's walls; the "raw" depth drops
everything beyond ``max_range`` (like a real sensor's 6 m limit, scaled down) and a
few patches, so completion has something to add.
"""

from __future__ import annotations

import numpy as np

from pdcmap.data.frame import Frame, InMemorySequence, Intrinsics

ROOM_LO = np.array([-2.5, -1.5, 0.0])
ROOM_HI = np.array([2.5, 1.5, 2.4])
INTRINSICS = Intrinsics(fx=24.0, fy=24.0, cx=19.5, cy=14.5, width=40, height=30)
# Camera axes in the world when looking along +x, z up: x_cam = -y, y_cam = -z, z_cam = +x.
_LOOK_X = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def pose(yaw: float, position=(0.0, 0.0, 1.2)) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = Rz @ _LOOK_X
    T[:3, 3] = position
    return T


def render_room(T: np.ndarray, intr: Intrinsics = INTRINSICS) -> np.ndarray:
    """Exact z-depth (m) of the box room's inside from pose ``T``."""
    v, u = np.mgrid[0:intr.height, 0:intr.width].astype(np.float64)
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1)
    d = rays @ T[:3, :3].T
    c = T[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (ROOM_HI - c) / d, np.where(d < 0, (ROOM_LO - c) / d, np.inf))
    return t.min(axis=-1).astype(np.float32)  # z-depth: rays have z_cam = 1


def room_sequence(n_frames: int = 8, max_range: float = 2.2, seed: int = 0, holes: bool = True) -> InMemorySequence:
    rng = np.random.default_rng(seed)
    frames = []
    for k in range(n_frames):
        T = pose(2 * np.pi * k / n_frames, position=(0.3 * np.sin(k), 0.2 * np.cos(k), 1.2))
        gt = render_room(T)
        raw = gt + rng.normal(0, 0.003, gt.shape).astype(np.float32)
        raw[gt > max_range] = 0.0
        if holes:
            r0, c0 = rng.integers(0, 24), rng.integers(0, 34)
            raw[r0:r0 + 6, c0:c0 + 6] = 0.0
        rgb = np.clip(np.stack([gt * 40, gt * 30, 255 - gt * 40], -1), 0, 255).astype(np.uint8)
        frames.append(Frame(rgb=rgb, depth=raw, T_WC=T, timestamp=100.0 + 0.1 * k, intrinsics=INTRINSICS,
                            depth_gt=gt, index=k))
    return InMemorySequence(frames, name="room")


def room_mesh():
    """The room's walls as a triangle mesh (vertices, faces)."""
    import trimesh

    box = trimesh.creation.box(extents=ROOM_HI - ROOM_LO)
    box.apply_translation((ROOM_HI + ROOM_LO) / 2)
    return np.asarray(box.vertices), np.asarray(box.faces)


class OracleCompletion:
    """A CompletionSource returning ground truth plus noise, with a chosen sigma."""

    description = "oracle"

    def __init__(self, sigma: float = 0.01, noise: float = 0.0, seed: int = 0):
        self.sigma, self.noise, self.seed = sigma, noise, seed
        self.calls = 0

    def check(self, sequence):
        pass

    def complete(self, index, frame):
        self.calls += 1
        rng = np.random.default_rng(self.seed + index)
        depth = frame.depth_gt + rng.normal(0, self.noise, frame.depth_gt.shape).astype(np.float32)
        return depth.astype(np.float32), np.full(depth.shape, self.sigma, np.float32)


def map_config(voxel_size: float = 0.1, sensor=None):
    from pdcmap.mapping.config import MapConfig, interiornet

    return MapConfig(voxel_size=voxel_size, map_size=6.4, origin=(-3.2, -3.2, -2.0),
                     sensor=sensor or interiornet())
