"""Min/max depth pyramids with validity status."""

from __future__ import annotations

import numpy as np

from pdcmap.mapping.pyramid import (FULLY_VALID, NO_DATA, PARTLY_VALID, build_pyramid, pyramid_shapes,
                                    query_rect_nb)


def test_shapes_go_down_to_one_cell():
    info = pyramid_shapes(5, 7)
    assert [tuple(r[1:]) for r in info] == [(5, 7), (3, 4), (2, 2), (1, 1)]
    assert list(info[:, 0]) == [0, 35, 47, 51]


def test_level_one_by_hand():
    depth = np.array([[1.0, 2.0, 0.0, 0.0],
                      [3.0, 4.0, 0.0, 5.0],
                      [6.0, 6.0, 7.0, 8.0]], np.float32)
    sigma = depth * 0.01
    pyr = build_pyramid(depth, sigma)
    lv1 = pyr.level(1)
    np.testing.assert_array_equal(lv1["status"], [[FULLY_VALID, PARTLY_VALID], [FULLY_VALID, FULLY_VALID]])
    np.testing.assert_array_equal(lv1["z_min"], [[1.0, 5.0], [6.0, 7.0]])
    np.testing.assert_array_equal(lv1["z_max"], [[4.0, 5.0], [6.0, 8.0]])
    np.testing.assert_allclose(lv1["sigma_max"], [[0.04, 0.05], [0.06, 0.08]], rtol=1e-6)
    top = pyr.level(pyr.n_levels - 1)
    assert top["status"][0, 0] == PARTLY_VALID
    assert top["z_min"][0, 0] == 1.0 and top["z_max"][0, 0] == 8.0
    empty = build_pyramid(np.zeros((3, 3), np.float32), np.zeros((3, 3), np.float32))
    assert (empty.cells[:, 3] == NO_DATA).all()


def test_queries_are_conservative_supersets():
    rng = np.random.default_rng(3)
    h, w = 37, 53
    depth = rng.uniform(0.5, 6.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.05] = 0.0
    depth[10:20, 30:45] = 0.0  # a large hole
    sigma = (0.002 * depth ** 2).astype(np.float32)
    pyr = build_pyramid(depth, sigma)
    n_full = n_none = 0
    for _ in range(400):
        u0, u1 = np.sort(rng.integers(0, w, 2))
        v0, v1 = np.sort(rng.integers(0, h, 2))
        st, zmn, zmx, smx, _ = query_rect_nb(pyr.cells, pyr.info, u0, u1, v0, v1)
        patch = depth[v0:v1 + 1, u0:u1 + 1]
        valid = patch > 0
        if st == FULLY_VALID:
            assert valid.all()
            n_full += 1
        if st == NO_DATA:
            assert not valid.any()
            n_none += 1
        if valid.any():
            assert st != NO_DATA
            assert zmn <= patch[valid].min() and zmx >= patch[valid].max()
            assert smx >= sigma[v0:v1 + 1, u0:u1 + 1][valid].max() * (1 - 1e-6)  # stored as 1 / (3 sigma)
    # Single pixels are answered exactly.
    for v, u in [(0, 0), (15, 35), (36, 52)]:
        st, zmn, zmx, _, _ = query_rect_nb(pyr.cells, pyr.info, u, u, v, v)
        if depth[v, u] > 0:
            assert st == FULLY_VALID and zmn == zmx == depth[v, u]
        else:
            assert st == NO_DATA
    assert n_full > 0
    # A rectangle well inside the large hole is reported empty.
    st, *_ = query_rect_nb(pyr.cells, pyr.info, 32, 35, 12, 15)
    assert st == NO_DATA
