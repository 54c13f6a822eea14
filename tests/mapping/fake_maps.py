"""A small stand-in for OccupancyMap backed by a dense grid (tests of the map outputs).

It implements the part of the OccupancyMap contract (.team/INTERFACES.md) that meshing,
cross-sections, save/load and OctoMap export use, so those can be tested on analytic
fields independently of the real integrator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class FakeConfig:
    voxel_size: float
    map_size: float
    origin: tuple[float, float, float]
    note: str = "fake"
    sensor: dict = field(default_factory=lambda: {"k_sigma": 0.0016, "preset": "interiornet"})


@dataclass
class FakeLeaves:
    coords: np.ndarray
    size: np.ndarray
    log_odds: np.ndarray
    observed: np.ndarray
    centres_m: np.ndarray
    size_m: np.ndarray


class DenseFakeMap:
    """A cube of n^3 voxels (n a power of two) holding o and an observed flag.

    ``leaves()`` merges uniform aligned 2^s blocks (equal o, all observed) into coarse
    leaves, as the real map's coarse free space is, so exporters meet leaves of many
    sizes.
    """

    def __init__(self, o: np.ndarray, observed: np.ndarray, voxel_size: float, origin, merge: bool = True):
        n = o.shape[0]
        assert o.shape == (n, n, n) and observed.shape == o.shape and n & (n - 1) == 0
        self.o = np.where(observed, o, 0).astype(np.float32)
        self.observed_grid = observed.astype(bool)
        self.voxel_size = float(voxel_size)
        self.origin = np.asarray(origin, dtype=np.float64)
        self.size_voxels = n
        self.merge = merge
        self.config = FakeConfig(voxel_size, n * voxel_size, tuple(float(v) for v in self.origin))

    # ------------------------------------------------------------------ queries
    def _index(self, points):
        idx = np.floor((np.asarray(points, np.float64).reshape(-1, 3) - self.origin) / self.voxel_size)
        inside = np.all((idx >= 0) & (idx < self.size_voxels), axis=1)
        return np.clip(idx, 0, self.size_voxels - 1).astype(np.int64), inside

    def log_odds(self, points):
        idx, inside = self._index(points)
        values = self.o[idx[:, 0], idx[:, 1], idx[:, 2]]
        return np.where(inside, values, 0).astype(np.float32)

    def observed(self, points):
        idx, inside = self._index(points)
        return inside & self.observed_grid[idx[:, 0], idx[:, 1], idx[:, 2]]

    def leaves(self) -> FakeLeaves:
        # levels[s] = (value of each 2^s cell, whether the cell is uniform and observed)
        levels = [(self.o.astype(np.float64), self.observed_grid.copy())]
        while self.merge and levels[-1][0].shape[0] > 1:
            v, u = levels[-1]
            m = v.shape[0] // 2
            blocks_v, blocks_u = v.reshape(m, 2, m, 2, m, 2), u.reshape(m, 2, m, 2, m, 2)
            same = (blocks_v.max(axis=(1, 3, 5)) == blocks_v.min(axis=(1, 3, 5))) & blocks_u.all(axis=(1, 3, 5))
            levels.append((blocks_v[:, 0, :, 0, :, 0], same))
        coords, sizes, values = [], [], []
        covered = np.zeros_like(levels[-1][1])
        for level in range(len(levels) - 1, -1, -1):
            v, u = levels[level]
            if covered.shape != u.shape:
                covered = covered.repeat(2, 0).repeat(2, 1).repeat(2, 2)
            emit = u & ~covered  # uniform, and not inside a coarser leaf
            idx = np.argwhere(emit)
            coords.append(idx << level)
            sizes.append(np.full(len(idx), 1 << level, np.int64))
            values.append(v[emit].astype(np.float32))
            covered |= emit
        coords, sizes, log_odds = np.concatenate(coords).astype(np.int64), np.concatenate(sizes), np.concatenate(values)
        assert (sizes ** 3).sum() == self.observed_grid.sum()
        return FakeLeaves(
            coords=coords,
            size=sizes,
            log_odds=log_odds,
            observed=np.ones(len(sizes), bool),
            centres_m=self.origin + (coords + sizes[:, None] / 2) * self.voxel_size,
            size_m=sizes * self.voxel_size,
        )

    def dense_grid(self, lo=None, hi=None):
        """Voxels whose centres lie in [lo, hi] (default: the observed bounding box)."""
        if lo is None or hi is None:
            idx = np.argwhere(self.observed_grid)
            a, b = idx.min(axis=0), idx.max(axis=0) + 1
        else:
            a = np.ceil((np.asarray(lo) - self.origin) / self.voxel_size - 0.5).astype(np.int64)
            b = np.floor((np.asarray(hi) - self.origin) / self.voxel_size - 0.5).astype(np.int64) + 1
        a = np.clip(a, 0, self.size_voxels)
        b = np.clip(b, 0, self.size_voxels)
        box = tuple(slice(i, j) for i, j in zip(a, b))
        return self.o[box].copy(), self.observed_grid[box].copy(), self.origin + a * self.voxel_size

    # ------------------------------------------------------------------ state
    def state_dict(self):
        return {
            "o": self.o,
            "observed": self.observed_grid,
            "voxel_size": self.voxel_size,
            "origin": self.origin,
            "merge": self.merge,
            "frames": np.int64(3),
            "config": {"note": self.config.note, "origin": tuple(self.config.origin)},
        }

    @classmethod
    def from_state_dict(cls, state):
        return cls(state["o"], state["observed"], state["voxel_size"], state["origin"], merge=state["merge"])


def grid_centres(n: int, voxel_size: float, origin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World coordinates (X, Y, Z) of the voxel centres of an n^3 grid."""
    origin = np.asarray(origin, np.float64)
    axes = [origin[a] + (np.arange(n) + 0.5) * voxel_size for a in range(3)]
    return np.meshgrid(*axes, indexing="ij")


def sphere_map(n=32, voxel_size=0.05, radius=0.5, centre=(0.0, 0.0, 0.0), observed_margin=None,
               gain=4.0, merge=True) -> DenseFakeMap:
    """A solid sphere: o = gain * (radius - r) / voxel_size clipped to +-100 (occupied inside).

    ``observed_margin`` (m): observe only r < radius + margin (default: everything).
    """
    origin = np.full(3, -n / 2 * voxel_size)
    x, y, z = grid_centres(n, voxel_size, origin)
    r = np.sqrt((x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2)
    o = np.clip(gain * (radius - r) / voxel_size, -100, 100).astype(np.float32)
    observed = np.ones_like(o, bool) if observed_margin is None else r < radius + observed_margin
    return DenseFakeMap(o, observed, voxel_size, origin, merge=merge)
