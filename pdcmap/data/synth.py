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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
from tqdm import tqdm

from pdcmap import __version__
from pdcmap.config import to_dict
from pdcmap.data.degrade import DegradationConfig, degrade_depth, degrade_rgb
from pdcmap.data.frame import Frame, Intrinsics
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


def _seed_sequence(family: str, seed: int, stream: int, *extra: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([int(seed), SCENE_FAMILIES.index(family), stream, *extra])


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
                        config: SynthConfig | None = None) -> Trajectory:
    """The camera walk of sequence ``(family, seed)`` (independent of rendering settings)."""
    cfg = config or SynthConfig()
    rng = np.random.default_rng(_seed_sequence(family, seed, _STREAM_TRAJECTORY))
    return plan_trajectory(scene, n_frames, cfg.fps, rng, cfg.trajectory, start_time=cfg.start_time)


def generate_sequence(family: str, seed: int, n_frames: int,
                      config: SynthConfig | None = None) -> tuple[Scene, Iterator[Frame]]:
    """A synthetic sequence: the scene and a lazy iterator over its frames.

    Parameters
    ----------
    family : str
        One of :data:`pdcmap.data.scenes.SCENE_FAMILIES`.
    seed : int
    n_frames : int
    config : SynthConfig, optional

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
    scene, traj = _prepare(family, seed, n_frames, cfg)
    return scene, _frames(scene, traj, family, seed, cfg)


def _prepare(family: str, seed: int, n_frames: int, cfg: SynthConfig) -> tuple[Scene, Trajectory]:
    if family not in SCENE_FAMILIES:
        raise ValueError(f"unknown scene family {family!r}; choose one of {', '.join(SCENE_FAMILIES)}")
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    scene = make_scene(family, seed, cfg.scene)
    return scene, generate_trajectory(scene, family, seed, n_frames, cfg)


def _frames(scene: Scene, traj: Trajectory, family: str, seed: int, cfg: SynthConfig) -> Iterator[Frame]:
    renderer = Renderer(scene, cfg.render)
    intr = cfg.intrinsics
    for k in range(len(traj.poses)):
        rng = np.random.default_rng(_seed_sequence(family, seed, _STREAM_FRAME, k))
        yield render_frame(renderer, traj.poses[k], intr, rng, cfg.degradation,
                           timestamp=float(traj.timestamps[k]), index=k)


def sequence_meta(scene: Scene, family: str, seed: int, n_frames: int, config: SynthConfig,
                  trajectory: Trajectory | None = None) -> dict:
    """The ``meta.yaml`` content of a synthetic sequence."""
    meta = {
        "generator": "pdcmap.synth",
        "pdcmap_version": __version__,
        "family": family,
        "seed": int(seed),
        "frames": int(n_frames),
        "config": to_dict(config),
        "scene": scene.summary(),
    }
    if trajectory is not None:
        meta["trajectory"] = {"mode": trajectory.mode, "height": round(trajectory.height, 4),
                              "length_m": round(trajectory.length, 4)}
    return meta


def write_synthetic_sequence(out_dir: str | Path, family: str, seed: int, n_frames: int,
                             config: SynthConfig | None = None, progress: bool = True,
                             overwrite: bool = False) -> Path:
    """Generate a sequence and write it in the pdcmap folder layout.

    Writes the frames (raw and ground-truth images), ``scene.ply`` and ``meta.yaml``;
    the index files are written last, so an interrupted run never leaves a folder that
    reads as a complete sequence.

    Parameters
    ----------
    out_dir : str or Path
    family, seed, n_frames, config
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
    scene, traj = _prepare(family, seed, n_frames, cfg)
    frames = _frames(scene, traj, family, seed, cfg)
    out_dir = Path(out_dir)
    writer = LayoutWriter(out_dir, cfg.intrinsics, depth_scale=cfg.depth_scale, overwrite=overwrite)
    writer.write_scene_mesh(scene.vertices, scene.faces)
    writer.write_meta(sequence_meta(scene, family, seed, n_frames, cfg, traj))
    iterator = frames
    if progress:
        iterator = tqdm(frames, total=n_frames, desc=f"synth {family}/{seed}", unit="frame")
    for frame in iterator:
        writer.write(frame)
    writer.close()
    return out_dir
