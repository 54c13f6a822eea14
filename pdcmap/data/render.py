"""Ray-cast rendering of a :class:`~pdcmap.data.scenes.Scene` (Embree through Open3D, or a numba BVH).

One primary ray per pixel centre, built by hand so that pixel ``(u, v)`` (integer
coordinates) looks along ``((u - cx) / fx, (v - cy) / fy, 1)`` in the camera frame: the
cx = 319.5 convention of :class:`~pdcmap.data.frame.Intrinsics`. (Open3D's
``create_rays_pinhole`` shoots through ``u + 0.5``, a half-pixel shift.) Directions keep
a unit z component, so the hit distance the caster returns *is* the camera-frame depth.

Outputs per pixel: depth, normals (camera frame, facing the camera), material and
triangle ids, occlusion boundaries and creases, and a shaded colour image — texture x
Lambert from several point lights + ambient, with shadows from cube shadow maps (ray-cast
once per light), Blinn-Phong highlights on glossy materials, a one-bounce reflection on
mirrors, and see-through glass whose colour blends with what lies behind it
(:attr:`RenderOutput.depth_behind` is the depth of that surface, which a depth sensor may
measure instead of the pane).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pdcmap._numba import njit
from pdcmap.data.frame import BOUNDARY_CREASE, BOUNDARY_OCCLUSION, Intrinsics
from pdcmap.data.raycast import BACKENDS, make_caster
from pdcmap.data.scenes import Scene, material_texture, texture_tile_m

_EPS = 1e-3  # metres: offset of secondary ray origins off a surface


@dataclass
class RenderConfig:
    """Shading and boundary-detection settings.

    Attributes
    ----------
    ambient : float
        Ambient irradiance (relative to a light of intensity 1 at distance 0).
    light_falloff_m : float
        Distance ``d0`` of the attenuation ``I / (1 + (d / d0)^2)``.
    max_lights : int
        Lights that illuminate a frame: the ones contributing most to its visible
        surfaces.
    shadows : bool
        Shadows from cube shadow maps (otherwise lights shine through walls).
    shadow_map_size : int
        Texels per side of each face of a light's cube shadow map.
    target_luminance : float
        Auto-exposure: median linear luminance of the image after exposure.
    exposure_limits : (float, float)
        Bounds of the auto-exposure gain.
    occlusion_abs_m, occlusion_rel : float
        Two neighbouring pixels are separated by an occlusion boundary when each lies
        farther than ``occlusion_abs_m + occlusion_rel * z`` from the other's tangent
        plane.
    crease_angle_deg : float
        Neighbours on one continuous surface whose normals differ by more than this form
        a crease.
    nthreads : int
        Embree threads (0 = all cores).
    raycaster : str
        Ray-casting backend (:func:`pdcmap.data.raycast.make_caster`): ``auto`` (Embree
        through Open3D where it imports, else the numba BVH), ``embree`` or ``numba``.
        Both give the same distances to float32 rounding.
    """

    ambient: float = 0.15
    light_falloff_m: float = 3.0
    max_lights: int = 3
    shadows: bool = True
    shadow_map_size: int = 192
    target_luminance: float = 0.22
    exposure_limits: tuple[float, float] = (0.3, 4.0)
    occlusion_abs_m: float = 0.02
    occlusion_rel: float = 0.01
    crease_angle_deg: float = 30.0
    nthreads: int = 0
    raycaster: str = "auto"

    def __post_init__(self) -> None:
        if self.raycaster not in BACKENDS:
            raise ValueError(f"raycaster must be one of {BACKENDS}, got {self.raycaster!r}")


@dataclass
class RenderOutput:
    """Everything rendered for one camera pose.

    Attributes
    ----------
    depth : ndarray, (H, W) float32
        Camera-frame z of the first surface in metres; 0 where the ray hits nothing.
    normals : ndarray, (H, W, 3) float32
        Unit normals in the camera frame, facing the camera; 0 where no surface.
    material : ndarray, (H, W) int32
        Material index of the first surface; -1 where none.
    triangle : ndarray, (H, W) int64
        Triangle index of the first surface; -1 where none.
    boundary : ndarray, (H, W) uint8
        ``BOUNDARY_OCCLUSION`` on the near side of depth discontinuities,
        ``BOUNDARY_CREASE`` at normal discontinuities of a continuous surface.
    rgb : ndarray, (H, W, 3) uint8
        Shaded colour image (sRGB).
    depth_behind : ndarray, (H, W) float32
        For pixels whose first surface is transparent, the camera-frame z of the first
        opaque surface behind it; 0 elsewhere.
    cos_incidence : ndarray, (H, W) float32
        Cosine of the angle between the viewing ray and the surface normal.
    """

    depth: np.ndarray
    normals: np.ndarray
    material: np.ndarray
    triangle: np.ndarray
    boundary: np.ndarray
    rgb: np.ndarray
    depth_behind: np.ndarray
    cos_incidence: np.ndarray


def pixel_directions(intrinsics: Intrinsics) -> np.ndarray:
    """Camera-frame ray directions through the pixel centres, (H, W, 3) float64.

    Pixel ``(u, v)`` (column, row; integer coordinates at pixel centres) maps to
    ``((u - cx) / fx, (v - cy) / fy, 1)``: the z component is 1, so a hit distance along
    the direction equals the camera-frame depth.
    """
    h, w = intrinsics.height, intrinsics.width
    u = (np.arange(w, dtype=np.float64) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(h, dtype=np.float64) - intrinsics.cy) / intrinsics.fy
    d = np.empty((h, w, 3))
    d[..., 0] = u[None, :]
    d[..., 1] = v[:, None]
    d[..., 2] = 1.0
    return d


def texture_coordinates(points: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Planar texture coordinates ``(s, t)`` in metres from world points.

    ``axis`` is the dominant axis of the surface normal (0, 1, 2): horizontal surfaces
    (axis 2) use ``(x, y)``; walls facing x use ``(y, z)``, walls facing y ``(x, z)``.
    """
    s = np.where(axis == 0, points[:, 1], points[:, 0])
    t = np.where(axis == 2, points[:, 1], points[:, 2])
    return s, t


def detect_boundaries(points: np.ndarray, normals: np.ndarray, valid: np.ndarray,
                      config: RenderConfig | None = None) -> np.ndarray:
    """Occlusion boundaries and creases from per-pixel geometry.

    Parameters
    ----------
    points : ndarray, (H, W, 3)
        Camera-frame surface points in metres.
    normals : ndarray, (H, W, 3)
        Unit camera-frame normals.
    valid : ndarray, (H, W) bool
        Pixels with a surface.
    config : RenderConfig, optional
        Thresholds.

    Returns
    -------
    ndarray, (H, W) uint8
        ``BOUNDARY_OCCLUSION`` on the nearer pixel of a 4-neighbour pair that is not on
        a common surface — each point lies off the other's tangent plane by more than
        ``occlusion_abs_m + occlusion_rel * z`` — or whose neighbour sees nothing;
        ``BOUNDARY_CREASE`` on the first pixel (left/top) of a pair on one surface whose
        normals differ by more than ``crease_angle_deg``; 0 elsewhere.
    """
    cfg = config or RenderConfig()
    return _boundaries_kernel(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(normals, dtype=np.float64),
        np.ascontiguousarray(valid, dtype=np.bool_),
        float(cfg.occlusion_abs_m), float(cfg.occlusion_rel), float(np.cos(np.deg2rad(cfg.crease_angle_deg))),
        np.uint8(BOUNDARY_OCCLUSION), np.uint8(BOUNDARY_CREASE),
    )


@njit(cache=True)
def _boundaries_kernel(points, normals, valid, abs_thr, rel_thr, cos_crease, occ_code, crease_code):
    h, w = valid.shape
    occ = np.zeros((h, w), dtype=np.bool_)
    crease = np.zeros((h, w), dtype=np.bool_)
    for i in range(h):
        for j in range(w):
            for k in range(2):
                i2 = i + 1 if k == 0 else i
                j2 = j if k == 0 else j + 1
                if i2 >= h or j2 >= w:
                    continue
                va = valid[i, j]
                vb = valid[i2, j2]
                if va and not vb:
                    occ[i, j] = True
                    continue
                if vb and not va:
                    occ[i2, j2] = True
                    continue
                if not va:
                    continue
                d_ab = 0.0
                d_ba = 0.0
                dot = 0.0
                for c in range(3):
                    diff = points[i2, j2, c] - points[i, j, c]
                    d_ab += normals[i, j, c] * diff
                    d_ba += normals[i2, j2, c] * diff
                    dot += normals[i, j, c] * normals[i2, j2, c]
                za = points[i, j, 2]
                zb = points[i2, j2, 2]
                thr = abs_thr + rel_thr * min(za, zb)
                if min(abs(d_ab), abs(d_ba)) > thr:
                    if za <= zb:
                        occ[i, j] = True
                    else:
                        occ[i2, j2] = True
                elif dot < cos_crease:
                    crease[i, j] = True
    out = np.zeros((h, w), dtype=np.uint8)
    for i in range(h):
        for j in range(w):
            if occ[i, j]:
                out[i, j] = occ_code
            elif crease[i, j]:
                out[i, j] = crease_code
    return out


# ---- per-pixel kernels (numba) ----------------------------------------------------------------


@njit(cache=True)
def _surface_kernel(origins, dirs, t, tri, face_normals):
    """World hit points, normals facing the ray, unit vectors to the eye and cos(incidence)."""
    n_px = len(t)
    points = np.zeros((n_px, 3))
    normals = np.zeros((n_px, 3))
    to_eye = np.zeros((n_px, 3))
    cos_inc = np.zeros(n_px)
    single = origins.shape[0] == 1
    for i in range(n_px):
        f = tri[i]
        if f < 0:
            continue
        o = 0 if single else i
        dl = np.sqrt(dirs[i, 0] ** 2 + dirs[i, 1] ** 2 + dirs[i, 2] ** 2)
        dot = 0.0
        for c in range(3):
            points[i, c] = origins[o, c] + dirs[i, c] * t[i]
            to_eye[i, c] = -dirs[i, c] / dl
            dot += face_normals[f, c] * to_eye[i, c]
        sign = 1.0 if dot >= 0 else -1.0
        for c in range(3):
            normals[i, c] = sign * face_normals[f, c]
        cos_inc[i] = abs(dot)
    return points, normals, to_eye, cos_inc


# ---- shadow maps -----------------------------------------------------------------------------
# A light's shadow map is a cube of 6 faces x R x R distances from the light to the first
# opaque surface. Face f = 2 * axis + (direction negative); on a face the other two axes
# (in increasing order) give s (columns) and t (rows) in [-1, 1].


def cube_directions(size: int) -> np.ndarray:
    """Unit directions through the texel centres of a cube map, (6, R, R, 3) float64."""
    c = (np.arange(size) + 0.5) / size * 2 - 1
    t, s = np.meshgrid(c, c, indexing="ij")
    out = np.empty((6, size, size, 3))
    for face in range(6):
        axis, sign = face // 2, (-1.0 if face % 2 else 1.0)
        others = [a for a in range(3) if a != axis]
        out[face, ..., axis] = sign
        out[face, ..., others[0]] = s
        out[face, ..., others[1]] = t
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


@njit(cache=True, fastmath=True)
def _cube_visibility(cube, dx, dy, dz, bias):
    """Fraction (0..1, bilinear percentage-closer filtering) of a point at offset
    ``(dx, dy, dz)`` from the light that the light's cube map says is lit."""
    ax = abs(dx)
    ay = abs(dy)
    az = abs(dz)
    if ax >= ay and ax >= az:
        axis = 0
        m = ax
        a = dy
        b = dz
        neg = dx < 0
    elif ay >= az:
        axis = 1
        m = ay
        a = dx
        b = dz
        neg = dy < 0
    else:
        axis = 2
        m = az
        a = dx
        b = dy
        neg = dz < 0
    if m <= 0:
        return 1.0
    face = 2 * axis + (1 if neg else 0)
    size = cube.shape[1]
    u = (a / m + 1) * 0.5 * size - 0.5
    v = (b / m + 1) * 0.5 * size - 0.5
    u0 = int(np.floor(u))
    v0 = int(np.floor(v))
    fu = u - u0
    fv = v - v0
    dist = np.sqrt(dx * dx + dy * dy + dz * dz) - bias
    lit = 0.0
    for k in range(4):
        vi = v0 + (k // 2)
        ui = u0 + (k % 2)
        vi = min(max(vi, 0), size - 1)
        ui = min(max(ui, 0), size - 1)
        wgt = (fu if k % 2 else 1 - fu) * (fv if k // 2 else 1 - fv)
        if dist <= cube[face, vi, ui]:
            lit += wgt
    return lit


@njit(cache=True, fastmath=True)
def _shade_kernel(points, normals, to_eye, tri, face_material, face_axis, textures, tile_m, ambient,
                  emissive, ks, shininess, light_pos, light_int, light_col, sel, cubes, use_shadows, falloff):
    """Diffuse and specular radiance per pixel (see :meth:`Renderer.shade_parts`)."""
    n_px = len(tri)
    diffuse = np.zeros((n_px, 3))
    spec = np.zeros((n_px, 3))
    n_tex = textures.shape[1]
    for i in range(n_px):
        f = tri[i]
        if f < 0:
            continue
        m = face_material[f]
        ax = face_axis[f]
        s = points[i, 1] if ax == 0 else points[i, 0]
        t = points[i, 1] if ax == 2 else points[i, 2]
        scale = n_tex / tile_m[m]
        u = s * scale - 0.5
        v = t * scale - 0.5
        u0 = np.floor(u)
        v0 = np.floor(v)
        fu = u - u0
        fv = v - v0
        j0 = int(u0) % n_tex
        i0 = int(v0) % n_tex
        j1 = (j0 + 1) % n_tex
        i1 = (i0 + 1) % n_tex
        e = ambient + emissive[m]
        irr0 = e
        irr1 = e
        irr2 = e
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for li in range(len(sel)):
            L = sel[li]
            lx = light_pos[L, 0] - points[i, 0]
            ly = light_pos[L, 1] - points[i, 1]
            lz = light_pos[L, 2] - points[i, 2]
            dist = np.sqrt(lx * lx + ly * ly + lz * lz)
            if dist < 1e-9:
                continue
            lx /= dist
            ly /= dist
            lz /= dist
            ndl = normals[i, 0] * lx + normals[i, 1] * ly + normals[i, 2] * lz
            if ndl <= 0:
                continue
            att = light_int[L] / (1.0 + (dist / falloff) ** 2)
            if att * ndl < 0.01 * ambient:
                continue  # too faint to matter: skip the shadow lookup
            if use_shadows:
                # Normal offset of about a texel against shadow acne.
                off = 2.5 * dist / cubes.shape[2]
                vis = _cube_visibility(cubes[li], points[i, 0] + normals[i, 0] * off - light_pos[L, 0],
                                       points[i, 1] + normals[i, 1] * off - light_pos[L, 1],
                                       points[i, 2] + normals[i, 2] * off - light_pos[L, 2], 0.01 + 0.01 * dist)
                if vis <= 0:
                    continue
                att *= vis
            irr0 += att * ndl * light_col[L, 0]
            irr1 += att * ndl * light_col[L, 1]
            irr2 += att * ndl * light_col[L, 2]
            if ks[m] > 0:
                hx = lx + to_eye[i, 0]
                hy = ly + to_eye[i, 1]
                hz = lz + to_eye[i, 2]
                hn = np.sqrt(hx * hx + hy * hy + hz * hz)
                if hn > 1e-9:
                    ndh = (normals[i, 0] * hx + normals[i, 1] * hy + normals[i, 2] * hz) / hn
                    if ndh > 0.7:  # below, (n.h)^shininess is negligible for shininess >= 30
                        sp = ks[m] * ndh ** shininess[m] * att
                        s0 += sp * light_col[L, 0]
                        s1 += sp * light_col[L, 1]
                        s2 += sp * light_col[L, 2]
        for c in range(3):
            a = (textures[m, i0, j0, c] * (1 - fu) + textures[m, i0, j1, c] * fu) * (1 - fv) + (
                textures[m, i1, j0, c] * (1 - fu) + textures[m, i1, j1, c] * fu) * fv
            irr = irr0 if c == 0 else (irr1 if c == 1 else irr2)
            diffuse[i, c] = a * irr
        spec[i, 0] = s0
        spec[i, 1] = s1
        spec[i, 2] = s2
    return diffuse, spec


@njit(cache=True)
def _rays_kernel(origins, dirs):
    """Ray array (N, 6) float32 from origins (1 or N, 3) and directions (N, 3)."""
    n = dirs.shape[0]
    out = np.empty((n, 6), dtype=np.float32)
    single = origins.shape[0] == 1
    for i in range(n):
        o = 0 if single else i
        for c in range(3):
            out[i, c] = origins[o, c]
            out[i, 3 + c] = dirs[i, c]
    return out


@njit(cache=True)
def _rotate_kernel(vectors, R):
    """``vectors @ R.T`` for (N, 3) vectors (numpy's matmul is slow for this shape)."""
    n = vectors.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        for r in range(3):
            out[i, r] = R[r, 0] * vectors[i, 0] + R[r, 1] * vectors[i, 1] + R[r, 2] * vectors[i, 2]
    return out


@njit(cache=True)
def _shadow_candidates(depth, fb, margin_px, border_px):
    """Pixels a projector at +x (``fb = fx * baseline`` px m) might not see.

    The projector ray to a pixel lies in the pixel's image row (the baseline is along x).
    Scanning a row from the right, a pixel whose projector column ``u - fb / z`` is not
    left of every column seen so far (to within ``margin_px``) is behind one of those
    pixels: a candidate. The ``border_px`` right-most columns are always candidates
    (occluders outside the image).
    """
    h, w = depth.shape
    out = np.zeros((h, w), dtype=np.bool_)
    for v in range(h):
        m = np.inf
        for u in range(w - 1, -1, -1):
            z = depth[v, u]
            if not (z > 0):
                continue
            up = u - fb / z
            if up >= m - margin_px or u >= w - border_px:
                out[v, u] = True
            if up < m:
                m = up
    return out


_SRGB_LUT_SIZE = 4096
_SRGB_LUT = np.round(255.0 * (np.arange(_SRGB_LUT_SIZE) / (_SRGB_LUT_SIZE - 1)) ** (1 / 2.2)).astype(np.uint8)


@njit(cache=True)
def _encode_srgb(rad, gain, lut):
    """Exposure, a soft highlight roll-off and sRGB encoding (look-up table) to uint8."""
    n_px = rad.shape[0]
    top = len(lut) - 1
    out = np.empty((n_px, 3), dtype=np.uint8)
    for i in range(n_px):
        for c in range(3):
            x = rad[i, c] * gain
            x = x / (1.0 + 0.15 * x)
            if x < 0:
                x = 0.0
            elif x > 1:
                x = 1.0
            out[i, c] = lut[int(x * top + 0.5)]
    return out


class Renderer:
    """Renders a scene from camera poses.

    Builds two ray-casting scenes once (:func:`~pdcmap.data.raycast.make_caster`): every
    triangle (primary rays), and the opaque ones only (shadow maps, projector visibility,
    rays continuing behind glass).

    Parameters
    ----------
    scene : Scene
    config : RenderConfig, optional
    """

    def __init__(self, scene: Scene, config: RenderConfig | None = None):
        self.scene = scene
        self.config = config or RenderConfig()
        v = scene.vertices.astype(np.float32)
        f = scene.faces.astype(np.uint32)
        mats = scene.materials
        self.face_material = np.ascontiguousarray(scene.face_material, dtype=np.int64)
        self.face_normals = np.ascontiguousarray(scene.face_normals, dtype=np.float64)
        self.face_axis = np.argmax(np.abs(self.face_normals), axis=1).astype(np.int8)
        self.transparent = np.array([m.transparent for m in mats], dtype=bool)
        self.spec_strength = np.array([m.specular_strength for m in mats], dtype=np.float64)
        self.shininess = np.array([m.shininess for m in mats], dtype=np.float64)
        self.reflectivity = np.array([m.reflectivity for m in mats], dtype=np.float64)
        self.opacity = np.array([m.opacity for m in mats], dtype=np.float64)
        self.emissive = np.array([m.emissive for m in mats], dtype=np.float64)
        self.textures = (np.stack([material_texture(m) for m in mats]) if mats
                         else np.zeros((1, 1, 1, 3), np.float32))
        self.tile_m = np.array([texture_tile_m(m) for m in mats] or [1.0], dtype=np.float64)
        self.light_pos = np.array([lt.position for lt in scene.lights], dtype=np.float64).reshape(-1, 3)
        self.light_int = np.array([lt.intensity for lt in scene.lights], dtype=np.float64)
        self.light_col = np.array([lt.color for lt in scene.lights], dtype=np.float64).reshape(-1, 3)

        backend, threads = self.config.raycaster, self.config.nthreads
        self._full = make_caster(v, f, backend, threads)
        opaque = ~self.transparent[self.face_material] if len(f) else np.zeros(0, bool)
        self._opaque_ids = np.flatnonzero(opaque)
        self._opaque = make_caster(v, np.ascontiguousarray(f[self._opaque_ids]), self._full.name, threads)
        self._dirs_cache: dict[tuple, np.ndarray] = {}
        self._shadow_maps: dict[int, np.ndarray] = {}
        self._cube_dirs: dict[int, np.ndarray] = {}

    # ---- ray casting primitives -------------------------------------------------------------

    def _cast(self, origins: np.ndarray, dirs: np.ndarray, opaque: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """First hits: ``(t (N,) float64 with inf for none, triangle (N,) int64 with -1)``."""
        if len(origins) == 0:
            return np.zeros(0), np.zeros(0, np.int64)
        scene = self._opaque if opaque else self._full
        if opaque and len(self._opaque_ids) == 0:
            return np.full(len(dirs), np.inf), np.full(len(dirs), -1, np.int64)
        rays = _rays_kernel(np.ascontiguousarray(origins, np.float64), np.ascontiguousarray(dirs, np.float64))
        t, tri = scene.cast(rays)
        if opaque:
            tri = np.where(tri >= 0, self._opaque_ids[np.maximum(tri, 0)], -1)
        return t, tri

    def occluded(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Whether each segment ``origin + s * dir``, ``0 < s < 1``, hits an opaque surface."""
        if len(dirs) == 0 or len(self._opaque_ids) == 0:
            return np.zeros(len(dirs), dtype=bool)
        rays = _rays_kernel(np.ascontiguousarray(origins, np.float64), np.ascontiguousarray(dirs, np.float64))
        return self._opaque.occluded(rays, 0.0, 1.0)

    def directions(self, intrinsics: Intrinsics) -> np.ndarray:
        """Cached :func:`pixel_directions` flattened to (H*W, 3)."""
        key = (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, intrinsics.width, intrinsics.height)
        if key not in self._dirs_cache:
            self._dirs_cache[key] = pixel_directions(intrinsics).reshape(-1, 3)
        return self._dirs_cache[key]

    # ---- shading ------------------------------------------------------------------------------

    def albedo(self, points: np.ndarray, tri: np.ndarray) -> np.ndarray:
        """Linear texture colour (N, 3) at world ``points`` on triangles ``tri`` (bilinear)."""
        n = len(tri)
        none = np.zeros(0, np.int64)
        diffuse, _ = _shade_kernel(
            np.ascontiguousarray(points, np.float64), np.zeros((n, 3)), np.zeros((n, 3)),
            np.asarray(tri, np.int64), self.face_material, self.face_axis, self.textures, self.tile_m, 1.0,
            np.zeros_like(self.emissive), self.spec_strength, self.shininess, self.light_pos, self.light_int,
            self.light_col, none, np.zeros((0, 6, 1, 1), np.float32), False, 1.0)
        return diffuse

    def _select_lights(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Indices of the lights contributing most (unshadowed) to a sample of visible points."""
        nl = len(self.light_pos)
        k = min(self.config.max_lights, nl)
        if k == 0 or len(points) == 0:
            return np.zeros(0, np.int64)
        p, n = points, normals
        L = self.light_pos[None, :, :] - p[:, None, :]
        dist = np.linalg.norm(L, axis=2)
        ndl = np.maximum(np.einsum("ijk,ijk->ij", L, n[:, None, :]) / np.maximum(dist, 1e-9), 0)
        att = self.light_int / (1 + (dist / self.config.light_falloff_m) ** 2)
        score = (att * ndl).sum(axis=0)
        order = np.argsort(-score, kind="stable")[:k]
        return np.sort(order[score[order] > 0]).astype(np.int64)

    def shade(self, points: np.ndarray, normals: np.ndarray, to_eye: np.ndarray, tri: np.ndarray,
              lights: np.ndarray, shadows: bool | None = None) -> np.ndarray:
        """Linear radiance (N, 3): ``albedo * (ambient + emission + sum of lights) + highlights``.

        See :meth:`shade_parts` for the parameters.
        """
        diffuse, spec = self.shade_parts(points, normals, to_eye, tri, lights, shadows)
        return diffuse + spec

    def shade_parts(self, points: np.ndarray, normals: np.ndarray, to_eye: np.ndarray, tri: np.ndarray,
                    lights: np.ndarray, shadows: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Diffuse and specular linear radiance, each (N, 3).

        Diffuse is ``albedo * (ambient + emissive + sum_l I_l max(n.l, 0) / (1 + (d_l / d0)^2))``
        over the visible lights; specular is Blinn-Phong ``ks (n.h)^shininess`` per light.

        Parameters
        ----------
        points, normals, to_eye : ndarray, (N, 3)
            World points, unit normals facing the viewer, unit vectors towards the viewer.
        tri : ndarray, (N,) int64
            Triangle ids (material and texture); entries < 0 are skipped (zero radiance).
        lights : ndarray of int
            Indices of the lights to use.
        shadows : bool, optional
            Use the lights' shadow maps (default: ``config.shadows``).
        """
        cfg = self.config
        shadows = cfg.shadows if shadows is None else shadows
        points = np.ascontiguousarray(points, np.float64)
        normals = np.ascontiguousarray(normals, np.float64)
        tri = np.asarray(tri, np.int64)
        sel = np.asarray(lights, np.int64)
        cubes = (np.stack([self.shadow_map(int(li)) for li in sel]) if (shadows and len(sel))
                 else np.ones((len(sel), 6, 1, 1), np.float32))
        return _shade_kernel(points, normals, np.ascontiguousarray(to_eye, np.float64), tri, self.face_material,
                             self.face_axis, self.textures, self.tile_m, float(cfg.ambient), self.emissive,
                             self.spec_strength, self.shininess, self.light_pos, self.light_int, self.light_col,
                             sel, cubes, bool(shadows and len(sel)), float(cfg.light_falloff_m))

    def prepare_shadow_maps(self) -> None:
        """Compute every light's shadow map now (otherwise each is made on first use)."""
        if self.config.shadows:
            for li in range(len(self.light_pos)):
                self.shadow_map(li)

    def shadow_map(self, light: int) -> np.ndarray:
        """The cube shadow map of light ``light``, (6, R, R) float32 distances in metres
        (computed by ray casting the opaque surfaces on first use, then cached)."""
        if light not in self._shadow_maps:
            size = int(self.config.shadow_map_size)
            if size not in self._cube_dirs:
                self._cube_dirs[size] = cube_directions(size).reshape(-1, 3)
            dirs = self._cube_dirs[size]
            t, _ = self._cast(self.light_pos[light][None, :], dirs, opaque=True)
            self._shadow_maps[light] = np.minimum(t, 1e4).astype(np.float32).reshape(6, size, size)
        return self._shadow_maps[light]

    def _shade_hits(self, origins: np.ndarray, dirs: np.ndarray, t: np.ndarray, tri: np.ndarray,
                    lights: np.ndarray) -> np.ndarray:
        """Radiance of secondary hits (a dim grey where a ray escapes)."""
        p, n, e, _ = _surface_kernel(np.ascontiguousarray(origins, np.float64), np.ascontiguousarray(dirs),
                                     t, tri, self.face_normals)
        rad = self.shade(p, n, e, tri, lights)
        rad[tri < 0] = 0.05
        return rad

    # ---- frames -------------------------------------------------------------------------------

    def render(self, T_WC: np.ndarray, intrinsics: Intrinsics) -> RenderOutput:
        """Render one frame from camera-to-world pose ``T_WC`` (4, 4)."""
        h, w = intrinsics.height, intrinsics.width
        T = np.asarray(T_WC, dtype=np.float64)
        R, origin = T[:3, :3], T[:3, 3]
        dirs_c = self.directions(intrinsics)
        dirs = _rotate_kernel(dirs_c, R)
        t, tri = self._cast(origin[None, :], dirs)
        valid = tri >= 0
        depth = np.where(valid, t, 0.0)
        p_w, n_w, to_eye, cos_inc = _surface_kernel(origin[None, :], dirs, t, tri, self.face_normals)
        normals_c = _rotate_kernel(n_w, np.ascontiguousarray(R.T))
        material = np.where(valid, self.face_material[np.maximum(tri, 0)], -1).astype(np.int32)

        sample = np.flatnonzero(valid)[:: max(1, int(valid.sum()) // 2000)]
        lights = self._select_lights(p_w[sample], n_w[sample])
        diffuse, spec = self.shade_parts(p_w, n_w, to_eye, tri, lights)
        rad = diffuse + spec
        # Mirrors: blend with one reflection bounce.
        mat_safe = np.maximum(material, 0)
        refl = valid & (self.reflectivity[mat_safe] > 0)
        if refl.any():
            d = -to_eye[refl]
            n = n_w[refl]
            r = d - 2 * np.einsum("ij,ij->i", d, n)[:, None] * n
            o = p_w[refl] + n * _EPS
            tr, trr = self._cast(o, r, opaque=True)
            k = self.reflectivity[material[refl]][:, None]
            rad[refl] = (1 - k) * rad[refl] + k * self._shade_hits(o, r, tr, trr, lights)
        # Glass: continue behind the pane, blend colours, keep the depth behind.
        depth_behind = np.zeros(h * w)
        glass = valid & self.transparent[mat_safe]
        if glass.any():
            g_idx = np.flatnonzero(glass)
            o = p_w[g_idx] + dirs[g_idx] * _EPS
            tb, trb = self._cast(o, dirs[g_idx], opaque=True)
            hit_b = trb >= 0
            depth_behind[g_idx[hit_b]] = t[g_idx[hit_b]] + _EPS + tb[hit_b]
            a = self.opacity[material[g_idx]][:, None]
            behind = self._shade_hits(o, dirs[g_idx], tb, trb, lights)
            rad[g_idx] = a * diffuse[g_idx] + spec[g_idx] + (1 - a) * behind
        rgb = self._expose(rad, valid)

        points_c = dirs_c * depth[:, None]
        boundary = detect_boundaries(points_c.reshape(h, w, 3), normals_c.reshape(h, w, 3),
                                     valid.reshape(h, w), self.config)
        return RenderOutput(
            depth=depth.reshape(h, w).astype(np.float32),
            normals=normals_c.reshape(h, w, 3).astype(np.float32),
            material=material.reshape(h, w),
            triangle=tri.reshape(h, w),
            boundary=boundary,
            rgb=rgb.reshape(h, w, 3),
            depth_behind=depth_behind.reshape(h, w).astype(np.float32),
            cos_incidence=cos_inc.reshape(h, w).astype(np.float32),
        )

    def _expose(self, rad: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Auto-exposure (median luminance to ``target_luminance``) and sRGB encoding."""
        cfg = self.config
        idx = np.flatnonzero(valid)[::4]  # a quarter of the pixels pins the median well enough
        if len(idx):
            lum = 0.2126 * rad[idx, 0] + 0.7152 * rad[idx, 1] + 0.0722 * rad[idx, 2]
            med = float(np.median(lum))
        else:
            med = cfg.target_luminance
        gain = float(np.clip(cfg.target_luminance / max(med, 1e-6), *cfg.exposure_limits))
        return _encode_srgb(np.ascontiguousarray(rad), gain, _SRGB_LUT)

    def projector_shadow(self, T_WC: np.ndarray, intrinsics: Intrinsics, depth: np.ndarray,
                         offset=(0.075, 0.0, 0.0), tolerance_m: float = 0.01) -> np.ndarray:
        """Pixels whose surface point cannot be seen from a projector beside the camera.

        Parameters
        ----------
        T_WC : ndarray, (4, 4)
        intrinsics : Intrinsics
        depth : ndarray, (H, W)
            Camera-frame z of the surface each pixel measures (0 = none).
        offset : (3,) float
            Projector centre in the camera frame (metres): the sensor baseline.
        tolerance_m : float
            Rays stop this far short of the surface point (avoids self-hits).

        Returns
        -------
        ndarray, (H, W) bool
            True where an opaque surface lies between the projector and the point. For a
            baseline along +x, rays are cast only for pixels an image-row scan finds
            possibly shadowed (and the right-most columns, for occluders outside the
            image); other offsets cast a ray for every pixel.
        """
        h, w = depth.shape
        z2 = np.asarray(depth, dtype=np.float64)
        z2 = np.where(np.isfinite(z2), z2, 0.0)
        proj_c = np.asarray(offset, dtype=np.float64)
        if proj_c[0] > 0 and proj_c[1] == 0 and proj_c[2] == 0:
            # Only pixels an image-row scan flags can be shadowed: cast rays for those.
            fb = intrinsics.fx * proj_c[0]
            cand = _shadow_candidates(z2, fb, 0.5, int(np.ceil(fb / 0.4)))
            # Widen by two columns and a row: shadow borders decided below pixel level.
            cand = cv2.dilate(cand.astype(np.uint8), np.ones((3, 5), np.uint8)) > 0
        else:
            cand = z2 > 0
        z = z2.reshape(-1)
        ok = np.flatnonzero(cand.reshape(-1))
        out = np.zeros(h * w, dtype=bool)
        if len(ok) == 0:
            return out.reshape(h, w)
        T = np.asarray(T_WC, dtype=np.float64)
        p_c = self.directions(intrinsics)[ok] * z[ok, None]
        seg = p_c - proj_c
        length = np.linalg.norm(seg, axis=1)
        seg *= np.clip(1 - tolerance_m / np.maximum(length, 1e-9), 0, 1)[:, None]
        o_w = T[:3, :3] @ proj_c + T[:3, 3]
        out[ok] = self.occluded(o_w[None, :], _rotate_kernel(seg, T[:3, :3]))
        return out.reshape(h, w)
