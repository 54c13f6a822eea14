"""Tiny layout folders for the map/evaluate/discover/view command tests."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "evaluation"))

from _eval_scene import room_mesh, room_sequence  # noqa: E402

from pdcmap.data.frame import InMemorySequence  # noqa: E402
from pdcmap.data.layout import LayoutWriter  # noqa: E402

# Map options for the 5 x 3 m test room: 10 cm voxels in a 6.4 m cube.
MAP_ARGS = ["--voxel-size", "0.1", "--map-size", "6.4", "--no-progress"]


def write_room_layout(path: Path, n_frames: int = 6, ground_truth: bool = True) -> Path:
    seq = room_sequence(n_frames)
    frames = [seq[i] if ground_truth else replace(seq[i], depth_gt=None) for i in range(len(seq))]
    with LayoutWriter(path, seq.intrinsics, depth_scale=2000.0) as writer:
        for f in frames:
            writer.write(f)
        if ground_truth:
            writer.write_scene_mesh(*room_mesh())
    return path


def in_memory(path: Path) -> InMemorySequence:
    from pdcmap.data.layout import read_layout

    seq = read_layout(path)
    return InMemorySequence([seq[i] for i in range(len(seq))])
