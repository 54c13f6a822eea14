"""OctoMap .bt export, read back with pyoctomap."""

from __future__ import annotations

import numpy as np
import pytest

from fake_maps import DenseFakeMap, grid_centres
from pdcmap.mapping.octomap_export import export_octomap

pyoctomap = pytest.importorskip("pyoctomap")

N, VS = 64, 0.05


def _room(origin, n=N, vs=VS) -> DenseFakeMap:
    """A walled box with a table, one unobserved quadrant, coarse free leaves."""
    x, y, z = grid_centres(n, vs, origin)
    o = np.full((n, n, n), -100.0, np.float32)
    inside = (np.abs(x) < 0.6) & (np.abs(y) < 0.5) & (np.abs(z) < 0.4)
    o[inside & ((np.abs(x) > 0.5) | (z < -0.3))] = 90.0
    o[inside & (np.abs(x - 0.1) < 0.1) & (np.abs(y) < 0.15)] = 40.0
    o[inside & (np.abs(x + 0.3) < 0.05) & (np.abs(y) < 0.05)] = -2.0  # weakly free
    observed = inside & ~((x > 0.2) & (y > 0.2))
    return DenseFakeMap(o, observed, vs, origin)


def _read(path):
    tree = pyoctomap.OcTree(1.0)
    assert tree.readBinary(str(path))
    return tree


def _classify_octomap(tree, points):
    """0 unknown, 1 free, 2 occupied at each point, as OctoMap answers."""
    out = np.zeros(len(points), np.int8)
    for i, p in enumerate(points):
        node = tree.search(p)
        if node is not None:
            out[i] = 2 if tree.isNodeOccupied(node) else 1
    return out


def _classify_map(m, points, threshold=0.0):
    return np.where(m.observed(points), np.where(m.log_odds(points) > threshold, 2, 1), 0).astype(np.int8)


def _voxel_centres(m, shift=np.zeros(3)):
    x, y, z = grid_centres(m.size_voxels, m.voxel_size, m.origin + shift)
    return np.stack([x, y, z], -1).reshape(-1, 3)


@pytest.mark.parametrize("origin", [np.full(3, -N / 2 * VS), np.array([-1.55, -1.65, -1.45])],
                        ids=["default-origin", "odd-origin"])
def test_classification_agrees_at_every_voxel(tmp_path, origin):
    m = _room(origin)
    assert m.leaves().size.max() >= 4  # coarse leaves are exercised
    placement = export_octomap(m, tmp_path / "room.bt")
    np.testing.assert_array_equal(placement.shift_m, 0.0)
    np.testing.assert_array_equal(placement.key_offset, 32768 + np.rint(origin / VS))
    tree = _read(tmp_path / "room.bt")
    assert tree.getResolution() == VS
    assert tree.size() == placement.n_nodes and tree.getNumLeafNodes() == placement.n_leaves
    points = _voxel_centres(m)
    expected = _classify_map(m, points)
    assert {0, 1, 2} <= set(np.unique(expected))
    np.testing.assert_array_equal(_classify_octomap(tree, points), expected)
    # OctoMap puts the world point in the same key as we do.
    keys = placement.world_to_key(points[:50])
    np.testing.assert_array_equal(keys, [list(tree.coordToKey(p)) for p in points[:50]])


def test_identical_to_octomaps_own_writer(tmp_path):
    """Same cells inserted into OctoMap and written by it give the same binary data."""
    for origin in (np.full(3, -N / 2 * VS), np.array([-1.55, -1.65, -1.45])):
        m = _room(origin)
        export_octomap(m, tmp_path / "ours.bt")
        reference = pyoctomap.OcTree(VS)
        points = _voxel_centres(m)
        labels = _classify_map(m, points)
        for p, label in zip(points[labels > 0], labels[labels > 0]):
            reference.updateNode(p, bool(label == 2))
        reference.writeBinary(str(tmp_path / "theirs.bt"))
        ours, theirs = (tmp_path / "ours.bt").read_bytes(), (tmp_path / "theirs.bt").read_bytes()
        assert ours[ours.index(b"\ndata\n"):] == theirs[theirs.index(b"\ndata\n"):]
        assert b"\nsize %d\n" % reference.size() in ours


def test_whole_cube_leaf_and_misaligned_tiling(tmp_path):
    n, vs = 16, 0.1
    free = np.full((n, n, n), -100.0, np.float32)
    for origin in (np.full(3, -0.8), np.array([-0.7, -0.9, -0.3])):
        m = DenseFakeMap(free, np.ones_like(free, bool), vs, origin)
        assert len(m.leaves().size) == 1 and m.leaves().size[0] == n
        placement = export_octomap(m, tmp_path / "free.bt")
        tree = _read(tmp_path / "free.bt")
        points = _voxel_centres(m)
        assert np.all(_classify_octomap(tree, points) == 1)
        outside = m.origin + np.array([[-0.05, 0.5, 0.5], [1.65, 0.5, 0.5], [0.5, 0.5, 1.7]])
        assert np.all(_classify_octomap(tree, outside) == 0)
        volume = sum(leaf.getSize() ** 3 for leaf in tree.begin_leafs())
        assert volume == pytest.approx((n * vs) ** 3)
        if not np.any(np.rint(origin / vs) % n):
            assert placement.n_leaves == 8  # default-like origin: cut into octants only


def test_sub_voxel_origin_is_reported_as_a_shift(tmp_path):
    origin = np.full(3, -N / 2 * VS) + np.array([0.02, 0.0, -0.01])
    m = _room(origin)
    placement = export_octomap(m, tmp_path / "shifted.bt")
    np.testing.assert_allclose(placement.shift_m, [-0.02, 0.0, 0.01], atol=1e-12)
    assert b"shift_m" in (tmp_path / "shifted.bt").read_bytes()[:400]
    tree = _read(tmp_path / "shifted.bt")
    # Each pdcmap voxel is found in OctoMap at its centre moved by shift_m.
    points = _voxel_centres(m)
    np.testing.assert_array_equal(
        _classify_octomap(tree, points + placement.shift_m), _classify_map(m, points))


def test_threshold_empty_map_and_range(tmp_path):
    m = _room(np.full(3, -N / 2 * VS))
    export_octomap(m, tmp_path / "strict.bt", occupied_above=50.0)
    points = _voxel_centres(m)
    np.testing.assert_array_equal(_classify_octomap(_read(tmp_path / "strict.bt"), points),
                                  _classify_map(m, points, threshold=50.0))

    empty = DenseFakeMap(np.zeros((8, 8, 8), np.float32), np.zeros((8, 8, 8), bool), 0.1, np.zeros(3))
    placement = export_octomap(empty, tmp_path / "empty.bt")
    assert placement.n_nodes == 0
    assert _read(tmp_path / "empty.bt").size() == 0

    far = DenseFakeMap(np.zeros((8, 8, 8), np.float32), np.ones((8, 8, 8), bool), 0.1, np.array([4000.0, 0, 0]))
    with pytest.raises(ValueError, match="key range"):
        export_octomap(far, tmp_path / "far.bt")
    assert not (tmp_path / "far.bt").exists()
