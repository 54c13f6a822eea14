"""The ``geometry`` completion method on hand-made box rooms (exact depth by ray casting)."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.completion.baselines import NearestFill
from pdcmap.completion.geometric import GeometryCompletion, GeometryConfig, hole_normals
from pdcmap.completion.geometry import first_boundary_depth
from pdcmap.completion.methods import complete_frame, complete_many, load_method
from pdcmap.completion.sources import completion_method
from pdcmap.data.frame import Frame
from pdcmap.errors import ConfigError

from box_rooms import INTR, camera_pose, corridor_frame, render_room

def test_hole_normals_follow_the_room_planes_into_range_holes():
    T, truth, face, rgb, raw = corridor_frame()
    geo = hole_normals(raw, INTR, T, rgb=rgb)
    holes = raw == 0
    assert 0.2 < holes.mean() < 0.6
    true_normals = {0: [1, 0, 0], 1: [-1, 0, 0], 2: [0, 1, 0], 3: [0, -1, 0], 4: [0, 0, 1], 5: [0, 0, -1]}
    normal_w = np.zeros(face.shape + (3,))
    for f, n in true_normals.items():
        normal_w[face == f] = n
    world = geo.normals @ T[:3, :3].T
    angle = np.degrees(np.arccos(np.clip(np.sum(world * normal_w, axis=-1), -1, 1)))
    assert np.median(angle[holes]) < 1.0
    assert np.mean(angle[holes] < 11.25) > 0.85  # all but a blurred colour band at the creases
    # the far wall (x = 9 m, never measured) is inferred where the floor and ceiling end
    far_wall = holes & (face == 1)
    assert far_wall.sum() > 200
    assert np.mean(angle[far_wall] < 1.0) > 0.9


def test_geometry_fills_a_range_hole_with_the_room_and_stays_below_the_first_boundary():
    T, truth, face, rgb, raw = corridor_frame()
    z, sigma = GeometryCompletion().complete(rgb, raw, intrinsics=INTR, T_WC=T)
    holes = raw == 0
    nearest, _ = NearestFill().complete(rgb, raw)
    err = np.sqrt(np.mean((z - truth)[holes] ** 2))
    assert err < 0.25 * np.sqrt(np.mean((nearest - truth)[holes] ** 2))
    assert np.median(np.abs(z - truth)[holes] / truth[holes]) < 0.02
    assert np.all(z[~holes] == raw[~holes].astype(np.float32))
    geo = hole_normals(raw, INTR, T, rgb=rgb)
    bound, _ = first_boundary_depth(geo.planes, INTR, T, raw.shape)
    assert np.all(z[holes] <= bound[holes] * (1 + 1e-6))
    assert np.all(np.isfinite(sigma) & (sigma > 0))
    assert np.median(sigma[holes]) > 3 * np.median(sigma[~holes])


def test_a_shadow_behind_a_box_takes_the_wall_not_a_ramp():
    T = camera_pose([0.0, 0.0, 1.3], 0.0, 5.0)
    box = ((3.0, -0.4, 0.0), (3.6, 0.2, 1.6))
    truth, face, rgb = render_room(T, hi=(6.0, 1.5, 2.6), boxes=[box])
    raw = truth.copy()
    # a projector shadow: a band of the far wall right of the box's edge
    cols = np.flatnonzero((face == 6).any(axis=0))
    edge = cols.max() + 1
    band = np.zeros(raw.shape, dtype=bool)
    band[:, edge:edge + 16] = face[:, edge:edge + 16] == 1  # wide: colour is blurred next to the box
    raw[band] = 0.0
    # Measured pixels in front of the plane a hole pixel was given are occlusion edges
    # (plane_edges), and the shadow keeps the wall's plane though its nearest measurement
    # is the box (rim_agree off). The defaults are the other way round: on held-out dev
    # frames and teddy's transplanted holes, holes on furniture are far more common than
    # shadows behind it (GeometryConfig).
    config = GeometryConfig(plane_edges=True, rim_agree=False)
    z, _ = GeometryCompletion(config).complete(rgb, raw, intrinsics=INTR, T_WC=T)
    assert np.median(np.abs(z - truth)[band] / truth[band]) < 0.02
    assert np.percentile(np.abs(z - truth)[band], 90) < 0.15  # no ramp from the box (3 m) to the wall (6 m)
    # without it the box's rim pulls the shadow forward, but never beyond the wall
    z, _ = GeometryCompletion().complete(rgb, raw, intrinsics=INTR, T_WC=T)
    assert np.all(z[band] <= truth[band] * (1 + 1e-6))


def test_geometry_by_name_needs_the_camera():
    method = load_method(" Geometry ")
    assert isinstance(method, GeometryCompletion)
    T, truth, face, rgb, raw = corridor_frame()
    with pytest.raises(ConfigError, match="intrinsics"):
        complete_many(method, [rgb], [raw], "geometry")
    with pytest.raises(ConfigError, match="intrinsics"):
        method.complete(rgb, raw)
    (z, s), = complete_many(method, [rgb], [raw], "geometry", intrinsics=[INTR], poses=[T])
    z1, _ = complete_frame(method, rgb, raw, INTR.as_tuple(), T)
    assert z.dtype == np.float32 and np.array_equal(z, z1)
    with pytest.raises(ConfigError, match="checkpoint"):
        load_method("geometry", checkpoint="model.pt")
    source = completion_method("geometry")
    assert source.method == "geometry" and source.checkpoint is None


def test_bad_poses_and_empty_frames():
    method = GeometryCompletion()
    raw = np.zeros((INTR.height, INTR.width), np.float32)
    with pytest.raises(ValueError, match="T_WC"):
        method.complete(None, raw + 1, intrinsics=INTR, T_WC=np.eye(3))
    z, s = method.complete(None, raw, intrinsics=INTR, T_WC=np.eye(4))
    assert np.all(z == 0) and np.all(np.isinf(s))


def test_a_sequence_source_passes_each_frame_camera_to_the_method():
    T, truth, face, rgb, raw = corridor_frame()
    frame = Frame(rgb=rgb, depth=raw.astype(np.float32), T_WC=T, timestamp=0.0, intrinsics=INTR)
    source = completion_method("geometry")
    z, sigma = source.complete(0, frame)
    expected, _ = GeometryCompletion().complete(rgb, raw, intrinsics=INTR, T_WC=T)
    assert np.array_equal(z, expected) and sigma.shape == raw.shape
