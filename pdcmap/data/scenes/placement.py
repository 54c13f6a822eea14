"""Placement of furniture inside a room: footprints, overlap tests, rejection sampling."""

from __future__ import annotations

import math

import numpy as np

from pdcmap.data.scenes.types import SIDES

def _footprint_aabb(x: float, y: float, w: float, d: float, yaw: float) -> tuple[float, float, float, float]:
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    hx = 0.5 * (w * c + d * s)
    hy = 0.5 * (w * s + d * c)
    return (x - hx, y - hy, x + hx, y + hy)


def _overlap(a, b, margin: float = 0.0) -> bool:
    return not (a[2] + margin <= b[0] or b[2] + margin <= a[0] or a[3] + margin <= b[1] or b[3] + margin <= a[1])


# Yaw that turns a piece's front (+y local) away from each wall, into the room.
_SIDE_YAW = {"S": 0.0, "N": math.pi, "W": -math.pi / 2, "E": math.pi / 2}


class _Placer:
    """Rejection-samples non-overlapping furniture footprints inside a room interior."""

    def __init__(self, inner: tuple[float, float, float, float], rng: np.random.Generator,
                 keepout: list[tuple[float, float, float, float]], windows: dict[str, list[tuple[float, float]]]):
        self.inner = inner
        self.rng = rng
        self.taken: list[tuple[float, float, float, float]] = list(keepout)
        self.windows = windows

    def fits(self, box, margin: float) -> bool:
        x0, y0, x1, y1 = self.inner
        if box[0] < x0 - 1e-9 or box[1] < y0 - 1e-9 or box[2] > x1 + 1e-9 or box[3] > y1 + 1e-9:
            return False
        return not any(_overlap(box, t, margin) for t in self.taken)

    def reserve(self, box) -> None:
        self.taken.append(box)

    def against_wall(self, w: float, d: float, sides=SIDES, tall: bool = False, gap: float = 0.02,
                     margin: float = 0.1, tries: int = 40, center: bool = False):
        """Place a ``w`` x ``d`` piece with its back to a wall; returns ``(x, y, yaw, side)`` or None."""
        x0, y0, x1, y1 = self.inner
        sides = list(sides)
        for _ in range(tries):
            side = sides[int(self.rng.integers(len(sides)))]
            along_lo, along_hi = (x0, x1) if side in "SN" else (y0, y1)
            if along_hi - along_lo < w:
                continue
            a = 0.5 * (along_lo + along_hi) if center else self.rng.uniform(along_lo + w / 2, along_hi - w / 2)
            if side == "S":
                x, y = a, y0 + gap + d / 2
            elif side == "N":
                x, y = a, y1 - gap - d / 2
            elif side == "W":
                x, y = x0 + gap + d / 2, a
            else:
                x, y = x1 - gap - d / 2, a
            yaw = _SIDE_YAW[side]
            box = _footprint_aabb(x, y, w, d, yaw)
            if tall and any(min(a + w / 2, s1) > max(a - w / 2, s0) for s0, s1 in self.windows.get(side, [])):
                continue
            if self.fits(box, margin):
                self.reserve(box)
                return x, y, yaw, side
        return None

    def anywhere(self, w: float, d: float, wall_margin: float = 0.5, margin: float = 0.4, yaw=None,
                 tries: int = 40):
        """Place a ``w`` x ``d`` piece away from the walls; returns ``(x, y, yaw)`` or None."""
        x0, y0, x1, y1 = self.inner
        for _ in range(tries):
            th = float(self.rng.uniform(-math.pi, math.pi)) if yaw is None else float(yaw)
            hx, hy = (np.array(_footprint_aabb(0, 0, w, d, th))[2:])
            lo_x, hi_x = x0 + wall_margin + hx, x1 - wall_margin - hx
            lo_y, hi_y = y0 + wall_margin + hy, y1 - wall_margin - hy
            if lo_x > hi_x or lo_y > hi_y:
                continue
            x, y = self.rng.uniform(lo_x, hi_x), self.rng.uniform(lo_y, hi_y)
            box = _footprint_aabb(x, y, w, d, th)
            if self.fits(box, margin):
                self.reserve(box)
                return x, y, th
        return None
