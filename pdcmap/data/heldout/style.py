"""The held-out style as :func:`pdcmap.data.synth.write_synthetic_sequence` uses it.

:class:`HeldoutStyle` bundles the style's scene generator, camera planner and renderer
(the shared :class:`~pdcmap.data.render.Renderer` with the style's own textures) behind
the small interface a synthetic sequence needs (see :class:`pdcmap.data.synth.SceneStyle`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pdcmap.config import to_dict
from pdcmap.data.heldout.builder import HeldoutScene
from pdcmap.data.heldout.families import (
    HELDOUT_FAMILIES,
    HELDOUT_STYLE_KEY,
    HeldoutSceneConfig,
    make_heldout_scene,
)
from pdcmap.data.heldout.materials import renderer_textures
from pdcmap.data.heldout.trajectory import HELDOUT_MODES, HeldoutTrajectoryConfig, plan_heldout_trajectory
from pdcmap.data.render import RenderConfig, Renderer
from pdcmap.data.trajectory import Trajectory


class HeldoutRenderer(Renderer):
    """The shared renderer, shading with the held-out style's own textures.

    Parameters
    ----------
    scene : HeldoutScene
        Every material a :class:`~pdcmap.data.heldout.materials.HeldoutMaterial`.
    config : RenderConfig, optional
    """

    def __init__(self, scene: HeldoutScene, config: RenderConfig | None = None):
        super().__init__(scene, config)
        if scene.materials:
            self.textures, self.tile_m = renderer_textures(scene.materials)


@dataclass
class HeldoutConfig:
    """Settings of the held-out style: its scene generator and its camera planner."""

    scene: HeldoutSceneConfig = field(default_factory=HeldoutSceneConfig)
    trajectory: HeldoutTrajectoryConfig = field(default_factory=HeldoutTrajectoryConfig)


class HeldoutStyle:
    """The held-out scene style (for measuring only: never train or select models on it).

    Parameters
    ----------
    config : HeldoutConfig, optional
    """

    name = "heldout"
    families = HELDOUT_FAMILIES
    modes = ("auto",) + HELDOUT_MODES

    def __init__(self, config: HeldoutConfig | None = None):
        self.config = config or HeldoutConfig()

    def seed_entropy(self, family: str, seed: int) -> list[int]:
        """The leading words of every seed sequence of ``(family, seed)``."""
        return [int(seed), HELDOUT_STYLE_KEY, HELDOUT_FAMILIES.index(family)]

    def make_scene(self, family: str, seed: int, synth_config) -> HeldoutScene:
        return make_heldout_scene(family, seed, self.config.scene)

    def plan_trajectory(self, scene: HeldoutScene, n_frames: int, rng: np.random.Generator,
                        synth_config) -> Trajectory:
        return plan_heldout_trajectory(scene, n_frames, synth_config.fps, rng, self.config.trajectory,
                                       start_time=synth_config.start_time)

    def make_renderer(self, scene: HeldoutScene, synth_config) -> Renderer:
        return HeldoutRenderer(scene, synth_config.render)

    def with_mode(self, mode: str) -> "HeldoutStyle":
        """The same style with another trajectory mode."""
        if mode not in self.modes:
            raise ValueError(f"the heldout style's trajectory modes are {', '.join(self.modes)}, got {mode!r}")
        cfg = HeldoutConfig(self.config.scene, HeldoutTrajectoryConfig(**{**to_dict(self.config.trajectory),
                                                                           "mode": mode}))
        return HeldoutStyle(cfg)

    def meta_config(self, synth_config) -> dict:
        """The settings ``meta.yaml`` records: the synthetic sequence's (without the
        training generator's scene and trajectory settings, unused here) and the style's."""
        d = to_dict(synth_config)
        d.pop("scene", None)
        d.pop("trajectory", None)
        d["heldout"] = to_dict(self.config)
        return d
