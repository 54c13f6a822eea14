"""What is in a sequence: the numbers ``pdcmap info`` prints.

:func:`summarize` reads the frames (all, or every ``stride``-th) and reports the camera,
the share of pixels with valid raw depth, the depth range and medians, the trajectory
length, skipped frames, and — for synthetic data whose frames carry ``hole_cause`` —
the invalid share split by cause.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from tqdm import tqdm

from pdcmap.data.frame import HOLE_CAUSES, HOLE_NONE, Sequence
from pdcmap.data.poses import trajectory_length

# Depth histogram used for the pooled median: 1 mm bins up to 100 m.
_BIN_M = 0.001
_MAX_BINS = 100_000


@dataclass
class SequenceSummary:
    """Summary statistics of a sequence (depths in metres, shares in [0, 1]).

    ``depth_median`` pools every valid pixel of the frames read (to 1 mm);
    ``frame_median_depth`` is the median over frames of each frame's median depth.
    ``invalid_by_cause`` maps cause names (plus ``'unlabelled'``) to shares of all
    pixels, so its values add up to ``1 - valid_share``; it is ``None`` when frames do
    not carry ``hole_cause``.
    """

    name: str
    kind: str
    frames: int
    frames_read: int
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float | None
    duration_s: float | None
    frame_rate_hz: float | None
    trajectory_length_m: float
    valid_share: float
    depth_min: float | None
    depth_max: float | None
    depth_median: float | None
    frame_median_depth: float | None
    has_ground_truth: bool
    gt_valid_share: float | None = None
    skipped_no_pose: int = 0
    skipped_no_rgb: int = 0
    invalid_by_cause: dict[str, float] | None = None
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain dictionary (JSON-friendly)."""
        return asdict(self)

    def format(self) -> str:
        """Human-readable multi-line text."""
        def m(v):
            return "n/a" if v is None else f"{v:.3f} m"

        lines = [
            f"sequence        {self.name} ({self.kind})",
            f"frames          {self.frames}" + ("" if self.frames_read == self.frames
                                                else f" ({self.frames_read} read for the statistics)"),
            f"image size      {self.width} x {self.height}",
            f"intrinsics      fx {self.fx:.2f}  fy {self.fy:.2f}  cx {self.cx:.2f}  cy {self.cy:.2f}",
        ]
        if self.depth_scale is not None:
            lines.append(f"depth scale     {self.depth_scale:g} units per metre")
        rate = "" if self.frame_rate_hz is None else f" ({self.frame_rate_hz:.1f} Hz)"
        if self.duration_s is not None:
            lines.append(f"duration        {self.duration_s:.2f} s{rate}")
        lines += [
            f"trajectory      {self.trajectory_length_m:.2f} m",
            f"valid depth     {100 * self.valid_share:.1f} % of pixels",
            f"depth range     {m(self.depth_min)} - {m(self.depth_max)}",
            f"depth median    {m(self.depth_median)} (all valid pixels); "
            f"{m(self.frame_median_depth)} (median of per-frame medians)",
        ]
        if self.gt_valid_share is not None:
            lines.append(f"ground truth    depth on {100 * self.gt_valid_share:.1f} % of pixels")
        if self.skipped_no_pose or self.skipped_no_rgb:
            lines.append(f"skipped         {self.skipped_no_pose} frame(s) without a pose, "
                         f"{self.skipped_no_rgb} without a colour image")
        if self.invalid_by_cause is not None:
            lines.append(f"invalid depth   {100 * (1 - self.valid_share):.1f} % of pixels, by cause:")
            for cause, share in sorted(self.invalid_by_cause.items(), key=lambda kv: -kv[1]):
                lines.append(f"  {cause:<13} {100 * share:5.1f} %")
        return "\n".join(lines)


def summarize(seq: Sequence, stride: int = 1, max_frames: int | None = None, progress: bool = False) -> SequenceSummary:
    """Compute the :class:`SequenceSummary` of ``seq``.

    Parameters
    ----------
    seq : Sequence
    stride : int
        Read every ``stride``-th frame for the image statistics (poses use all frames).
    max_frames : int, optional
        Read at most this many frames for the image statistics.
    progress : bool
        Show a progress bar.
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    n = len(seq)
    indices = list(range(0, n, stride))
    if max_frames is not None:
        indices = indices[: max(int(max_frames), 1)]
    intr = seq.intrinsics
    stamps = np.asarray(seq.timestamps, dtype=np.float64)
    poses = np.asarray(seq.poses, dtype=np.float64)
    if getattr(seq, "timestamps_are_indices", False):  # single views (Matterport): no time axis
        duration, rate = None, None
    else:
        duration = float(stamps[-1] - stamps[0]) if n > 1 else 0.0
        rate = (n - 1) / duration if n > 1 and duration > 0 else None

    hist = np.zeros(_MAX_BINS + 1, dtype=np.int64)
    total = valid = gt_total = gt_valid = 0
    dmin, dmax = np.inf, -np.inf
    frame_medians = []
    cause_counts: dict[int, int] | None = None
    iterator = indices
    if progress:
        iterator = tqdm(indices, desc=f"reading {seq.name}", unit="frame")
    for i in iterator:
        frame = seq[i]
        d = frame.depth
        ok = np.isfinite(d) & (d > 0)
        v = d[ok]
        total += d.size
        valid += v.size
        if v.size:
            dmin, dmax = min(dmin, float(v.min())), max(dmax, float(v.max()))
            frame_medians.append(float(np.median(v)))
            hist += np.bincount(np.minimum(np.rint(v / _BIN_M).astype(np.int64), _MAX_BINS),
                                minlength=_MAX_BINS + 1)
        if frame.depth_gt is not None:
            g = frame.depth_gt
            gt_total += g.size
            gt_valid += int(np.count_nonzero(np.isfinite(g) & (g > 0)))
        if frame.hole_cause is not None:
            cause_counts = cause_counts or {}
            codes = np.bincount(frame.hole_cause[~ok].astype(np.int64).ravel(), minlength=1)
            for code, count in enumerate(codes):
                if count:
                    cause_counts[code] = cause_counts.get(code, 0) + int(count)

    median = None
    if valid:
        c = np.cumsum(hist)
        lower = np.searchsorted(c, (valid + 1) // 2)  # the two middle values' bins
        upper = np.searchsorted(c, valid // 2 + 1)
        median = float(0.5 * (lower + upper) * _BIN_M)
    invalid_by_cause = None
    if cause_counts is not None and total:
        invalid_by_cause = {}
        for code, count in sorted(cause_counts.items()):
            name = "unlabelled" if code == HOLE_NONE else HOLE_CAUSES.get(code, f"code_{code}")
            invalid_by_cause[name] = invalid_by_cause.get(name, 0.0) + count / total
    return SequenceSummary(
        name=seq.name,
        kind=type(seq).__name__,
        frames=n,
        frames_read=len(indices),
        width=intr.width,
        height=intr.height,
        fx=intr.fx,
        fy=intr.fy,
        cx=intr.cx,
        cy=intr.cy,
        depth_scale=seq.depth_scale,
        duration_s=duration,
        frame_rate_hz=rate,
        trajectory_length_m=trajectory_length(poses[:, :3, 3]) if len(poses) else 0.0,
        valid_share=valid / total if total else 0.0,
        depth_min=float(dmin) if valid else None,
        depth_max=float(dmax) if valid else None,
        depth_median=median,
        frame_median_depth=float(np.median(frame_medians)) if frame_medians else None,
        has_ground_truth=bool(seq.has_ground_truth),
        gt_valid_share=gt_valid / gt_total if gt_total else None,
        skipped_no_pose=int(getattr(seq, "skipped_no_pose", 0)),
        skipped_no_rgb=int(getattr(seq, "skipped_no_rgb", 0)),
        invalid_by_cause=invalid_by_cause,
    )
