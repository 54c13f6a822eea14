"""Ray casting against a triangle mesh: Embree (Open3D) or a numba BVH.

The synthetic renderer and the camera planner need two queries of a static triangle
mesh: the first hit of each ray, and whether a segment hits anything. Open3D's Embree
scene answers both fast; where Open3D cannot be installed (a GPU machine without
package registries, say, where only the numba stack exists) :class:`BVHCaster` answers
them with a bounding-volume hierarchy traversed in numba, on every core. The scenes here
hold a few thousand triangles, so a simple median-split tree is enough.

Both take rays as ``(N, 6)`` arrays ``[origin, direction]`` and measure ``t`` in units of
the direction's length, as Open3D does. They agree to float32 rounding in ``t``; where a
ray meets an edge shared by two triangles exactly, they may name different triangles.

:func:`make_caster` picks the backend: ``"embree"``, ``"numba"``, or ``"auto"`` (Embree
when Open3D imports, else numba).
"""

from __future__ import annotations

import numpy as np

from pdcmap._numba import njit, prange

#: Backend names accepted by :func:`make_caster`.
BACKENDS = ("auto", "embree", "numba")

_LEAF_SIZE = 4
_STACK = 64


class EmbreeCaster:
    """Open3D's ``RaycastingScene`` over ``vertices`` (n, 3) and ``faces`` (m, 3)."""

    name = "embree"

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, nthreads: int = 0):
        from pdcmap._open3d import open3d

        self._o3d = open3d()
        self.nthreads = nthreads
        self.n_faces = len(faces)
        self._scene = self._o3d.t.geometry.RaycastingScene()
        if len(faces):
            self._scene.add_triangles(self._o3d.core.Tensor(np.ascontiguousarray(vertices, np.float32)),
                                      self._o3d.core.Tensor(np.ascontiguousarray(faces, np.uint32)))

    def cast(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hits: ``t`` (N,) float64 (inf for none), triangle (N,) int64 (-1 for none)."""
        if self.n_faces == 0 or len(rays) == 0:
            return np.full(len(rays), np.inf), np.full(len(rays), -1, np.int64)
        hit = self._scene.cast_rays(self._o3d.core.Tensor(np.ascontiguousarray(rays, np.float32)),
                                    nthreads=self.nthreads)
        t = hit["t_hit"].numpy().astype(np.float64)
        prim = hit["primitive_ids"].numpy()
        tri = np.where(prim == np.uint32(0xFFFFFFFF), -1, prim.astype(np.int64))
        return t, tri

    def occluded(self, rays: np.ndarray, tnear: float = 0.0, tfar: float = 1.0) -> np.ndarray:
        """Whether each ray hits a triangle at ``tnear < t < tfar``."""
        if self.n_faces == 0 or len(rays) == 0:
            return np.zeros(len(rays), dtype=bool)
        return self._scene.test_occlusions(self._o3d.core.Tensor(np.ascontiguousarray(rays, np.float32)),
                                           tnear=tnear, tfar=tfar, nthreads=self.nthreads).numpy().astype(bool)


def build_bvh(vertices: np.ndarray, faces: np.ndarray, leaf_size: int = _LEAF_SIZE):
    """Median-split bounding-volume hierarchy of a triangle mesh.

    Returns
    -------
    lo, hi : ndarray, (k, 3) float64
        Node bounding boxes (m).
    child : ndarray, (k,) int64
        Index of a node's first child (the second is ``child + 1``), or -1 for a leaf.
    start, count : ndarray, (k,) int64
        A leaf's triangles: ``order[start:start + count]``.
    order : ndarray, (m,) int64
        Triangle ids in leaf order.
    """
    tri = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]  # (m, 3, 3)
    t_lo, t_hi = tri.min(axis=1), tri.max(axis=1)
    centre = 0.5 * (t_lo + t_hi)
    m = len(faces)
    order = np.arange(m, dtype=np.int64)
    lo, hi, child, start, count = [], [], [], [], []
    # Breadth-first, so that the two children of a node are adjacent.
    queue = [(0, m)]
    head = 0
    while head < len(queue):
        s, n = queue[head]
        head += 1
        idx = order[s:s + n]
        lo.append(t_lo[idx].min(axis=0) if n else np.zeros(3))
        hi.append(t_hi[idx].max(axis=0) if n else np.zeros(3))
        if n <= leaf_size:
            child.append(-1)
            start.append(s)
            count.append(n)
            continue
        c = centre[idx]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        half = n // 2
        part = np.argpartition(c[:, axis], half, kind="introselect")
        order[s:s + n] = idx[part]
        child.append(len(queue))
        start.append(0)
        count.append(0)
        queue.append((s, half))
        queue.append((s + half, n - half))
    # Child indices above point into the queue, which is the node order itself.
    return (np.array(lo, np.float64).reshape(-1, 3), np.array(hi, np.float64).reshape(-1, 3),
            np.array(child, np.int64), np.array(start, np.int64), np.array(count, np.int64), order)


@njit(cache=True, nogil=True, inline="always")
def _box_entry(lo, hi, k, ox, oy, oz, ix, iy, iz, t_max):
    """Entry distance of a ray into box ``k`` (slab test), or inf if it misses by ``t_max``."""
    t0 = 0.0
    t1 = t_max
    for a in range(3):
        o = ox if a == 0 else (oy if a == 1 else oz)
        inv = ix if a == 0 else (iy if a == 1 else iz)
        ta = (lo[k, a] - o) * inv
        tb = (hi[k, a] - o) * inv
        if ta > tb:
            ta, tb = tb, ta
        if ta != ta:  # 0 * inf: the ray runs in the slab's plane
            ta = -np.inf
        if tb != tb:
            tb = np.inf
        t0 = max(t0, ta)
        t1 = min(t1, tb)
    return t0 if t0 <= t1 else np.inf


@njit(cache=True, nogil=True, inline="always")
def _triangle_hit(tri, f, ox, oy, oz, dx, dy, dz):
    """Möller-Trumbore distance of the ray to triangle ``f`` (inf for a miss), both sides."""
    ax, ay, az = tri[f, 0, 0], tri[f, 0, 1], tri[f, 0, 2]
    e1x, e1y, e1z = tri[f, 1, 0] - ax, tri[f, 1, 1] - ay, tri[f, 1, 2] - az
    e2x, e2y, e2z = tri[f, 2, 0] - ax, tri[f, 2, 1] - ay, tri[f, 2, 2] - az
    px, py, pz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return np.inf
    inv = 1.0 / det
    sx, sy, sz = ox - ax, oy - ay, oz - az
    u = (sx * px + sy * py + sz * pz) * inv
    if u < 0.0 or u > 1.0:
        return np.inf
    qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
    v = (dx * qx + dy * qy + dz * qz) * inv
    if v < 0.0 or u + v > 1.0:
        return np.inf
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    return t if t > 0.0 else np.inf


@njit(cache=True, nogil=True)
def _trace(tri, lo, hi, child, start, count, order, ox, oy, oz, dx, dy, dz, t_min, t_max, any_hit):
    """Nearest hit with ``t_min < t < t_max`` (or, with ``any_hit``, the first found)."""
    ix = 1.0 / dx if dx != 0.0 else np.inf
    iy = 1.0 / dy if dy != 0.0 else np.inf
    iz = 1.0 / dz if dz != 0.0 else np.inf
    stack = np.empty(_STACK, np.int64)
    best_t = t_max
    best_f = -1
    if _box_entry(lo, hi, 0, ox, oy, oz, ix, iy, iz, best_t) == np.inf:
        return np.inf, -1
    stack[0] = 0
    sp = 1
    while sp > 0:
        sp -= 1
        k = stack[sp]
        c = child[k]
        if c < 0:
            for j in range(start[k], start[k] + count[k]):
                f = order[j]
                t = _triangle_hit(tri, f, ox, oy, oz, dx, dy, dz)
                if t_min < t < best_t or (t == best_t and best_f >= 0 and f < best_f):
                    best_t = t
                    best_f = f
                    if any_hit:
                        return best_t, best_f
            continue
        ta = _box_entry(lo, hi, c, ox, oy, oz, ix, iy, iz, best_t)
        tb = _box_entry(lo, hi, c + 1, ox, oy, oz, ix, iy, iz, best_t)
        # Push the farther child first, so the nearer one is searched first.
        if ta <= tb:
            if tb < np.inf:
                stack[sp] = c + 1
                sp += 1
            if ta < np.inf:
                stack[sp] = c
                sp += 1
        else:
            if ta < np.inf:
                stack[sp] = c
                sp += 1
            if tb < np.inf:
                stack[sp] = c + 1
                sp += 1
    if best_f < 0:
        return np.inf, -1
    return best_t, best_f


@njit(parallel=True, cache=True, nogil=True)
def _cast_all(tri, lo, hi, child, start, count, order, rays, t_min, t_max, any_hit, t_out, f_out):
    for i in prange(rays.shape[0]):
        t, f = _trace(tri, lo, hi, child, start, count, order, rays[i, 0], rays[i, 1], rays[i, 2],
                      rays[i, 3], rays[i, 4], rays[i, 5], t_min, t_max, any_hit)
        t_out[i] = t
        f_out[i] = f


class BVHCaster:
    """The same queries as :class:`EmbreeCaster`, from a numba BVH (no Open3D needed).

    Triangles are intersected in float64 from float32 vertices (as Embree stores them),
    so distances agree with Embree's to its float32 rounding. ``nthreads`` is unused:
    numba's thread count (``NUMBA_NUM_THREADS``) applies.
    """

    name = "numba"

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, nthreads: int = 0):
        faces = np.asarray(faces, np.int64).reshape(-1, 3)
        v32 = np.asarray(vertices, np.float32).astype(np.float64)
        self.n_faces = len(faces)
        self._tri = np.ascontiguousarray(v32[faces]) if self.n_faces else np.zeros((0, 3, 3))
        if self.n_faces:
            self._bvh = build_bvh(v32, faces)

    def _run(self, rays, t_min, t_max, any_hit):
        n = len(rays)
        t = np.full(n, np.inf)
        f = np.full(n, -1, np.int64)
        if self.n_faces and n:
            rays = np.ascontiguousarray(np.asarray(rays, np.float32), np.float64)
            _cast_all(self._tri, *self._bvh, rays, float(t_min), float(t_max), any_hit, t, f)
        return t, f

    def cast(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hits: ``t`` (N,) float64 (inf for none), triangle (N,) int64 (-1 for none)."""
        return self._run(rays, 0.0, np.inf, False)

    def occluded(self, rays: np.ndarray, tnear: float = 0.0, tfar: float = 1.0) -> np.ndarray:
        """Whether each ray hits a triangle at ``tnear < t < tfar``."""
        return self._run(rays, tnear, tfar, True)[1] >= 0


def open3d_available() -> bool:
    """Whether Open3D (and so the Embree backend) can be imported here."""
    try:
        from pdcmap._open3d import open3d

        open3d()
    except ImportError:
        return False
    return True


def make_caster(vertices: np.ndarray, faces: np.ndarray, backend: str = "auto", nthreads: int = 0):
    """A ray caster over a triangle mesh: :class:`EmbreeCaster` or :class:`BVHCaster`.

    Parameters
    ----------
    vertices : (n, 3) array ; faces : (m, 3) int array
    backend : {"auto", "embree", "numba"}
        ``auto``: Embree when Open3D imports, else numba.
    nthreads : int
        Embree threads (0 = all cores).
    """
    if backend not in BACKENDS:
        raise ValueError(f"ray-casting backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        backend = "embree" if open3d_available() else "numba"
    cls = EmbreeCaster if backend == "embree" else BVHCaster
    return cls(vertices, faces, nthreads)
