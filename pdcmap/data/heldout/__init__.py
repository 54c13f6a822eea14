"""A second, independent synthetic scene style, for measuring generalisation only.

Every other synthetic frame of pdcmap (training, validation and test splits, the
end-to-end sequences, the demo) comes from one generator, :mod:`pdcmap.data.scenes`
with :mod:`pdcmap.data.trajectory`, and the completion network is trained on it, so
scores measured on it flatter the network. This package builds scenes, materials and
camera paths by *other rules*, so that a score on its frames says how the network does
on indoor data it never saw the like of. **Never use it for training or for model
selection** (choosing checkpoints, hyper-parameters or thresholds): it is held out.

What it shares with the training generator is only what is not a scene rule: the data
types (:class:`~pdcmap.data.scenes.Scene`, ``Material``, ``Light``, ``Obstacle``) and
the mesh accumulator, the renderer (:class:`~pdcmap.data.render.Renderer`, fed the
style's own textures), the sensor model (:mod:`pdcmap.data.degrade`: the same camera),
and the frame writer (:mod:`pdcmap.data.layout` through :mod:`pdcmap.data.synth`).

What differs:

Geometry (:mod:`~pdcmap.data.heldout.families`, :mod:`~pdcmap.data.heldout.geometry`)
    Rooms are general polygons, not axis-aligned boxes: walls at arbitrary angles,
    corners that are not 90 degrees, concave L, T and U plans, 12-25 m corridors that
    bend by 20-60 degrees, halls up to 26 m across. Ceilings are sloped (shed), gabled,
    barrel-vaulted or stepped, 2.5-10 m high. Columns, a mezzanine with a balustrade,
    platforms with steps, skylights, windows onto a street canyon (not the training
    backdrop ring). Furniture from other primitives and proportions (round pedestal
    tables, stools, slab benches, stacked crates, tanks, drums, pallet racks,
    partitions, cone-shaped plants, plinths, vitrines, polygonal counters).
Materials (:mod:`~pdcmap.data.heldout.materials`, :mod:`~pdcmap.data.heldout.textures`)
    Its own textures (terrazzo, hexagon tiles, basket-weave parquet, board-formed
    concrete, corrugated sheet, slats, ceiling grids, carpet tiles, speckle, ...), its
    own colour statistics (HSV draws: bold accent walls, dark greys, darker floors),
    its own gamma, and its own share of sensor-hostile surfaces: dark floors (25 %,
    50 % in galleries), lacquered panels, stainless steel, tinted glass screens,
    balustrades, vitrines, meeting boxes and windows.
Lighting (:mod:`~pdcmap.data.heldout.builder`)
    One colour temperature per scene (2700-6500 K), family-specific fittings (pendants
    with shades, high-bay lamps, panels, strips, track spots) on a rotated, jittered
    triangular lattice, intensities 0.35-3.5, a daylight lamp at each window, coloured
    accent lights.
Trajectories (:mod:`~pdcmap.data.heldout.trajectory`)
    A ground rover (0.25-0.6 m) on straight legs turning in place, slow orbits around
    landmarks (0.9-1.7 m), scanning walks with stops that pan and tilt (1.1-1.8 m).

Use it through :mod:`pdcmap.data.synth` (``style="heldout"``) or the command line::

    pdcmap synth --style heldout --scene atrium --seed 0 --frames 300 --size 320x240 --out SEQ

Families: :data:`HELDOUT_FAMILIES` (``atrium``, ``gallery``, ``corridor``,
``workshop``, ``open_office``, ``loft``); each is seeded and deterministic.
"""

from pdcmap.data.heldout.builder import HeldoutScene
from pdcmap.data.heldout.families import (
    HELDOUT_FAMILIES,
    HELDOUT_LARGE_FAMILIES,
    HeldoutSceneConfig,
    heldout_seed_sequence,
    make_heldout_scene,
)
from pdcmap.data.heldout.materials import HeldoutMaterial, HeldoutPalette
from pdcmap.data.heldout.style import HeldoutConfig, HeldoutRenderer, HeldoutStyle
from pdcmap.data.heldout.trajectory import (
    HELDOUT_MODES,
    HeldoutTrajectoryConfig,
    free_raster,
    plan_heldout_trajectory,
)

__all__ = [
    "HELDOUT_FAMILIES", "HELDOUT_LARGE_FAMILIES", "HELDOUT_MODES",
    "HeldoutScene", "HeldoutSceneConfig", "HeldoutTrajectoryConfig", "HeldoutConfig",
    "HeldoutMaterial", "HeldoutPalette", "HeldoutRenderer", "HeldoutStyle",
    "make_heldout_scene", "plan_heldout_trajectory", "free_raster", "heldout_seed_sequence",
]
