"""Property tests (hypothesis) of the sensor model and of whole-map integration."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pdcmap.mapping import MapConfig, OccupancyMap
from pdcmap.mapping import sensor_model as sm

L_MAX = 5.015
SETTINGS = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
W, H = 32, 24
# Principal point and camera position off the lattice's symmetries: with a camera exactly
# on a voxel-centre plane, many voxel centres project exactly onto pixel borders, and
# such ties go either way in floating point.
INTR = (28.0, 28.0, 15.5 + 0.0137, 11.5 - 0.0291)
CFG = MapConfig(voxel_size=0.05, map_size=6.4)  # cube [-3.2, 3.2)^3, 128 voxels

sigmas = st.floats(0.001, 0.5)
taus = st.floats(0.01, 0.5)


@SETTINGS
@given(sigmas, taus, st.floats(-2.0, 0.5), st.floats(-2.0, 0.5))
def test_update_is_monotone_in_d(sigma, tau, d1, d2):
    d1, d2 = min(d1, d2), max(d1, d2)
    l1, l2 = sm.inverse_sensor_model(np.array([d1, d2]), sigma, tau)
    if d2 < tau:
        assert l1 <= l2
    else:
        assert np.isnan(l2)


@SETTINGS
@given(sigmas, taus, st.floats(1e-6, 2.0))
def test_update_crosses_zero_at_the_surface(sigma, tau, d):
    l0, lneg, lpos = sm.inverse_sensor_model(np.array([0.0, -d, min(d, tau / 2)]), sigma, tau)
    assert l0 == 0.0
    assert -L_MAX <= lneg < 0
    assert 0 < lpos <= L_MAX


@st.composite
def scenes(draw):
    """A depth image of a few fronto-parallel slabs and a camera pose near the centre."""
    depth = np.full((H, W), draw(st.floats(1.0, 2.2)), np.float32)
    for _ in range(draw(st.integers(0, 3))):
        u0, v0 = draw(st.integers(0, W - 4)), draw(st.integers(0, H - 4))
        du, dv = draw(st.integers(2, 16)), draw(st.integers(2, 12))
        depth[v0:v0 + dv, u0:u0 + du] = draw(st.floats(0.4, 2.2))
    yaw, pitch = draw(st.floats(-np.pi, np.pi)), draw(st.floats(-0.5, 0.5))
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Rx
    T[:3, 3] = [draw(st.floats(-0.3, 0.3)) + off for off in (0.0123, -0.0077, 0.0031)]
    return depth, T


def _grid(m):
    return m.dense_grid(CFG.origin_m, CFG.origin_m + CFG.cube_size - 1e-9)


@SETTINGS
@given(scenes(), scenes(), st.integers(0, 1))
def test_free_only_never_raises_occupancy(first, second, level):
    # Scale 0 only: a block coarsening as the camera moves away averages its cells,
    # which is not an update and may mark unobserved voxels with a neighbour's value.
    m = OccupancyMap(CFG.with_(free_space_integration_level=level, max_scale=0))
    for _ in range(3):
        m.integrate(first[0], first[1], INTR)
    o0, obs0, _ = _grid(m)
    m.integrate(second[0], second[1], INTR, free_only=np.ones((H, W), bool))
    o1, obs1, _ = _grid(m)
    changed = obs1 & ((o1 != o0) | ~obs0)
    assert (o1[changed & ~obs0] < 0).all()         # newly observed space is free
    assert (o1[changed & obs0 & (o0 > 0)] < o0[changed & obs0 & (o0 > 0)]).all()
    assert (o1[changed & obs0 & (o0 <= 0)] < 0).all()
    # Below the weight cap the mean-and-count rule is a plain sum: o only goes down.
    below_cap = changed & obs0 & (np.abs(o0) < 3 * L_MAX)
    assert (o1[below_cap] <= o0[below_cap]).all()


@SETTINGS
@given(scenes(), st.integers(0, 2 ** 31 - 1), st.integers(0, 1))
def test_invalid_depth_changes_nothing(scene, seed, level):
    """Exactly per voxel at the finest free-space level; within a voxel group's reach
    (cells integrated together as at scale 1) with coarse free-space integration."""
    depth, T = scene
    rng = np.random.default_rng(seed)
    # max_scale 0: cells are voxels, so their centres are projected below.
    m = OccupancyMap(CFG.with_(max_scale=0, free_space_integration_level=level))
    m.integrate(depth, T, INTR)
    before = m.state_dict()
    # A frame with no valid pixel at all leaves the state untouched.
    junk = np.where(rng.random(depth.shape) < 0.5, np.nan, 0.0).astype(np.float32)
    junk[0, 0] = CFG.far_plane + 1.0
    m.integrate(junk, T, INTR)
    after = m.state_dict()
    for k, v in before.items():
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(v, after[k])
    # Partly invalid: voxels whose nearest pixel is invalid keep their value. (The
    # second frame sees a subset of what the first saw: its updates lie in the box.)
    lo, hi = m.observed_bounds()
    o0, obs0, origin = m.dense_grid(lo, hi)
    holes = rng.random(depth.shape) < 0.4
    d2 = depth.copy()
    d2[holes] = 0.0
    if level:
        # A 2^3 voxel group takes its centre's pixel, at most half a group diagonal away.
        reach = int(np.ceil(0.87 * CFG.voxel_size * INTR[0] / 0.4)) + 1
        valid = ~holes
        grown = valid.copy()
        for du in range(-reach, reach + 1):
            for dv in range(-reach, reach + 1):
                grown |= np.roll(np.roll(valid, du, axis=1), dv, axis=0) & _inside_shift(du, dv)
        holes = ~grown  # pixels no voxel group near them can reach from a valid pixel
    m.integrate(d2, T, INTR)
    o1, obs1, _ = m.dense_grid(lo, hi)
    idx = np.argwhere(np.ones(o0.shape, bool))
    pw = origin + (idx + 0.5) * CFG.voxel_size
    R, t = T[:3, :3].T, -T[:3, :3].T @ T[:3, 3]
    pc = pw @ R.T + t
    z = pc[:, 2]
    untouched = np.ones(len(pw), bool)
    # A voxel keeps its value if every pixel it could round to (ties at pixel borders
    # go either way in floating point) is invalid or off the image.
    for eu in (-1e-7, 1e-7):
        for ev in (-1e-7, 1e-7):
            with np.errstate(divide="ignore", invalid="ignore"):
                u = np.floor(INTR[0] * pc[:, 0] / z + INTR[2] + 0.5 + eu)
                v = np.floor(INTR[1] * pc[:, 1] / z + INTR[3] + 0.5 + ev)
            on_image = (z > CFG.near_plane) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
            hit = np.zeros(len(pw), bool)
            hit[on_image] = ~holes[v[on_image].astype(int), u[on_image].astype(int)]
            untouched &= ~hit
    if level:
        untouched &= z >= 0.4  # voxels nearer the camera span more pixels
    untouched = untouched.reshape(o0.shape)
    np.testing.assert_array_equal(o1[untouched], o0[untouched])
    np.testing.assert_array_equal(obs1[untouched], obs0[untouched])


def _inside_shift(du: int, dv: int) -> np.ndarray:
    """Mask of the pixels that np.roll by (dv, du) filled from inside the image."""
    ok = np.ones((H, W), bool)
    if du > 0:
        ok[:, :du] = False
    elif du < 0:
        ok[:, du:] = False
    if dv > 0:
        ok[:dv, :] = False
    elif dv < 0:
        ok[dv:, :] = False
    return ok


def _rotations():
    """The 24 proper rotations that map the cube (and its voxel lattice) onto itself."""
    out = []
    for perm in ([0, 1, 2], [1, 2, 0], [2, 0, 1], [1, 0, 2], [0, 2, 1], [2, 1, 0]):
        for signs in np.ndindex(2, 2, 2):
            R = np.zeros((3, 3))
            R[range(3), perm] = np.where(np.array(signs) == 1, -1.0, 1.0)
            if np.linalg.det(R) > 0:
                out.append(R)
    return out


ROTATIONS = _rotations()


@SETTINGS
@given(scenes(), st.integers(0, 23), st.tuples(*[st.integers(-1, 1)] * 3), st.integers(0, 1))
def test_moving_world_and_pose_together_moves_the_map(scene, r, shift, level):
    """G = rotation about the cube centre by a lattice symmetry + a whole-block shift."""
    depth, T = scene
    cfg = CFG.with_(free_space_integration_level=level)
    Rg = ROTATIONS[r]
    centre = cfg.origin_m + 0.5 * cfg.cube_size
    s = np.array(shift) * 8 * cfg.voxel_size
    G = np.eye(4)
    G[:3, :3] = Rg
    G[:3, 3] = centre + s - Rg @ centre
    a, b = OccupancyMap(cfg), OccupancyMap(cfg)
    for _ in range(2):
        a.integrate(depth, T, INTR)
        b.integrate(depth, G @ T, INTR)
    o, obs, origin = a.dense_grid()
    idx = np.argwhere(obs)
    pa = origin + (idx + 0.5) * cfg.voxel_size
    pb = pa @ Rg.T + G[:3, 3]
    oa = o[obs]
    ob = b.log_odds(pb)
    same = np.isclose(oa, ob, atol=1e-3) & b.observed(pb)
    # Pixel-rounding ties (points projecting exactly between two pixels) may differ.
    assert same.mean() > 0.998
    assert abs(a.free_volume(0.03) - b.free_volume(0.03)) <= 0.002 * a.free_volume(0.03) + 1e-9
    assert abs(a.occupied_volume() - b.occupied_volume()) <= 0.01 * a.occupied_volume() + 1e-3
