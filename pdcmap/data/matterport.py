"""Matterport3D as distributed for depth completion (Zhang & Funkhouser 2018).

One folder per house (an 11-character id) holds

- ``undistorted_color_images/[resize_]<uuid>_i<cam>_<yaw>.jpg`` — colour,
- ``undistorted_depth_images/[resize_]<uuid>_d<cam>_<yaw>.png`` — raw sensor depth,
- ``render_depth/[resize_]<uuid>_d<cam>_<yaw>_mesh_depth.png`` — depth rendered from the
  reconstructed mesh (the completion ground truth),

both depths 16-bit PNG in units of 0.25 mm (metres = value / 4000); the distribution
used by Huang et al. (2019) is resized to 320x256. Optionally
``undistorted_camera_parameters/<house>.conf`` gives per-image intrinsics (for the
1280x1024 originals; scaled here to the stored size) and camera-to-world poses of a
canonical camera looking down -z with y up, converted here to OpenCV axes. Without it
the nominal Matterport intrinsics are used (with a warning) and poses are identity
(``seq.has_poses`` is ``False``): the views are single images, not a trajectory.

Frames come in file-name order with ``timestamp = index``; ``depth`` is the raw depth
and ``depth_gt`` the rendered depth.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pdcmap.data.frame import Frame, Intrinsics, Sequence, path_name
from pdcmap.data.imageio import DataWarning, SaturatedDepthWarner, check_depth_scale, read_depth_png, read_rgb
from pdcmap.errors import DataError
from pdcmap.io_utils import read_text

MATTERPORT_DEPTH_SCALE = 4000.0
MATTERPORT_FULL_SIZE = (1280, 1024)  # width, height of the undistorted originals
# Nominal intrinsics of the undistorted Matterport images (1280x1024) when no .conf is given.
MATTERPORT_NOMINAL_INTRINSICS = Intrinsics(1075.0, 1075.0, 629.5, 511.5, 1280, 1024)
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])

DEPTH_DIR, COLOR_DIR, RENDER_DIR = "undistorted_depth_images", "undistorted_color_images", "render_depth"
CONF_DIR = "undistorted_camera_parameters"
_NAME = re.compile(r"^(?P<prefix>(?:resize_)*)(?P<uuid>[0-9A-Za-z]+)_d(?P<cam>\d+)_(?P<yaw>\d+)$")


def _is_house(path: Path) -> bool:
    return (path / DEPTH_DIR).is_dir()


def is_matterport(path: str | Path) -> bool:
    """Whether ``path`` is a Matterport house folder or a folder of house folders."""
    path = Path(path)
    if not path.is_dir():
        return False
    if _is_house(path):
        return True
    try:
        return any(_is_house(p) for p in path.iterdir() if p.is_dir())
    except OSError:
        return False


def read_conf(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Parse a Matterport ``.conf`` file.

    Returns
    -------
    dict
        Depth file name (as in the file) -> ``(K (3, 3), T_WC (4, 4))`` with ``T_WC`` in
        OpenCV camera axes.
    """
    path = Path(path)
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    K = None
    for lineno, line in enumerate(read_text(path, "camera parameter file").splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        try:
            if fields[0] == "intrinsics_matrix":
                K = np.array([float(x) for x in fields[1:10]]).reshape(3, 3)
            elif fields[0] == "scan":
                if K is None:
                    raise DataError(path, f"line {lineno}: 'scan' before any 'intrinsics_matrix'")
                T = np.array([float(x) for x in fields[3:19]]).reshape(4, 4)
                if not np.all(np.isfinite(T)):
                    raise DataError(path, f"line {lineno}: camera-to-world matrix is not finite")
                out[fields[1]] = (K.copy(), T @ GL_TO_CV)
        except ValueError:
            raise DataError(path, f"line {lineno}: not a number in {line.strip()!r}") from None
    return out


@dataclass
class _View:
    house: str
    depth: Path
    color: Path
    render: Path | None
    key: str  # depth name without the resize_ prefix, as in the .conf file


class MatterportSequence(Sequence):
    """Matterport3D depth-completion views (see the module docstring).

    Parameters
    ----------
    path : str or Path
        A house folder or a folder of house folders.
    houses : sequence of str, optional
        Restrict to these houses (folder of houses only).
    size : (W, H), optional
        Resize every image to this size (colour by area averaging, depth by nearest
        neighbour, intrinsics scaled); default: as stored.
    """

    timestamps_are_indices = True  # single views, not a timed trajectory

    def __init__(self, path: str | Path, houses=None, size: tuple[int, int] | None = None):
        self.path = Path(path)
        if not self.path.is_dir():
            raise DataError(self.path, "Matterport folder does not exist")
        self.name = path_name(self.path)
        self.depth_scale = MATTERPORT_DEPTH_SCALE
        self.size = None if size is None else (int(size[0]), int(size[1]))
        self.skipped_no_pose = 0
        house_dirs = [self.path] if _is_house(self.path) else sorted(
            p for p in self.path.iterdir() if p.is_dir() and _is_house(p))
        if houses is not None:
            wanted = set(houses)
            house_dirs = [h for h in house_dirs if h.name in wanted]
        if not house_dirs:
            raise DataError(self.path, f"no Matterport house folder (with {DEPTH_DIR}/) found")
        self._views: list[_View] = []
        self._conf: dict[str, dict] = {}
        for house in house_dirs:
            conf = house / CONF_DIR / f"{house.name}.conf"
            self._conf[house.name] = read_conf(conf) if conf.is_file() else {}
            self._views.extend(self._house_views(house))
        if not self._views:
            raise DataError(self.path, f"no depth images in {DEPTH_DIR}/")
        self.has_poses = all(v.key in self._conf[v.house] for v in self._views)
        if not any(self._conf.values()):
            warnings.warn(f"{self.path}: no {CONF_DIR}/<house>.conf; using nominal Matterport intrinsics "
                          "and identity poses", DataWarning, stacklevel=2)
        self._scale_checked = False
        #: Counts (and warns once about) saturated depth pixels of this sequence.
        self.saturation = SaturatedDepthWarner()
        self._stored_shape: tuple[int, int] | None = None

    def _house_views(self, house: Path) -> list[_View]:
        views = []
        for depth in sorted((house / DEPTH_DIR).glob("*.png")):
            m = _NAME.match(depth.stem)
            if m is None:
                raise DataError(depth, "unexpected file name (expected [resize_]<uuid>_d<cam>_<yaw>.png)")
            color_stem = f"{m['prefix']}{m['uuid']}_i{m['cam']}_{m['yaw']}"
            color = next((house / COLOR_DIR / f"{color_stem}{ext}" for ext in (".jpg", ".png")
                          if (house / COLOR_DIR / f"{color_stem}{ext}").is_file()), None)
            if color is None:
                raise DataError(house / COLOR_DIR / f"{color_stem}.jpg",
                                f"colour image of depth image {depth.name} does not exist")
            render = house / RENDER_DIR / f"{depth.stem}_mesh_depth.png"
            key = f"{m['uuid']}_d{m['cam']}_{m['yaw']}.png"
            views.append(_View(house.name, depth, color, render if render.is_file() else None, key))
        return views

    # ------------------------------------------------------------------- metadata
    def _shape(self) -> tuple[int, int]:
        if self.size is not None:
            return (self.size[1], self.size[0])
        if self._stored_shape is None:
            self._stored_shape = read_rgb(self._views[0].color).shape[:2]
        return self._stored_shape

    def _view_intrinsics(self, view: _View) -> Intrinsics:
        h, w = self._shape()
        entry = self._conf[view.house].get(view.key)
        if entry is None:
            base = MATTERPORT_NOMINAL_INTRINSICS
        else:
            K = entry[0]
            base = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], *MATTERPORT_FULL_SIZE)
        return base.scaled(w, h)

    @property
    def intrinsics(self) -> Intrinsics:
        """Intrinsics of the first view (Matterport's three cameras differ slightly;
        every frame carries its own)."""
        return self._view_intrinsics(self._views[0])

    @property
    def has_ground_truth(self) -> bool:
        return any(v.render is not None for v in self._views)

    def __len__(self) -> int:
        return len(self._views)

    @property
    def timestamps(self) -> np.ndarray:
        return np.arange(len(self._views), dtype=np.float64)

    def _pose(self, view: _View) -> np.ndarray:
        entry = self._conf[view.house].get(view.key)
        return np.eye(4) if entry is None else entry[1].copy()

    @property
    def poses(self) -> np.ndarray:
        return np.stack([self._pose(v) for v in self._views])

    # ---------------------------------------------------------------------- frames
    def _resize(self, image: np.ndarray, nearest: bool) -> np.ndarray:
        if self.size is None or (image.shape[1], image.shape[0]) == self.size:
            return image
        return cv2.resize(image, self.size, interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)

    def load(self, index: int) -> Frame:
        view = self._views[index]
        depth = read_depth_png(view.depth, self.depth_scale, saturation=self.saturation)
        rgb = read_rgb(view.color)
        if rgb.shape[:2] != depth.shape:
            raise DataError(view.color, f"colour image is {rgb.shape[1]}x{rgb.shape[0]} pixels but its depth "
                                        f"image {view.depth.name} is {depth.shape[1]}x{depth.shape[0]}")
        depth_gt = None
        if view.render is not None:
            depth_gt = read_depth_png(view.render, self.depth_scale, saturation=self.saturation)
            if depth_gt.shape != depth.shape:
                raise DataError(view.render, f"rendered depth is {depth_gt.shape[1]}x{depth_gt.shape[0]} but "
                                             f"the raw depth is {depth.shape[1]}x{depth.shape[0]}")
        if self.size is None and depth.shape != self._shape():
            raise DataError(view.depth, f"image is {depth.shape[1]}x{depth.shape[0]} but the other views are "
                                        f"{self._shape()[1]}x{self._shape()[0]}; pass size=(W, H) to resize")
        if not self._scale_checked and np.any(depth > 0):  # (checked once, on the first frame with depth)
            self._scale_checked = True
            check_depth_scale(depth, view.depth, self.depth_scale)
        rgb, depth = self._resize(rgb, False), self._resize(depth, True)
        if depth_gt is not None:
            depth_gt = self._resize(depth_gt, True)
        frame = Frame(rgb=rgb, depth=depth, T_WC=self._pose(view), timestamp=float(index),
                      intrinsics=self._view_intrinsics(view), depth_gt=depth_gt, index=index)
        frame.extras.update(house=view.house, view=view.key[:-4], depth_path=str(view.depth))
        return frame


def read_matterport(path: str | Path, **kwargs) -> MatterportSequence:
    """Open Matterport3D depth-completion data (see :class:`MatterportSequence`)."""
    return MatterportSequence(path, **kwargs)
