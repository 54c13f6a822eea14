"""Depth of the holes by a sparse least-squares solve guided by surface normals.

After Zhang & Funkhouser (2018, "Deep depth completion of a single RGB-D image"): the
completed depth ``z`` minimises

    sum_pairs  w_pq [ n_pq . (z_q r_q - z_p r_p) ]^2          (normal-tangent term)
  + smoothness * sum_pairs w_pq (z_q - z_p)^2                  (weak smoothness)
  + sum_p prior_weight_p (z_p - prior_p)^2                     (plane priors)
  + regularisation * sum_p (z_p - init_p)^2                    (keeps every hole defined)

over the 4-neighbour pairs ``(p, q)`` of the image, where ``r`` is the pixel's ray (unit
camera z, :func:`~pdcmap.completion.geometry.pixel_rays`), ``n_pq`` the mean unit normal
of the pair and ``w_pq`` a pair weight (low across occlusion boundaries, where depth may
jump). A neighbour pair whose points lie on one plane with normal ``n`` satisfies the
normal-tangent term exactly, whatever the plane's distance, so measured depth around a
hole fixes the planes that continue into it. Unlike Zhang & Funkhouser's global solve,
measured pixels are not unknowns: they keep their measurement (a hard constraint), and
only the hole pixels enter the linear system, which is solved directly (SuperLU) for
each frame. The solve is linear in ``z``; its cost grows with the number of hole pixels
(:func:`solve_holes` works on a reduced resolution when asked, :class:`SolveSettings`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

from pdcmap.completion.geometry import pixel_rays, valid_depth
from pdcmap.data.frame import Intrinsics


@dataclass(frozen=True)
class SolveSettings:
    """Weights of :func:`solve_holes`' energy.

    Attributes
    ----------
    smoothness : float
        Weight of ``(z_q - z_p)^2`` relative to the normal-tangent term (weak: it only
        decides where normals leave the depth undetermined).
    regularisation : float
        Weight pulling each hole pixel towards its initial depth (tiny; it keeps the
        system regular where a hole touches no measurement and no prior).
    """

    smoothness: float = 1e-3
    regularisation: float = 1e-6

    def __post_init__(self) -> None:
        if not (self.smoothness >= 0 and np.isfinite(self.smoothness)):
            raise ValueError(f"smoothness must be finite and >= 0, got {self.smoothness}")
        if not (self.regularisation > 0 and np.isfinite(self.regularisation)):
            raise ValueError(f"regularisation must be finite and > 0, got {self.regularisation}")


def _pairs(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices ``(p, q)`` of all horizontal, then all vertical 4-neighbour pairs."""
    h, w = shape
    idx = np.arange(h * w).reshape(h, w)
    p = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    q = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    return p, q


def pair_weights_from_image(weight: np.ndarray) -> np.ndarray:
    """Pair weights (horizontal pairs, then vertical, as the solve orders them) of a
    per-pixel weight image: the smaller of the two pixels' weights."""
    weight = np.asarray(weight, dtype=np.float64)
    return np.concatenate([np.minimum(weight[:, :-1], weight[:, 1:]).ravel(),
                           np.minimum(weight[:-1, :], weight[1:, :]).ravel()])


def solve_holes(depth: np.ndarray, normals: np.ndarray, intrinsics: Intrinsics | tuple,
                pair_weight: np.ndarray | None = None, prior: np.ndarray | None = None,
                prior_weight: np.ndarray | None = None, init: np.ndarray | None = None,
                settings: SolveSettings | None = None) -> np.ndarray:
    """Fill the holes of a depth image by the normal-guided least-squares solve.

    Parameters
    ----------
    depth : ndarray, (H, W)
        Raw depth in metres; 0 or NaN = a hole (unknown). Measured pixels are kept.
    normals : ndarray, (H, W, 3)
        Unit surface normals in the camera frame (any sign); rows of zeros are allowed
        (such a pixel's pairs carry only the smoothness term).
    intrinsics : Intrinsics or (fx, fy, cx, cy)
    pair_weight : ndarray, (P,), optional
        Weight of each 4-neighbour pair, horizontal pairs first (row-major), then
        vertical ones, as :func:`pair_weights_from_image` orders them; default 1.
    prior, prior_weight : ndarray, (H, W), optional
        A depth estimate per pixel (m) and its weight (0 = none; NaN priors are ignored).
    init : ndarray, (H, W), optional
        Initial depth of the holes (e.g. the nearest-valid fill), the target of the tiny
        regularisation; default: the mean measured depth.
    settings : SolveSettings, optional

    Returns
    -------
    ndarray, (H, W) float64
        Measured depth where measured, the solve's depth in the holes (not clipped: a
        caller bounds it, e.g. by the first boundary plane).

    Raises
    ------
    ValueError
        For arrays of mismatched shapes.
    """
    settings = settings or SolveSettings()
    depth = np.asarray(depth, dtype=np.float64)
    h, w = depth.shape
    normals = np.asarray(normals, dtype=np.float64)
    if normals.shape != (h, w, 3):
        raise ValueError(f"normals must be (H, W, 3) = {(h, w, 3)}, got {normals.shape}")
    valid = valid_depth(depth)
    out = np.where(valid, depth, 0.0)
    unknown = ~valid
    n_unknown = int(unknown.sum())
    if n_unknown == 0:
        return out
    if init is None:
        init = np.full((h, w), float(depth[valid].mean()) if valid.any() else 1.0)
    init = np.asarray(init, dtype=np.float64)
    rays = pixel_rays(intrinsics, (h, w)).reshape(-1, 3)
    flat_n = normals.reshape(-1, 3)
    p, q = _pairs((h, w))
    weight = np.ones(len(p)) if pair_weight is None else np.asarray(pair_weight, dtype=np.float64)
    if weight.shape != p.shape:
        raise ValueError(f"pair_weight must have {len(p)} entries (H*(W-1) + (H-1)*W), got {weight.shape}")
    unknown_flat = unknown.ravel()
    keep = (unknown_flat[p] | unknown_flat[q]) & (weight > 0)
    p, q, weight = p[keep], q[keep], weight[keep]
    n = flat_n[p] + flat_n[q]
    # Opposite-signed normals of one surface must not cancel: align q's with p's first.
    flip = np.einsum("ij,ij->i", flat_n[p], flat_n[q]) < 0
    n = np.where(flip[:, None], flat_n[p] - flat_n[q], n)
    norm = np.linalg.norm(n, axis=1)
    n = np.where(norm[:, None] > 1e-12, n / np.maximum(norm, 1e-12)[:, None], 0.0)
    a_p = -np.einsum("ij,ij->i", n, rays[p])  # residual = a_q z_q + a_p z_p
    a_q = np.einsum("ij,ij->i", n, rays[q])

    # Unknown numbering; known depths move to the right-hand side.
    col = np.full(h * w, -1, dtype=np.int64)
    col[unknown_flat] = np.arange(n_unknown)
    z_known = out.ravel()
    sw = np.sqrt(weight)
    rows_list, cols_list, vals_list, rhs_list = [], [], [], []
    n_rows = 0
    for coef_p, coef_q, scale in ((a_p, a_q, sw), (-np.ones_like(a_p), np.ones_like(a_q),
                                                  sw * np.sqrt(settings.smoothness))):
        if scale is not sw and settings.smoothness == 0:
            continue
        r = np.arange(len(p)) + n_rows
        cp, cq = col[p], col[q]
        cp_known, cq_known = cp < 0, cq < 0
        rhs = -scale * (np.where(cp_known, coef_p * z_known[p], 0.0) + np.where(cq_known, coef_q * z_known[q], 0.0))
        rows_list += [r[~cp_known], r[~cq_known]]
        cols_list += [cp[~cp_known], cq[~cq_known]]
        vals_list += [(scale * coef_p)[~cp_known], (scale * coef_q)[~cq_known]]
        rhs_list.append(rhs)
        n_rows += len(p)
    # Priors and the regularisation: one row per unknown each.
    idx = np.flatnonzero(unknown_flat)
    reg = np.full(n_unknown, settings.regularisation)
    target = init.ravel()[idx] * settings.regularisation
    if prior is not None and prior_weight is not None:
        pw = np.asarray(prior_weight, dtype=np.float64).ravel()[idx]
        pv = np.asarray(prior, dtype=np.float64).ravel()[idx]
        use = (pw > 0) & np.isfinite(pv)
        reg = reg + np.where(use, pw, 0.0)
        target = target + np.where(use, pw * np.where(use, pv, 0.0), 0.0)
    A = sparse.csr_matrix((np.concatenate(vals_list), (np.concatenate(rows_list), np.concatenate(cols_list))),
                          shape=(n_rows, n_unknown))
    b = np.concatenate(rhs_list)
    normal_matrix = (A.T @ A + sparse.diags(reg)).tocsc()
    z = spsolve(normal_matrix, A.T @ b + target, permc_spec="COLAMD")
    out.ravel()[idx] = z
    return out
