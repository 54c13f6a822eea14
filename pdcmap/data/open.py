"""Open any supported RGB-D sequence by looking at what the path holds."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

from pdcmap.data.frame import Sequence
from pdcmap.data.interiornet import InteriorNetSequence, is_interiornet
from pdcmap.data.layout import LayoutSequence, is_layout
from pdcmap.data.matterport import MatterportSequence, is_matterport
from pdcmap.data.rosbag import RosbagSequence, is_rosbag
from pdcmap.data.tum import TumSequence, is_tum
from pdcmap.errors import ConfigError, DataError

# Names accepted by ``open_sequence(path, kind=...)``, in autodetection order.
KINDS = ("rosbag", "layout", "matterport", "interiornet", "tum")

#: The reader of each kind.
READERS: dict[str, Callable[..., Sequence]] = {
    "rosbag": RosbagSequence,
    "layout": LayoutSequence,
    "matterport": MatterportSequence,
    "interiornet": InteriorNetSequence,
    "tum": TumSequence,
}


def detect_kind(path: str | Path) -> str:
    """Which reader fits ``path``: one of :data:`KINDS`.

    A ROS 1 ``.bag`` file or a ROS 2 bag folder is ``'rosbag'``; a TUM-style folder with
    ``intrinsics.txt`` and ground truth (or one pose per depth frame) is ``'layout'``;
    a folder with ``undistorted_depth_images/`` (or houses holding one) is
    ``'matterport'``; one with ``depth0/data`` (or trajectories holding one) is
    ``'interiornet'``; any other folder with ``rgb.txt`` and ``depth.txt`` is ``'tum'``.

    Raises
    ------
    DataError
        If the path does not exist, may not be read, or matches no layout.
    """
    path = Path(path)
    if not path.exists():
        raise DataError(path, "sequence path does not exist")
    if not os.access(path, os.R_OK | (os.X_OK if path.is_dir() else 0)):
        raise DataError(path, f"permission denied: cannot read this {'folder' if path.is_dir() else 'file'}")
    try:
        return _detect_kind(path)
    except PermissionError as exc:  # a file or folder inside it may not be read
        raise DataError(exc.filename or path, "permission denied") from None


def _detect_kind(path: Path) -> str:
    if is_rosbag(path):
        return "rosbag"
    if path.is_file():
        raise DataError(path, "not a sequence: expected a folder or a ROS bag (.bag file / ROS 2 bag folder)")
    if is_layout(path):
        return "layout"
    if is_matterport(path):
        return "matterport"
    if is_interiornet(path):
        return "interiornet"
    if is_tum(path):
        return "tum"
    raise DataError(path, "not a recognised sequence: expected a pdcmap layout or TUM folder (rgb.txt, "
                          "depth.txt), an InteriorNet scene (depth0/data), Matterport data "
                          "(undistorted_depth_images/) or a ROS bag")


def open_sequence(path: str | Path, kind: str | None = None, **kwargs) -> Sequence:
    """Open the sequence at ``path`` with the reader that fits it.

    Parameters
    ----------
    path : str or Path
    kind : str, optional
        Force a reader (one of :data:`KINDS`) instead of autodetecting.
    **kwargs
        Passed to the reader (e.g. ``tolerance``, ``camera``, ``trajectory``,
        ``depth_topic``, ``size``).

    Returns
    -------
    Sequence
        Lazy: images are read when frames are asked for.

    Raises
    ------
    DataError
        The path is missing, may not be read, matches no layout, or its data are bad.
    ConfigError
        An option the chosen reader does not take.
    """
    kind = kind or detect_kind(path)
    if kind not in READERS:
        raise ValueError(f"unknown sequence kind {kind!r}; known: {', '.join(KINDS)}")
    cls = READERS[kind]
    try:
        return cls(path, **kwargs)
    except PermissionError as exc:  # the readers name the files they read; this is for the rest
        raise DataError(exc.filename or path, "permission denied") from None
    except TypeError as exc:
        # An option another reader takes (e.g. camera= for a ROS bag): say so plainly.
        if "unexpected keyword argument" in str(exc):
            option = str(exc).split("argument", 1)[1].strip()
            raise ConfigError(f"{path}: the {kind} reader does not take the option {option}") from None
        raise
