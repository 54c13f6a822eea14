"""What limits the ``geometry`` completion: its hole normals, or its occlusion boundaries? (issue 12)

Runs :class:`pdcmap.completion.geometric.GeometryCompletion` as it is, and with parts of
the synthetic ground truth in place of its own estimates (oracles, for design only):

- ``true normals``: the ground-truth normals on the hole pixels (the method's own
  elsewhere), through :meth:`~GeometryCompletion.hole_normals`;
- ``true boundaries``: the ground-truth occlusion boundaries (dilated by a pixel) as
  low-weight pixels of the solve, beside its own depth-jump weights, through
  :meth:`~GeometryCompletion.solve_weight`;
- both, and both without the room-plane priors (``prior_weight=0``);

and the nearest-valid fill. Hole RMSE in metres with the ratio to the nearest fill, range
holes and other holes apart, pooled over the given sequences. Usage::

    python benchmarks/geometry_oracle.py SEQ [SEQ ...] [--stride 20]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.baselines import get_baseline  # noqa: E402
from pdcmap.completion.evaluate import CompletionEvalConfig, evaluate_completion  # noqa: E402
from pdcmap.completion.geometric import GeometryCompletion, GeometryConfig  # noqa: E402
from pdcmap.data.frame import BOUNDARY_OCCLUSION, Frame  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402


class OracleGeometry(GeometryCompletion):
    """The geometry method fed the ground truth of the frame it completes (looked up in
    ``frames`` by the identity of the depth image it is given)."""

    def __init__(self, frames: dict[int, Frame], config: GeometryConfig | None = None, normals: bool = False,
                 boundaries: bool = False):
        super().__init__(config)
        self.frames, self.true_normals, self.true_boundaries = frames, normals, boundaries
        self.frame: Frame | None = None

    def complete_detailed(self, rgb, depth, intrinsics=None, T_WC=None):
        self.frame = self.frames[id(depth)]
        return super().complete_detailed(rgb, depth, intrinsics, T_WC)

    def _truth(self, image: np.ndarray, shape: tuple[int, int], interpolation: int) -> np.ndarray:
        if image.shape[:2] == shape:
            return image
        return cv2.resize(image, (shape[1], shape[0]), interpolation=interpolation)

    def hole_normals(self, rgb, depth, intrinsics, T_WC):
        geo = super().hole_normals(rgb, depth, intrinsics, T_WC)
        if not self.true_normals:
            return geo
        n = self._truth(np.asarray(self.frame.normals_gt, np.float32), depth.shape, cv2.INTER_NEAREST)
        use = (np.linalg.norm(n, axis=-1) > 0.5) & ~(depth > 0)
        return replace(geo, normals=np.where(use[..., None], n.astype(np.float64), geo.normals))

    def solve_weight(self, depth, geo, intrinsics, T_WC):
        weight = super().solve_weight(depth, geo, intrinsics, T_WC)
        if not self.true_boundaries:
            return weight
        edges = (np.asarray(self.frame.boundary_gt) == BOUNDARY_OCCLUSION).astype(np.float32)
        edges = ndimage.binary_dilation(self._truth(edges, depth.shape, cv2.INTER_AREA) > 0)
        return np.minimum(weight, np.where(edges, self.config.occlusion_low, 1.0))


class RecordingSequence:
    """A sequence whose loaded frames are recorded by the identity of their depth image,
    so that the oracles find the ground truth of the frame the evaluation hands them."""

    def __init__(self, sequence, frames: dict[int, Frame]):
        self.sequence, self.frames = sequence, frames

    def __len__(self):
        return len(self.sequence)

    def __getattr__(self, item):
        return getattr(self.sequence, item)

    #: Frames kept at most: the evaluation completes the frames it has just loaded (one
    #: batch), so older ones can go.
    KEEP = 64

    def __getitem__(self, index):
        frame = self.sequence[index]
        if len(self.frames) >= self.KEEP:
            self.frames.clear()
        self.frames[id(frame.depth)] = frame
        return frame


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequences", nargs="+", help="synthetic sequences with ground truth")
    ap.add_argument("--stride", type=int, default=20, help="every N-th frame")
    args = ap.parse_args()
    frames: dict[int, Frame] = {}
    no_priors = GeometryConfig(prior_weight=0.0)
    methods = {"geometry": GeometryCompletion(),
               "true normals": OracleGeometry(frames, normals=True),
               "true boundaries": OracleGeometry(frames, boundaries=True),
               "both": OracleGeometry(frames, normals=True, boundaries=True),
               "both, no plane priors": OracleGeometry(frames, no_priors, normals=True, boundaries=True),
               "nearest": get_baseline("nearest")}
    seqs = [RecordingSequence(open_sequence(p), frames) for p in args.sequences]
    res = evaluate_completion(seqs, methods, CompletionEvalConfig(stride=args.stride), progress=False).methods
    print("| method | range holes: RMSE (m) | other holes: RMSE (m) |")
    print("|---|---|---|")
    base = {r: res["nearest"].metrics(r)["rmse"] for r in ("range_holes", "other_holes")}
    for name, r in res.items():
        cells = [f"{r.metrics(k)['rmse']:.3f} ({r.metrics(k)['rmse'] / base[k]:.2f}x)" for k in base]
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
