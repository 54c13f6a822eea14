"""Synthetic RGB-D sequences with ground truth: scene + trajectory + rendering + sensor model.

:func:`generate_sequence` yields :class:`~pdcmap.data.frame.Frame` objects carrying the
degraded sensor depth and the ground truth (depth, normals, occlusion boundaries,
materials, hole causes); :func:`write_synthetic_sequence` stores them in the pdcmap
folder layout (depth scale 2000, so the far walls of 15 m rooms are not clipped)
together with the true scene mesh (``scene.ply``) and the generator settings
(``meta.yaml``).

Randomness: one seed drives everything, split into independent streams for the scene,
the trajectory and each frame's sensor noise, so frame ``k`` is the same whether or not
earlier frames were generated, and changing the degradation settings leaves scene and
trajectory untouched.

Scene styles: where the scene and the camera path come from is a *style*
(:class:`SceneStyle`): ``training`` (the default, :class:`TrainingStyle`:
:mod:`pdcmap.data.scenes` + :mod:`pdcmap.data.trajectory`, the generator the completion
network is trained on, also used for its test split, the end-to-end sequences and the
demo) or ``heldout`` (:class:`pdcmap.data.heldout.HeldoutStyle`, built by other rules,
for measuring generalisation only). The renderer, the sensor model and the writer are
the same for every style. ``meta.yaml`` of a non-default style names it (``style``);
the training style's files are exactly what they were before styles existed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Protocol

import numpy as np
from tqdm import tqdm

from pdcmap import __version__
from pdcmap.config import to_dict
from pdcmap.data.degrade import DegradationConfig, degrade_depth, degrade_rgb
from pdcmap.data.frame import Frame, Intrinsics
from pdcmap.data.heldout import HeldoutStyle
from pdcmap.data.layout import LayoutWriter
from pdcmap.data.render import RenderConfig, Renderer
from pdcmap.data.scenes import SCENE_FAMILIES, Scene, SceneConfig, make_scene
from pdcmap.data.trajectory import Trajectory, TrajectoryConfig, plan_trajectory

SYNTH_DEPTH_SCALE = 2000.0

# Stream ids of the seed sequence (do not renumber: they fix what a seed produces).
_STREAM_TRAJECTORY = 1
_STREAM_FRAME = 2


def default_intrinsics(width: int = 640, height: int = 480) -> Intrinsics:
    """The synthetic Kinect-like camera (fx = fy = 525 at 640x480), resampled to ``width`` x ``height``."""
    base = Intrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
    return base if (width, height) == (640, 480) else base.scaled(width, height)


@dataclass
class SynthConfig:
    """Settings of a synthetic sequence.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    fps : float
        Frame rate in Hz.
    start_time : float
        Timestamp of the first frame in seconds.
    depth_scale : float
        Depth PNG units per metre when written.
    degradation, scene, trajectory, render
        Settings of the sensor model, scene generator, camera walk and renderer.
    """

    width: int = 640
    height: int = 480
    fps: float = 30.0
    start_time: float = 0.0
    depth_scale: float = SYNTH_DEPTH_SCALE
    degradation: DegradationConfig = field(default_factory=DegradationConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    render: RenderConfig = field(default_factory=RenderConfig)

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise ValueError(f"image size must be at least 8x8, got {self.width}x{self.height}")
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")

    @property
    def intrinsics(self) -> Intrinsics:
        return default_intrinsics(self.width, self.height)


class SceneStyle(Protocol):
    """Where a synthetic sequence's scene and camera path come from.

    Attributes
    ----------
    name : str
        Recorded in ``meta.yaml`` (except for the default, ``training``).
    families : tuple of str
        The scene families it can build.
    modes : tuple of str
        Its trajectory modes (``auto`` first; how one is chosen is the style's own
        setting: ``SynthConfig.trajectory.mode`` for the training style,
        ``HeldoutStyle.with_mode`` for the held-out one).
    """

    name: str
    families: tuple[str, ...]
    modes: tuple[str, ...]

    def seed_entropy(self, family: str, seed: int) -> list[int]:
        """Leading words of every seed sequence of ``(family, seed)`` (streams follow)."""

    def make_scene(self, family: str, seed: int, config: SynthConfig) -> Scene:
        """The seeded scene."""

    def plan_trajectory(self, scene: Scene, n_frames: int, rng: np.random.Generator,
                        config: SynthConfig) -> Trajectory:
        """The camera path, drawn from ``rng`` (the trajectory stream)."""

    def make_renderer(self, scene: Scene, config: SynthConfig) -> Renderer:
        """The renderer of the scene."""

    def meta_config(self, config: SynthConfig) -> dict:
        """The ``config`` entry of ``meta.yaml``."""


class TrainingStyle:
    """The training generator (:mod:`pdcmap.data.scenes` + :mod:`pdcmap.data.trajectory`), the default.

    Its scene and trajectory settings are ``SynthConfig.scene`` and ``SynthConfig.trajectory``.
    """

    name = "training"
    families = SCENE_FAMILIES
    modes = ("auto", "robot", "handheld")

    def seed_entropy(self, family: str, seed: int) -> list[int]:
        return [int(seed), SCENE_FAMILIES.index(family)]

    def make_scene(self, family: str, seed: int, config: SynthConfig) -> Scene:
        return make_scene(family, seed, config.scene)

    def plan_trajectory(self, scene: Scene, n_frames: int, rng: np.random.Generator,
                        config: SynthConfig) -> Trajectory:
        return plan_trajectory(scene, n_frames, config.fps, rng, config.trajectory, start_time=config.start_time)

    def make_renderer(self, scene: Scene, config: SynthConfig) -> Renderer:
        return Renderer(scene, config.render)

    def meta_config(self, config: SynthConfig) -> dict:
        return to_dict(config)


#: The scene styles by name; ``training`` is the default.
STYLES: dict[str, SceneStyle] = {"training": TrainingStyle(), "heldout": HeldoutStyle()}
DEFAULT_STYLE = "training"


def get_style(style: str | SceneStyle | None) -> SceneStyle:
    """A style from its name (None: the default), or the style object itself."""
    if style is None:
        return STYLES[DEFAULT_STYLE]
    if isinstance(style, str):
        if style not in STYLES:
            raise ValueError(f"unknown scene style {style!r}; choose one of {', '.join(STYLES)}")
        return STYLES[style]
    return style


def _seed_sequence(family: str, seed: int, stream: int, *extra: int,
                   style: str | SceneStyle | None = None) -> np.random.SeedSequence:
    return np.random.SeedSequence([*get_style(style).seed_entropy(family, seed), stream, *extra])


def render_frame(renderer: Renderer, T_WC: np.ndarray, intrinsics: Intrinsics, rng: np.random.Generator,
                 config: DegradationConfig, timestamp: float = 0.0, index: int = 0) -> Frame:
    """Render one pose and degrade it into a frame with ground truth.

    Parameters
    ----------
    renderer : Renderer
    T_WC : ndarray, (4, 4)
    intrinsics : Intrinsics
    rng : numpy.random.Generator
        Sensor-noise stream of this frame.
    config : DegradationConfig
    timestamp : float
    index : int

    Returns
    -------
    Frame
        ``depth`` is the degraded sensor depth; ``depth_gt``, ``normals_gt``,
        ``boundary_gt``, ``material`` and ``hole_cause`` the ground truth.
    """
    out = renderer.render(T_WC, intrinsics)
    flags = renderer.scene.material_flags()
    shadow = None
    if config.enabled and config.projector_shadows:
        # The surface the sensor measures: behind see-through glass, else the first hit.
        transparent = flags[np.maximum(out.material, 0), 2] & (out.material >= 0)
        surf = np.where(transparent & (out.depth_behind > 0), out.depth_behind, out.depth)
        shadow = renderer.projector_shadow(T_WC, intrinsics, surf, offset=(config.baseline_m, 0.0, 0.0))
    depth, cause = degrade_depth(out.depth, out.normals, out.material, flags, intrinsics, rng, config,
                                 boundary=out.boundary, depth_behind=out.depth_behind, shadow=shadow,
                                 cos_incidence=out.cos_incidence)
    rgb = degrade_rgb(out.rgb, rng, config)
    return Frame(
        rgb=rgb,
        depth=depth,
        T_WC=np.asarray(T_WC, dtype=np.float64),
        timestamp=float(timestamp),
        intrinsics=intrinsics,
        depth_gt=out.depth,
        normals_gt=out.normals,
        boundary_gt=out.boundary,
        material=out.material,
        hole_cause=cause,
        index=int(index),
    )


def generate_trajectory(scene: Scene, family: str, seed: int, n_frames: int,
                        config: SynthConfig | None = None, style: str | SceneStyle | None = None) -> Trajectory:
    """The camera walk of sequence ``(family, seed)`` (independent of rendering settings)."""
    cfg = config or SynthConfig()
    st = get_style(style)
    rng = np.random.default_rng(_seed_sequence(family, seed, _STREAM_TRAJECTORY, style=st))
    return st.plan_trajectory(scene, n_frames, rng, cfg)


def generate_sequence(family: str, seed: int, n_frames: int, config: SynthConfig | None = None,
                      style: str | SceneStyle | None = None) -> tuple[Scene, Iterator[Frame]]:
    """A synthetic sequence: the scene and a lazy iterator over its frames.

    Parameters
    ----------
    family : str
        One of the style's families (:data:`pdcmap.data.scenes.SCENE_FAMILIES` for
        the default style).
    seed : int
    n_frames : int
    config : SynthConfig, optional
    style : str or SceneStyle, optional
        ``"training"`` (default) or ``"heldout"``, or a style object (e.g.
        ``HeldoutStyle(HeldoutConfig(...))`` with other settings).

    Returns
    -------
    scene : Scene
    frames : iterator of Frame
        Rendered on demand, in order.

    Raises
    ------
    ValueError
        Unknown family, ``n_frames < 1``, or a scene without free space.
    """
    cfg = config or SynthConfig()
    st = get_style(style)
    scene, traj = _prepare(family, seed, n_frames, cfg, st)
    return scene, _frames(scene, traj, family, seed, cfg, st)


def _prepare(family: str, seed: int, n_frames: int, cfg: SynthConfig,
             style: str | SceneStyle | None = None) -> tuple[Scene, Trajectory]:
    st = get_style(style)
    if family not in st.families:
        raise ValueError(f"unknown scene family {family!r} of the {st.name} style; "
                         f"choose one of {', '.join(st.families)}")
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    scene = st.make_scene(family, seed, cfg)
    return scene, generate_trajectory(scene, family, seed, n_frames, cfg, st)


def _frames(scene: Scene, traj: Trajectory, family: str, seed: int, cfg: SynthConfig,
            style: str | SceneStyle | None = None) -> Iterator[Frame]:
    st = get_style(style)
    renderer = st.make_renderer(scene, cfg)
    intr = cfg.intrinsics
    for k in range(len(traj.poses)):
        rng = np.random.default_rng(_seed_sequence(family, seed, _STREAM_FRAME, k, style=st))
        yield render_frame(renderer, traj.poses[k], intr, rng, cfg.degradation,
                           timestamp=float(traj.timestamps[k]), index=k)


def sequence_meta(scene: Scene, family: str, seed: int, n_frames: int, config: SynthConfig,
                  trajectory: Trajectory | None = None, style: str | SceneStyle | None = None) -> dict:
    """The ``meta.yaml`` content of a synthetic sequence (``style`` only for a non-default style)."""
    st = get_style(style)
    meta = {"generator": "pdcmap.synth"}
    if st.name != DEFAULT_STYLE:
        meta["style"] = st.name
    meta.update({
        "pdcmap_version": __version__,
        "family": family,
        "seed": int(seed),
        "frames": int(n_frames),
        "config": st.meta_config(config),
        "scene": scene.summary(),
    })
    if trajectory is not None:
        meta["trajectory"] = {"mode": trajectory.mode, "height": round(trajectory.height, 4),
                              "length_m": round(trajectory.length, 4)}
    return meta


def write_synthetic_sequence(out_dir: str | Path, family: str, seed: int, n_frames: int,
                             config: SynthConfig | None = None, progress: bool = True,
                             overwrite: bool = False, style: str | SceneStyle | None = None) -> Path:
    """Generate a sequence and write it in the pdcmap folder layout.

    Writes the frames (raw and ground-truth images), ``scene.ply`` and ``meta.yaml``;
    the index files are written last, so an interrupted run never leaves a folder that
    reads as a complete sequence.

    Parameters
    ----------
    out_dir : str or Path
    family, seed, n_frames, config, style
        As for :func:`generate_sequence`.
    progress : bool
        Show a tqdm progress bar.
    overwrite : bool
        Replace a sequence already in ``out_dir``.

    Returns
    -------
    Path
        ``out_dir``.
    """
    cfg = config or SynthConfig()
    st = get_style(style)
    scene, traj = _prepare(family, seed, n_frames, cfg, st)
    frames = _frames(scene, traj, family, seed, cfg, st)
    out_dir = Path(out_dir)
    writer = LayoutWriter(out_dir, cfg.intrinsics, depth_scale=cfg.depth_scale, overwrite=overwrite)
    writer.write_scene_mesh(scene.vertices, scene.faces)
    writer.write_meta(sequence_meta(scene, family, seed, n_frames, cfg, traj, st))
    iterator = frames
    if progress:
        label = family if st.name == DEFAULT_STYLE else f"{st.name}/{family}"
        iterator = tqdm(frames, total=n_frames, desc=f"synth {label}/{seed}", unit="frame")
    for frame in iterator:
        writer.write(frame)
    writer.close()
    return out_dir
