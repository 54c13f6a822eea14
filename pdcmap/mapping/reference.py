"""A small dense reference integrator in plain NumPy (tests only).

Every finest voxel of a box of the map grid is updated on its own, at scale 0, with the
same measurement and inverse sensor model as :class:`~pdcmap.mapping.OccupancyMap`
(DESIGN.md §3.1-3.3) and the fusion rule written with the mean L as in the design:
w <- min(w + 1, w_max), L <- (L (w - 1) + l) / w. Nothing is pruned, pooled or
coarsened, so the multi-resolution map can be checked against it. Memory and time are
linear in the box volume: keep boxes to a few million voxels.
"""

from __future__ import annotations

import numpy as np

from pdcmap.mapping.config import MapConfig
from pdcmap.mapping.sensor_model import (fuse, inverse_sensor_model, probability_to_log_odds, sigma_from_depth,
                                         tau)


class DenseReferenceMap:
    """Dense L / w grid over voxels [lo, hi) of a map configuration's grid.

    Parameters
    ----------
    config : MapConfig
        Voxel size, origin, sensor model and near/far planes (the multi-resolution
        settings are ignored).
    lo, hi : (3,) int
        Voxel index box (map frame, finest voxels); default the whole cube.
    """

    def __init__(self, config: MapConfig, lo=None, hi=None):
        self.config = config
        n = config.size_voxels
        self.lo = np.zeros(3, np.int64) if lo is None else np.clip(np.asarray(lo, np.int64), 0, n)
        self.hi = np.full(3, n, np.int64) if hi is None else np.clip(np.asarray(hi, np.int64), 0, n)
        shape = tuple(int(v) for v in self.hi - self.lo)
        self.L = np.zeros(shape, np.float64)
        self.w = np.zeros(shape, np.int32)
        vs = config.voxel_size
        org = config.origin_m
        # World coordinates of the voxel centres along each axis.
        self._axes = [org[a] + (np.arange(self.lo[a], self.hi[a]) + 0.5) * vs for a in range(3)]

    @property
    def origin_m(self) -> np.ndarray:
        """World coordinates (m) of the box's minimum corner."""
        return self.config.origin_m + self.lo * self.config.voxel_size

    @property
    def o(self) -> np.ndarray:
        """o = L w per voxel, float64 (0 where unobserved)."""
        return self.L * self.w

    @property
    def observed(self) -> np.ndarray:
        return self.w > 0

    def integrate(self, depth, T_WC, intrinsics, sigma=None, free_only=None) -> None:
        """Integrate one frame (same arguments as :meth:`OccupancyMap.integrate`)."""
        cfg = self.config
        sensor = cfg.sensor
        depth = np.asarray(depth, np.float64)
        h, w = depth.shape
        valid = np.isfinite(depth) & (depth >= cfg.near_plane) & (depth <= cfg.far_plane)
        if sigma is None:
            sig = np.where(valid, sigma_from_depth(np.where(valid, depth, 1.0), sensor), 0.0)
        else:
            sig = np.asarray(sigma, np.float64)
            valid &= np.isfinite(sig) & (sig > 0)
        free = np.zeros((h, w), bool) if free_only is None else np.asarray(free_only, bool)
        if hasattr(intrinsics, "fx"):
            fx, fy, cx, cy = intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy
        else:
            fx, fy, cx, cy = intrinsics[:4]
        T_WC = np.asarray(T_WC, np.float64)
        R = T_WC[:3, :3].T
        t = -R @ T_WC[:3, 3]
        X, Y, Z = self._axes
        # Camera coordinates of every voxel centre: R p + t, as separable sums.
        pc = [R[i, 0] * X[:, None, None] + R[i, 1] * Y[None, :, None] + R[i, 2] * Z[None, None, :] + t[i]
              for i in range(3)]
        idx = np.flatnonzero(pc[2] > cfg.near_plane)
        x, y, z = (c.reshape(-1)[idx] for c in pc)
        u = np.floor(fx * x / z + cx + 0.5)
        v = np.floor(fy * y / z + cy + 0.5)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        idx, x, y, z = idx[inside], x[inside], y[inside], z[inside]
        ui, vi = u[inside].astype(np.int64), v[inside].astype(np.int64)
        ok = valid[vi, ui]
        idx, x, y, z, ui, vi = idx[ok], x[ok], y[ok], z[ok], ui[ok], vi[ok]
        zr = depth[vi, ui]
        d = (z - zr) * np.sqrt(x * x + y * y + z * z) / z
        l = inverse_sensor_model(d, sig[vi, ui], tau(zr, sensor), sensor.log_odds_min, sensor.log_odds_max)
        upd = np.isfinite(l) & ~(free[vi, ui] & (l >= 0))
        idx, l = idx[upd], l[upd]
        L = self.L.reshape(-1)
        W = self.w.reshape(-1)
        L_new, w_new = fuse(L[idx], W[idx], l, sensor.weight_max)
        L[idx] = L_new
        W[idx] = w_new

    def free_volume(self, prob_threshold: float) -> float:
        """Observed volume (m^3) with p < prob_threshold."""
        thr = probability_to_log_odds(prob_threshold)
        return float(((self.w > 0) & (self.o < thr)).sum()) * self.config.voxel_size ** 3

    def occupied_volume(self) -> float:
        """Observed volume (m^3) with o > 0."""
        return float(((self.w > 0) & (self.o > 0)).sum()) * self.config.voxel_size ** 3
