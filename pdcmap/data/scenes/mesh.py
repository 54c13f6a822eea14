"""Mesh building: boxes, cylinders and quads accumulated into one triangle mesh.

:class:`MeshBuilder` collects the primitives of a scene (and the floor footprint of each
as an :class:`~pdcmap.data.scenes.types.Obstacle`); :class:`_Piece` places primitives
in the local frame of one furniture piece.
"""

from __future__ import annotations

import math

import numpy as np

from pdcmap.data.scenes.types import Material, Obstacle

# Unit cube corners (index = x + 2y + 4z) and outward-wound triangles.
_CUBE_CORNERS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=np.float64) - 0.5
_CUBE_FACES = np.array(
    [[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
     [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]],
    dtype=np.int64,
)


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class MeshBuilder:
    """Accumulates primitives (boxes, cylinders, quads) into one triangle mesh.

    Every primitive also records its floor footprint as an :class:`Obstacle` unless
    ``obstacle=False``.
    """

    def __init__(self, cylinder_segments: int = 24):
        self._verts: list[np.ndarray] = []
        self._faces: list[np.ndarray] = []
        self._mats: list[np.ndarray] = []
        self._nv = 0
        self.materials: list[Material] = []
        self._mat_ids: dict[str, int] = {}
        self.obstacles: list[Obstacle] = []
        self.segments = int(cylinder_segments)

    def material(self, mat: Material) -> int:
        """Register ``mat`` (by name) and return its index."""
        if mat.name not in self._mat_ids:
            self._mat_ids[mat.name] = len(self.materials)
            self.materials.append(mat)
        return self._mat_ids[mat.name]

    def add(self, vertices: np.ndarray, faces: np.ndarray, mat: Material) -> None:
        """Append a raw triangle mesh with one material."""
        mid = self.material(mat)
        self._verts.append(np.asarray(vertices, dtype=np.float64))
        self._faces.append(np.asarray(faces, dtype=np.int64) + self._nv)
        self._mats.append(np.full(len(faces), mid, dtype=np.int32))
        self._nv += len(vertices)

    def box(self, center, size, mat: Material, yaw: float = 0.0, obstacle: bool = True) -> None:
        """An oriented box: ``center`` (3,), ``size`` (sx, sy, sz), rotated by ``yaw`` about z."""
        size = np.asarray(size, dtype=np.float64)
        if np.any(size <= 0):
            return
        R = _rot_z(yaw)
        v = (_CUBE_CORNERS * size) @ R.T + np.asarray(center, dtype=np.float64)
        self.add(v, _CUBE_FACES, mat)
        if obstacle:
            corners = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]) * size[:2]
            poly = corners @ R[:2, :2].T + np.asarray(center[:2], dtype=np.float64)
            self.obstacles.append(Obstacle(poly, center[2] - size[2] / 2, center[2] + size[2] / 2))

    def cylinder(self, base, radius: float, height: float, mat: Material, obstacle: bool = True,
                 segments: int | None = None) -> None:
        """A closed vertical cylinder standing on ``base`` (3,)."""
        n = int(segments or self.segments)
        a = np.arange(n) * (2 * math.pi / n)
        ring = np.stack([np.cos(a) * radius, np.sin(a) * radius], axis=1) + np.asarray(base[:2])
        z0, z1 = float(base[2]), float(base[2]) + height
        v = np.concatenate([
            np.column_stack([ring, np.full(n, z0)]),
            np.column_stack([ring, np.full(n, z1)]),
            [[base[0], base[1], z0], [base[0], base[1], z1]],
        ])
        i = np.arange(n)
        j = (i + 1) % n
        side = np.concatenate([np.stack([i, j, j + n], 1), np.stack([i, j + n, i + n], 1)])
        bottom = np.stack([np.full(n, 2 * n), j, i], 1)
        top = np.stack([np.full(n, 2 * n + 1), i + n, j + n], 1)
        self.add(v, np.concatenate([side, bottom, top]), mat)
        if obstacle:
            self.obstacles.append(Obstacle(ring.copy(), z0, z1))

    def quad(self, corners, mat: Material) -> None:
        """A planar quad from four corners (3,) in order; not an obstacle."""
        self.add(np.asarray(corners, dtype=np.float64), np.array([[0, 1, 2], [0, 2, 3]]), mat)

    def build(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(vertices (V,3) float64, faces (F,3) int32, face_material (F,) int32)``."""
        if not self._verts:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros(0, np.int32)
        return (
            np.concatenate(self._verts),
            np.concatenate(self._faces).astype(np.int32),
            np.concatenate(self._mats),
        )


class _Piece:
    """Places primitives in a furniture piece's local frame.

    Local frame: x along the width, y along the depth with the front facing +y, z up
    from the floor; the piece stands at world ``(x, y)`` rotated by ``yaw``.
    """

    def __init__(self, b: MeshBuilder, x: float, y: float, yaw: float, z0: float = 0.0):
        self.b = b
        self.origin = np.array([x, y])
        self.yaw = yaw
        self.R = _rot_z(yaw)[:2, :2]
        self.z0 = z0

    def _world(self, lx: float, ly: float) -> np.ndarray:
        return self.origin + self.R @ np.array([lx, ly])

    def box(self, lx, ly, z_bottom, sx, sy, sz, mat, obstacle=True) -> None:
        p = self._world(lx, ly)
        self.b.box((p[0], p[1], self.z0 + z_bottom + sz / 2), (sx, sy, sz), mat, yaw=self.yaw, obstacle=obstacle)

    def cyl(self, lx, ly, z_bottom, r, h, mat, obstacle=True, segments=None) -> None:
        p = self._world(lx, ly)
        self.b.cylinder((p[0], p[1], self.z0 + z_bottom), r, h, mat, obstacle=obstacle, segments=segments)
