"""Cross-section images of occupancy maps."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from fake_maps import DenseFakeMap
from mapscene import sequence
from pdcmap.mapping import MapConfig, OccupancyMap
from pdcmap.mapping.cross_section import (
    FREE_RGB,
    OCCUPIED_RGB,
    UNKNOWN_RGB,
    cross_section,
    occupancy_colours,
    save_cross_section_png,
)

VS = 0.1
N = 16
ORIGIN = np.array([-0.8, -0.8, -0.8])


@pytest.fixture
def room() -> DenseFakeMap:
    """Free box with an occupied pillar, an unknown corner, and one p = 0.5 voxel.

    Observed voxels: x index 2..13, y 2..13, z 2..13 (world -0.6..0.6 m); pillar at
    x index 10..11, y 3..4 (world x 0.2..0.4, y -0.5..-0.3), all z; unknown where
    x index >= 12 and y index >= 12 (world x, y >= 0.4).
    """
    o = np.full((N, N, N), -60.0, np.float32)
    observed = np.zeros((N, N, N), bool)
    observed[2:14, 2:14, 2:14] = True
    o[10:12, 3:5, :] = 80.0
    observed[12:14, 12:14, :] = False
    o[5, 9, 8] = 0.0
    return DenseFakeMap(o, observed, VS, ORIGIN)


def test_colours_at_known_cells(room):
    cs = cross_section(room, "z", 0.05)
    # Default extent: the observed bounding box, one pixel per voxel.
    assert cs.extent == pytest.approx((-0.6, 0.6, -0.6, 0.6))
    assert cs.rgb.shape == (12, 12, 3) and cs.rgb.dtype == np.uint8
    assert cs.axis_names == ("x", "y")

    def pixel(x, y):
        col = int((x - cs.extent[0]) / cs.resolution)
        row = int((cs.extent[3] - y) / cs.resolution)  # row 0 at the top (largest y)
        return tuple(cs.rgb[row, col])

    assert pixel(-0.45, 0.05) == FREE_RGB
    assert pixel(0.25, -0.45) == OCCUPIED_RGB
    assert pixel(0.35, -0.35) == OCCUPIED_RGB
    assert pixel(0.45, 0.45) == UNKNOWN_RGB
    assert pixel(0.55, 0.55) == UNKNOWN_RGB
    assert pixel(0.45, 0.35) == FREE_RGB
    # The pillar is in the bottom half of the image (negative y), on the right.
    rows, cols = np.nonzero(np.all(cs.rgb == OCCUPIED_RGB, axis=-1))
    assert rows.min() >= 6 and cols.min() >= 6
    assert len(rows) == 4


def test_intermediate_probability_is_a_blend(room):
    cs = cross_section(room, 2, 0.25)  # z index 10: no p = 0.5 voxel here
    assert not np.any(np.all(cs.rgb == np.rint((np.add(FREE_RGB, OCCUPIED_RGB)) / 2), axis=-1))
    cs = cross_section(room, 2, -0.75 + 8 * VS)  # z index 8 holds o = 0 at (5, 9)
    col, row = 5 - 2, 13 - 9  # column from x index 2, row 0 = y index 13
    expected = np.rint((np.array(FREE_RGB) + np.array(OCCUPIED_RGB)) / 2)
    np.testing.assert_array_equal(cs.rgb[row, col], expected)
    colours = occupancy_colours(np.array([-200.0, 200.0, 0.0, 5.0]), np.array([True, True, False, True]))
    np.testing.assert_array_equal(colours[:3], [FREE_RGB, OCCUPIED_RGB, UNKNOWN_RGB])
    assert colours[3, 0] > 200 and colours[3, 2] < 50  # p = 0.993: nearly red


def test_vertical_slices_and_options(room):
    cs = cross_section(room, "x", 0.25)  # through the pillar
    assert cs.axis_names == ("y", "z")
    rgb, extent = cs  # unpacks like the (rgb, extent) of the interface
    assert rgb is cs.rgb and extent == cs.extent
    occupied_cols = np.nonzero(np.all(rgb == OCCUPIED_RGB, axis=-1).any(axis=0))[0]
    centres = extent[0] + (occupied_cols + 0.5) * cs.resolution
    np.testing.assert_allclose(centres, [-0.45, -0.35])
    np.testing.assert_array_equal(cs.pixel_centres()[0, 0], [0.25, -0.55, 0.55])

    fine = cross_section(room, "y", 0.0, resolution=VS / 2, extent=(-1.0, 1.0, -0.2, 0.2))
    assert fine.rgb.shape == (8, 40, 3)
    assert tuple(fine.rgb[0, 0]) == UNKNOWN_RGB  # outside the map cube
    assert tuple(fine.rgb[4, 20]) == FREE_RGB
    with pytest.raises(ValueError):
        cross_section(room, "w", 0.0)
    with pytest.raises(ValueError):
        cross_section(room, "z", 0.0, extent=(1.0, 0.0, 0.0, 1.0))


def test_unobserved_map_shows_the_whole_cube():
    empty = DenseFakeMap(np.zeros((4, 4, 4), np.float32), np.zeros((4, 4, 4), bool), 0.5, np.zeros(3))
    cs = cross_section(empty, "z", 1.0)
    assert cs.extent == pytest.approx((0.0, 2.0, 0.0, 2.0))
    assert np.all(cs.rgb == UNKNOWN_RGB)


class _LeavesOnly:
    """A map-like object without ``observed_bounds``: the default extent comes from its leaves."""

    def __init__(self, occupancy_map):
        self._map = occupancy_map
        self.voxel_size, self.origin, self.size_voxels = (occupancy_map.voxel_size, occupancy_map.origin,
                                                          occupancy_map.size_voxels)
        self.log_odds, self.observed, self.leaves = occupancy_map.log_odds, occupancy_map.observed, occupancy_map.leaves


def test_default_extent_of_a_real_map_uses_observed_bounds_and_matches_the_leaves(monkeypatch):
    _, intr, frames = sequence(3, width=80, height=60, holes=False)
    m = OccupancyMap(MapConfig(voxel_size=0.08, map_size=10.24, origin=(-5.12, -5.12, -4.0)))
    empty = cross_section(m, "z", 0.0, resolution=0.64)
    assert empty.extent == pytest.approx((-5.12, 5.12, -5.12, 5.12))  # nothing observed: the cube
    for depth, T in frames:
        m.integrate(depth, T, intr)
    from_leaves = [cross_section(_LeavesOnly(m), axis, 0.5).extent for axis in "xyz"]
    leaves = m.leaves()
    lo = m.origin + leaves.coords.min(axis=0) * m.voxel_size
    assert from_leaves[2][0] == pytest.approx(lo[0]) and from_leaves[0][3] >= lo[2] + 1.0  # a real box
    monkeypatch.setattr(OccupancyMap, "leaves", lambda *a, **k: pytest.fail("leaves() listed for the extent"))
    assert [cross_section(m, axis, 0.5).extent for axis in "xyz"] == from_leaves


def test_png_has_the_colours(room, tmp_path):
    cs = cross_section(room, "z", 0.05, resolution=VS / 4)
    path = save_cross_section_png(cs, tmp_path / "figs" / "slice.png", title="test slice")
    image = np.asarray(Image.open(path).convert("RGB"))
    assert image.shape[0] > 200 and image.shape[1] > 200
    for colour in (FREE_RGB, OCCUPIED_RGB, UNKNOWN_RGB):
        assert np.all(image == colour, axis=-1).sum() > 50, colour
    assert not list(tmp_path.glob("figs/.*.tmp"))
